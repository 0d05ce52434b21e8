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
use std::hint::black_box;

const W: usize = 640;
const H: usize = 480;

/// `test_image_gray` of `bench_sobel.py` (the same integer formula as the core's tests).
fn test_image_gray() -> Vec<u8> {
    let mut img = Vec::with_capacity(W * H);
    for y in 0..H as i64 {
        for x in 0..W as i64 {
            let mut v = (x * 77) / 640 + (y * 51) / 480 + 40;
            if (200..420).contains(&x) && (120..330).contains(&y) {
                v += 80;
            }
            if (x - 480).pow(2) + (y - 300).pow(2) < 70 * 70 {
                v += 60;
            }
            if (x - 150).abs() + (y - 350).abs() < 60 {
                v = 230;
            }
            v += ((x * x * 31 + y * y * 17 + x * y * 7) % 23) - 11;
            img.push(v.clamp(0, 255) as u8);
        }
    }
    img
}

/// `test_image_rgb` of `bench_sobel.py`.
fn test_image_rgb(gray: &[u8]) -> Vec<u8> {
    let mut img = Vec::with_capacity(W * H * 3);
    for (i, &v) in gray.iter().enumerate() {
        let x = (i % W) as i64;
        let v = i64::from(v);
        img.push(v as u8);
        img.push(((v * 3 + x % 64) / 4).clamp(0, 255) as u8);
        img.push((255 - v) as u8);
    }
    img
}

fn kernel_name(k: SobelKernel) -> &'static str {
    match k {
        SobelKernel::K3Dx => "k3_dx1_dy0",
        SobelKernel::K3Dy => "k3_dx0_dy1",
        SobelKernel::K5Dx => "k5_dx1_dy0",
        SobelKernel::K5Dy => "k5_dx0_dy1",
    }
}

fn bench_contour(c: &mut Criterion) {
    let gray = test_image_gray();
    let rgb = test_image_rgb(&gray);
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
