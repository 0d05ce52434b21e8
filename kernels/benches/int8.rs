//! sccn's int8 kernels against sccn's f32 ops of the same shape, each shape's two benches one
//! after the other in one run: the depthwise convs of the shipped EfficientNet-Lite0 nets
//! (models/lmo, with their padding), 1x1 convolutions of the nets' sizes, and the 4 -> 16
//! channel 3x3 stem at 160 x 120.
//! `cargo bench -p sccn-kernels --bench int8`; groups `int8_dw_seg`, `int8_dw_cc`, `int8_pw`,
//! `int8_stem`, each bench named by shape then `f32` or `int8`.

use criterion::{Criterion, criterion_group, criterion_main};
use sccn_kernels::depthwise::{DepthwiseConv2d, PlaneScratch};
use sccn_kernels::int8::conv::{ConvI8, ConvScratch, DenseI8, DepthwiseI8};
use sccn_kernels::int8::pointwise::{PointwiseI8, PointwiseScratch};
use sccn_kernels::int8::{Clamp, Requant};
use sccn_kernels::pointwise::PointwiseConv2d;
use std::hint::black_box;
use std::time::Duration;

#[path = "common/f32_depthwise.rs"]
mod f32_depthwise;
use f32_depthwise::{bench_f32, f32s, xorshift};

#[path = "common/shipped_depthwise.rs"]
mod shipped_depthwise;
use shipped_depthwise::{CC, Geometry, SEG};

fn i8s(n: usize, seed: u32) -> Vec<i8> {
    xorshift(n, seed).map(|s| (s >> 24) as u8 as i8).collect()
}

fn requants(n: usize) -> Vec<Requant> {
    vec![
        Requant::from_scale(1.0 / 700.0).unwrap_or(Requant {
            multiplier: 1 << 30,
            shift: 9
        });
        n
    ]
}

fn depthwise(c: &mut Criterion, name: &str, convs: &[Geometry]) {
    let mut g = c.benchmark_group(name);
    g.warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
        .sample_size(20);
    let mut last = None;
    for &(ch, h, w, k, s, pad) in convs {
        // a net's repeated convs are benched once
        if last == Some((ch, h, w, k, s, pad)) {
            continue;
        }
        last = Some((ch, h, w, k, s, pad));
        let geometry = DepthwiseConv2d {
            kernel: [k, k],
            stride: [s, s],
            pad,
        };
        let shape = format!("{ch}x{h}x{w} k{k} s{s}");
        if !bench_f32(&mut g, format!("{shape} f32"), &geometry, (ch, h, w)) {
            continue;
        }
        let Some([ho, wo]) = geometry.output_hw(h, w) else {
            continue;
        };
        let (xq, kq) = (i8s(ch * h * w, 1), i8s(ch * k * k, 2));
        let bq = vec![100; ch];
        let Some(op) = DepthwiseI8::new(geometry.clone(), ch, &kq, &bq, &requants(ch), Clamp::RELU)
        else {
            continue;
        };
        let mut outq = vec![0i8; ch * ho * wo];
        let mut scratch = ConvScratch::default();
        g.bench_function(format!("{shape} int8"), |b| {
            b.iter(|| {
                black_box(op.run(black_box(&xq), h, w, &mut outq, &mut scratch));
                black_box(&outq);
            })
        });
    }
    g.finish();
}

/// (input channels, output channels, h, w): 1x1 convs of the sizes the nets' levels have.
const POINTWISE: [(usize, usize, usize, usize); 5] = [
    (16, 32, 120, 160),
    (32, 64, 60, 80),
    (64, 128, 30, 40),
    (192, 64, 30, 40),
    (384, 96, 16, 16),
];

fn pointwise(c: &mut Criterion) {
    let mut g = c.benchmark_group("int8_pw");
    g.warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
        .sample_size(20);
    for (cin, cout, h, w) in POINTWISE {
        let hw = h * w;
        let shape = format!("{cin}-{cout}x{h}x{w}");
        let Some(op) = PointwiseConv2d::new(cin, cout, &f32s(cin * cout, 4), &f32s(cout, 5)) else {
            continue;
        };
        let x = f32s(cin * hw, 6);
        let mut y = vec![0f32; cout * hw];
        g.bench_function(format!("{shape} f32"), |b| {
            b.iter(|| black_box(op.run(black_box(&x), 1, hw, &mut y)))
        });
        let r = requants(cout);
        let Some(q) = PointwiseI8::new(
            cin,
            cout,
            &i8s(cin * cout, 4),
            &vec![50; cout],
            &r,
            Clamp::RELU,
        ) else {
            continue;
        };
        let xq = i8s(cin * hw, 6);
        let mut yq = vec![0i8; cout * hw];
        let mut s = PointwiseScratch::default();
        g.bench_function(format!("{shape} int8"), |b| {
            b.iter(|| black_box(q.run(black_box(&xq), 1, hw, &mut yq, &mut s)))
        });
    }
    g.finish();
}

fn stem(c: &mut Criterion) {
    let mut g = c.benchmark_group("int8_stem");
    g.warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
        .sample_size(20);
    let (cin, cout, h, w) = (4, 16, 120, 160);
    let geometry = DepthwiseConv2d {
        kernel: [3, 3],
        stride: [1, 1],
        pad: [1; 4],
    };
    let (x, k, b) = (f32s(cin * h * w, 7), f32s(cout * cin * 9, 8), f32s(cout, 9));
    let mut y = vec![0f32; cout * h * w];
    let mut scratch = PlaneScratch::default();
    g.bench_function("4-16x120x160 k3 s1 f32", |bn| {
        bn.iter(|| {
            black_box(geometry.run_dense(black_box(&x), h, w, cin, &k, &b, &mut y, &mut scratch))
        })
    });
    let r = requants(cout);
    if let Some(op) = DenseI8::new(
        geometry.clone(),
        cin,
        cout,
        &i8s(cout * cin * 9, 8),
        &vec![10; cout],
        &r,
        Clamp::RELU,
    ) {
        let xq = i8s(cin * h * w, 7);
        let mut yq = vec![0i8; cout * h * w];
        let mut s = ConvScratch::default();
        g.bench_function("4-16x120x160 k3 s1 int8", |bn| {
            bn.iter(|| black_box(op.run(black_box(&xq), h, w, &mut yq, &mut s)))
        });
    }
    g.finish();
}

fn benches(c: &mut Criterion) {
    depthwise(c, "int8_dw_seg", &SEG);
    depthwise(c, "int8_dw_cc", &CC);
    pointwise(c);
    stem(c);
}

criterion_group!(benches_int8, benches);
criterion_main!(benches_int8);
