//! Contour map (SPEC 1) at 640 x 480 on the reference test image of
//! `shared/reference/sobel/bench_sobel.py`, against the OpenCV figures of its `results.md`.
//!
//! `cargo bench -p sccn-benches --bench contour -- --warm-up-time 1 --measurement-time 3`

// A bench harness with a bad fixed input should stop loudly.
#![allow(clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use sccn_core::contour::{
    ContourParams, SobelKernel, contour_map, contour_scores, sobel_response, sobel_response_rgb,
};
use sccn_core::image::{GrayView, GrayViewMut, Rgb8View};
use sccn_tests::reference_images::{sobel_test_gray, sobel_test_rgb};
use std::hint::black_box;

const W: usize = 640;
const H: usize = 480;

fn kernel_name(k: SobelKernel) -> &'static str {
    match k {
        SobelKernel::K3Dx => "k3_dx1_dy0",
        SobelKernel::K3Dy => "k3_dx0_dy1",
        SobelKernel::K5Dx => "k5_dx1_dy0",
        SobelKernel::K5Dy => "k5_dx0_dy1",
    }
}

fn bench_contour(c: &mut Criterion) {
    let gray = sobel_test_gray(W, H);
    let rgb = sobel_test_rgb(W, H);
    let rgb_view = Rgb8View::packed(&rgb, W, H).expect("640x480 RGB");
    let gray_view = GrayView::packed(&gray, W, H).expect("640x480 gray");
    let params = ContourParams::default();
    let mut map = vec![0u8; W * H];

    c.bench_function("contour_map_rgb_640x480", |b| {
        b.iter(|| {
            let mut out = GrayViewMut::packed(&mut map, W, H).expect("640x480");
            black_box(contour_map(black_box(&rgb_view), &params, &mut out).expect("same size"))
        })
    });

    let mut scores = vec![0u32; W * H];
    c.bench_function("contour_scores_rgb_640x480", |b| {
        b.iter(|| contour_scores(black_box(&rgb_view), &mut scores).expect("same size"))
    });

    let mut g16 = vec![0i16; W * H];
    let mut c16 = vec![0i16; W * H * 3];
    for k in SobelKernel::ALL {
        c.bench_function(&format!("gray_sobel_{}", kernel_name(k)), |b| {
            b.iter(|| sobel_response(black_box(&gray_view), k, &mut g16).expect("same size"))
        });
        c.bench_function(&format!("rgb_sobel_{}", kernel_name(k)), |b| {
            b.iter(|| sobel_response_rgb(black_box(&rgb_view), k, &mut c16).expect("same size"))
        });
    }
}

criterion_group!(benches, bench_contour);
criterion_main!(benches);
