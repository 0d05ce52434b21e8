//! The f32 side of the depthwise benches, shared by `benches/depthwise.rs` and `benches/int8.rs`
//! (included with `#[path]`): test data and one bench of sccn's f32 depthwise op.

use criterion::BenchmarkGroup;
use criterion::measurement::WallTime;
use sccn_kernels::depthwise::{DepthwiseConv2d, PlaneScratch};
use std::hint::black_box;

/// `n` pseudo-random values (xorshift32).
pub fn xorshift(n: usize, seed: u32) -> impl Iterator<Item = u32> {
    let mut s = seed.wrapping_mul(2_654_435_761) | 1;
    (0..n).map(move |_| {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        s
    })
}

/// `n` values in `[-0.5, 0.5)`.
pub fn f32s(n: usize, seed: u32) -> Vec<f32> {
    xorshift(n, seed)
        .map(|s| (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5)
        .collect()
}

/// Benches `op` on `ch` planes of `h x w` as `name`; false (nothing benched) when the kernel
/// does not fit the plane.
pub fn bench_f32(
    g: &mut BenchmarkGroup<'_, WallTime>,
    name: String,
    op: &DepthwiseConv2d,
    (ch, h, w): (usize, usize, usize),
) -> bool {
    let Some([ho, wo]) = op.output_hw(h, w) else {
        return false;
    };
    let [kh, kw] = op.kernel;
    let (x, taps, bias) = (f32s(ch * h * w, 1), f32s(ch * kh * kw, 2), f32s(ch, 3));
    let mut out = vec![0f32; ch * ho * wo];
    let mut scratch = PlaneScratch::default();
    g.bench_function(name, |b| {
        b.iter(|| {
            op.run_planes(
                black_box(&x),
                h,
                w,
                ch,
                &taps,
                &bias,
                &mut out,
                &mut scratch,
            );
            black_box(&out);
        })
    });
    true
}
