//! Per-kind PNG encoding time of rendered images (one thread): where `sccn-synth`'s per-image
//! encoding time goes. `cargo run --release -p sccn-synth --example encode_times [images]`
use std::path::PathBuf;
use std::time::Instant;

use sccn_synth::dataset::{
    PngKind, encode_coord_png, encode_mask_png, encode_png, load_distractors, load_objects,
    load_photos,
};
use sccn_synth::raster::Camera;
use sccn_synth::scene::{SceneAssets, SceneParams, render_image};

fn main() {
    let shared = std::env::var_os("SCCN_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"));
    let data = shared.join("data");
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(40);
    let Ok((_, objects)) = load_objects(&data.join("lmo/models"), None) else {
        eprintln!("LM-O models not found under {}", data.display());
        return;
    };
    let assets = SceneAssets {
        objects,
        distractors: load_distractors(&data.join("extra-objects"))
            .map(|d| d.0)
            .unwrap_or_default(),
        photos: load_photos(&data.join("backgrounds")).unwrap_or_default(),
        table: sccn_synth::table::TableAssets::default(),
    };
    let cam = Camera::lmo();
    let params = SceneParams::default();
    let mut t = [0.0f64; 5];
    let mut bytes = [0usize; 5];
    let mut inst = 0usize;
    for seed in 0..n {
        let t0 = Instant::now();
        let Ok(im) = render_image(&assets, &cam, &params, seed) else {
            continue;
        };
        t[0] += t0.elapsed().as_secs_f64();
        let (w, h) = (im.width, im.height);
        let mut time = |k: usize, f: &dyn Fn() -> Vec<u8>| {
            let t0 = Instant::now();
            let b = f();
            t[k] += t0.elapsed().as_secs_f64();
            bytes[k] += b.len();
        };
        time(1, &|| {
            let mut b = encode_png(&im.rgb, w, h, PngKind::Rgb8).unwrap_or_default();
            b.extend(encode_png(&im.contour, w, h, PngKind::Gray8).unwrap_or_default());
            b
        });
        for g in &im.instances {
            inst += 1;
            time(2, &|| encode_mask_png(&g.mask).unwrap_or_default());
            time(3, &|| encode_mask_png(&g.mask_visib).unwrap_or_default());
            time(4, &|| encode_coord_png(&g.coord).unwrap_or_default());
        }
    }
    let names = [
        "render_image",
        "rgb+contour png",
        "mask png",
        "mask_visib png",
        "coord png",
    ];
    println!("{n} images, {inst} instances; per image:");
    for k in 0..5 {
        println!(
            "{:>18}: {:7.2} ms {:9.0} kB",
            names[k],
            1e3 * t[k] / n as f64,
            bytes[k] as f64 / 1e3 / n as f64
        );
    }
}
