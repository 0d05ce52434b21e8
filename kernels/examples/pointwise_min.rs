//! Min-of-N timing of sccn's 1x1 convolution op on a few shapes of the shipped nets
//! (cin, cout, pixels), with the MAC rate.
use std::time::Instant;

use sccn_kernels::pointwise::PointwiseConv2d;

fn main() {
    let reps: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    for &(cin, cout, hw) in &[
        (16usize, 32usize, 19_200usize),
        (20, 9, 19_200),
        (32, 64, 4_800),
        (64, 64, 1_200),
        (96, 96, 1_024),
        (384, 384, 16),
        (192, 192, 64),
    ] {
        let w: Vec<f32> = (0..cin * cout)
            .map(|i| ((i * 37) % 101) as f32 / 101.0 - 0.5)
            .collect();
        let b: Vec<f32> = (0..cout).map(|i| i as f32 * 0.01).collect();
        let x: Vec<f32> = (0..cin * hw)
            .map(|i| ((i * 7919) % 255) as f32 / 127.5 - 1.0)
            .collect();
        let Some(op) = PointwiseConv2d::new(cin, cout, &w, &b) else {
            continue;
        };
        let mut y = vec![0.0f32; cout * hw];
        let mut best = f64::INFINITY;
        for _ in 0..reps {
            let t0 = Instant::now();
            op.run(&x, 1, hw, &mut y);
            best = best.min(t0.elapsed().as_secs_f64());
        }
        let macs = (cin * cout * hw) as f64;
        if cin == 20 {
            // the segmentation head: a concat of 16 decoder and 4 input channels, read in place
            if let Some(split) = op.clone().with_parts(vec![16, 4]) {
                let (a, b) = x.split_at(16 * hw);
                let mut best2 = f64::INFINITY;
                for _ in 0..reps {
                    let t0 = Instant::now();
                    split.run_parts(&[a, b], 1, hw, &mut y);
                    best2 = best2.min(t0.elapsed().as_secs_f64());
                }
                println!(
                    "  16 + 4 -> {cout:>4} x {hw:>6} px (two parts): {:>8.1} us",
                    best2 * 1e6
                );
            }
        }
        println!(
            "{cin:>4} -> {cout:>4} x {hw:>6} px: {:>8.1} us, {:.1} GMAC/s",
            best * 1e6,
            macs / best / 1e9
        );
    }
}
