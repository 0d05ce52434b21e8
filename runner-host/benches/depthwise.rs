//! sccn's depthwise op on the geometries of the shipped nets (models/lmo): the
//! colour-code net's 11 depthwise convs (64 x 64 input) and the segmentation net's 8 (160 x 120).
//! `cargo bench -p sccn-host --bench depthwise`; one criterion group per net, one bench per conv
//! named channels x h x w, kernel, stride.

use criterion::{Criterion, criterion_group, criterion_main};
use sccn_host::depthwise::{DepthwiseConv2d, PlaneScratch};
use std::hint::black_box;

#[path = "common/shipped_depthwise.rs"]
mod shipped_depthwise;
use shipped_depthwise::{CC, Geometry, SEG};

fn data(n: usize, seed: u32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        })
        .collect()
}

fn group(c: &mut Criterion, name: &str, convs: &[Geometry]) {
    let mut g = c.benchmark_group(name);
    for &(ch, h, w, k, s) in convs {
        let p = k / 2;
        let op = DepthwiseConv2d {
            kernel: [k, k],
            stride: [s, s],
            pad: [p; 4],
        };
        let Some([ho, wo]) = op.output_hw(h, w) else {
            continue;
        };
        let x = data(ch * h * w, 1);
        let taps = data(ch * k * k, 2);
        let bias = data(ch, 3);
        let mut out = vec![0f32; ch * ho * wo];
        let mut scratch = PlaneScratch::default();
        g.bench_function(format!("{ch}x{h}x{w} k{k} s{s}"), |b| {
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
    }
    g.finish();
}

fn benches(c: &mut Criterion) {
    group(c, "depthwise_cc64", &CC);
    group(c, "depthwise_seg160", &SEG);
}

criterion_group!(benches_dw, benches);
criterion_main!(benches_dw);
