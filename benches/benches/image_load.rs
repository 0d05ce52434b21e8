//! Reading a 640 x 480 camera frame into packed RGB8 (`sccn_app::imageio::decode_rgb`): the
//! committed LM-O sample as PNG, and the same pixels as JPEG (quality 95) and binary PPM, encoded
//! in memory. What `estimate` and `stream` pay per frame before the pipeline (their `load_ms`).
//!
//! `cargo bench -p sccn-benches --bench image_load -- --warm-up-time 1 --measurement-time 3`

// A bench harness with a bad fixed input should stop loudly.
#![allow(clippy::expect_used)]

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use sccn_app::imageio::decode_rgb;

const SAMPLE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../fixtures/lmo-sample/rgb/000038.png"
);

fn bench_image_load(c: &mut Criterion) {
    let png = std::fs::read(SAMPLE).expect("the committed sample frame");
    let rgb = decode_rgb(Path::new(SAMPLE), &png).expect("decodes");
    let (w, h) = (rgb.width as u32, rgb.height as u32);
    let img = image::RgbImage::from_raw(w, h, rgb.data.clone()).expect("w x h x 3 bytes");
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
        .encode_image(&img)
        .expect("encodes");
    let mut ppm = format!("P6\n{w} {h}\n255\n").into_bytes();
    ppm.extend_from_slice(&rgb.data);
    // The PPM round trip is exact.
    assert_eq!(decode_rgb(Path::new("a.ppm"), &ppm).expect("decodes"), rgb);
    for (name, bytes) in [("png", &png), ("jpeg_q95", &jpeg), ("ppm", &ppm)] {
        c.bench_function(&format!("decode_640x480_{name}"), |b| {
            b.iter(|| black_box(decode_rgb(Path::new(name), black_box(bytes)).expect("decodes")))
        });
    }
}

criterion_group!(benches, bench_image_load);
criterion_main!(benches);
