//! Min-of-N timing of sccn's depthwise op on the shipped nets' 19 depthwise geometries (the same
//! list as `benches/depthwise.rs`), one line per run: per-geometry minimum in us, then the sums per
//! net. The minimum is steadier than criterion's mean on a VM whose speed drifts; run binaries of
//! two versions alternately and compare their lowest sums (benches/README.md).
//!
//! `cargo run --release -p sccn-host --example depthwise_min -- [CALLS]` (default 300 calls).

use sccn_host::depthwise::{DepthwiseConv2d, PlaneScratch};
use std::time::Instant;

/// (channels, h, w, kernel, stride): the colour-code net's 11, then the segmentation net's 8.
const GEOMETRIES: [(usize, usize, usize, usize, usize); 19] = [
    (96, 64, 64, 5, 2),
    (192, 32, 32, 5, 2),
    (384, 16, 16, 5, 2),
    (768, 8, 8, 5, 2),
    (768, 8, 8, 3, 1),
    (1152, 8, 8, 3, 1),
    (384, 16, 16, 3, 1),
    (576, 16, 16, 3, 1),
    (192, 32, 32, 3, 1),
    (288, 32, 32, 3, 1),
    (96, 64, 64, 3, 1),
    (32, 120, 160, 5, 2),
    (64, 60, 80, 5, 2),
    (128, 30, 40, 5, 2),
    (128, 30, 40, 3, 1),
    (192, 30, 40, 3, 1),
    (64, 60, 80, 3, 1),
    (96, 60, 80, 3, 1),
    (32, 120, 160, 3, 1),
];
const CC_CONVS: usize = 11;

fn main() {
    let calls: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(300);
    let mut sums = [0.0f64; 2];
    for (i, &(ch, h, w, k, s)) in GEOMETRIES.iter().enumerate() {
        let op = DepthwiseConv2d {
            kernel: [k, k],
            stride: [s, s],
            pad: [k / 2; 4],
        };
        let Some([ho, wo]) = op.output_hw(h, w) else {
            continue;
        };
        let x: Vec<f32> = (0..ch * h * w)
            .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
            .collect();
        let taps: Vec<f32> = (0..ch * k * k)
            .map(|i| ((i * 31) % 100) as f32 / 100.0)
            .collect();
        let bias = vec![0.1f32; ch];
        let mut out = vec![0f32; ch * ho * wo];
        let mut scratch = PlaneScratch::default();
        let mut best = f64::MAX;
        for _ in 0..calls.max(1) {
            let t0 = Instant::now();
            op.run_planes(&x, h, w, ch, &taps, &bias, &mut out, &mut scratch);
            best = best.min(t0.elapsed().as_secs_f64() * 1e6);
            std::hint::black_box(&out);
        }
        sums[usize::from(i >= CC_CONVS)] += best;
        print!("{best:.0} ");
    }
    println!("| cc {:.0} us seg {:.0} us", sums[0], sums[1]);
}
