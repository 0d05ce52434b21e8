//! sccn's depthwise op on the geometries of the shipped nets (models/lmo): the colour-code net's
//! 15 depthwise convs (64 x 64 input) and the segmentation net's 15 (160 x 120).
//! `cargo bench -p sccn-kernels --bench depthwise`; one criterion group per net, one bench per conv
//! named channels x h x w, kernel, stride.

use criterion::{Criterion, criterion_group, criterion_main};
use sccn_kernels::depthwise::DepthwiseConv2d;

#[path = "common/shipped_depthwise.rs"]
mod shipped_depthwise;
use shipped_depthwise::{CC, Geometry, SEG};

#[path = "common/f32_depthwise.rs"]
mod f32_depthwise;

fn group(c: &mut Criterion, name: &str, convs: &[Geometry]) {
    let mut g = c.benchmark_group(name);
    for &(ch, h, w, k, s, pad) in convs {
        let op = DepthwiseConv2d {
            kernel: [k, k],
            stride: [s, s],
            pad,
        };
        f32_depthwise::bench_f32(&mut g, format!("{ch}x{h}x{w} k{k} s{s}"), &op, (ch, h, w));
    }
    g.finish();
}

fn benches(c: &mut Criterion) {
    group(c, "depthwise_cc64", &CC);
    group(c, "depthwise_seg160", &SEG);
}

criterion_group!(benches_dw, benches);
criterion_main!(benches_dw);
