//! Rendering speed at 640 x 480 with the 8 LM-O objects (cubes where the LM-O meshes are not
//! found): one image through the whole generator (`render_image`), and the same plus PNG
//! encoding of every output file (what `sccn-synth` does per image, minus the disk).
//!
//! Single-threaded per iteration; the CLI renders images in parallel (one per core), so its
//! images/s on N cores is about N / (time per image here). Run:
//! `cargo bench -p sccn-synth --bench render -- --warm-up-time 1 --measurement-time 3`

use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use sccn_synth::dataset::{
    PngKind, encode_coord_png, encode_mask_png, encode_png, load_distractors, load_objects,
    load_photos,
};
use sccn_synth::mesh::Mesh;
use sccn_synth::raster::Camera;
use sccn_synth::scene::{SceneAssets, SceneObject, SceneParams, render_image};

fn shared() -> PathBuf {
    std::env::var_os("SCCN_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

fn assets() -> SceneAssets {
    let data = shared().join("data");
    let objects = match load_objects(&data.join("lmo/models"), None) {
        Ok((_, o)) => o,
        Err(e) => {
            eprintln!("LM-O models not found ({e}); benchmarking 8 cubes");
            (1..=8)
                .map(|id| {
                    let mesh = Mesh::cube(100.0, [0.7, 0.5, 0.3]);
                    SceneObject {
                        obj_id: id,
                        radius: f64::from(mesh.radius()),
                        mesh,
                        box_min: [-50.0; 3],
                        box_size: [100.0; 3],
                    }
                })
                .collect()
        }
    };
    let photos = load_photos(&data.join("backgrounds")).unwrap_or_default();
    let distractors = load_distractors(&data.join("extra-objects"))
        .map(|d| d.0)
        .unwrap_or_default();
    SceneAssets {
        objects,
        distractors,
        photos,
        table: sccn_synth::table::TableAssets::default(),
    }
}

fn bench(c: &mut Criterion) {
    let assets = assets();
    let cam = Camera::lmo();
    let params = SceneParams {
        p_object: 1.0,
        ..SceneParams::default()
    };
    let mut seed = 0u64;
    c.bench_function("render_image_8_objects_640x480", |b| {
        b.iter(|| {
            seed += 1;
            render_image(&assets, &cam, &params, seed).map(|im| im.instances.len())
        })
    });
    c.bench_function("render_and_encode_png_8_objects_640x480", |b| {
        b.iter(|| {
            seed += 1;
            let Ok(im) = render_image(&assets, &cam, &params, seed) else {
                return 0;
            };
            let (w, h) = (im.width, im.height);
            let len = |r: Option<Vec<u8>>| r.map_or(0, |v: Vec<u8>| v.len());
            let mut bytes = len(encode_png(&im.rgb, w, h, PngKind::Rgb8).ok());
            bytes += len(encode_png(&im.contour, w, h, PngKind::Gray8).ok());
            for inst in &im.instances {
                bytes += len(encode_mask_png(&inst.mask).ok());
                bytes += len(encode_mask_png(&inst.mask_visib).ok());
                bytes += len(encode_coord_png(&inst.coord).ok());
            }
            bytes
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
