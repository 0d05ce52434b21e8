//! Min-of-N timing of sccn's depthwise op on the shipped nets' 30 depthwise geometries
//! (`benches/common/shipped_depthwise.rs`, shared with `benches/depthwise.rs`), one line per run:
//! per-geometry minimum in us, then the sums per net. The minimum is steadier than criterion's
//! mean on a VM whose speed drifts; run binaries of two versions alternately and compare their
//! lowest sums (benches/README.md).
//!
//! `cargo run --release -p sccn-kernels --example depthwise_min -- [CALLS]` (default 300 calls).

use sccn_kernels::depthwise::{DepthwiseConv2d, PlaneScratch};
use std::time::Instant;

#[path = "../benches/common/shipped_depthwise.rs"]
mod shipped_depthwise;
use shipped_depthwise::{CC, SEG};

fn main() {
    let calls: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(300);
    let mut sums = [0.0f64; 2];
    for (i, &(ch, h, w, k, s, pad)) in CC.iter().chain(&SEG).enumerate() {
        let op = DepthwiseConv2d {
            kernel: [k, k],
            stride: [s, s],
            pad,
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
        sums[usize::from(i >= CC.len())] += best;
        print!("{best:.0} ");
    }
    println!("| cc {:.0} us seg {:.0} us", sums[0], sums[1]);
}
