//! Shared by the render tests: hashes of everything `sccn-synth` writes per image, and the
//! scenes they render.
#![allow(clippy::expect_used, dead_code)]

use std::path::PathBuf;

use sccn_synth::dataset::{
    PngKind, encode_coord_png, encode_mask_png, encode_png, load_distractors, load_objects,
    load_photos,
};
use sccn_synth::mesh::Mesh;
use sccn_synth::raster::Camera;
use sccn_synth::scene::{Photo, SceneAssets, SceneObject, SceneParams, render_image};

pub fn fnv1a(h: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(h, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

/// Hash of every file `sccn-synth` would write for seeds `0..n` (rgb, contour, masks, coord).
pub fn render_hash(assets: &SceneAssets, params: &SceneParams, n: u64) -> u64 {
    let mut h = 0xCBF2_9CE4_8422_2325_u64;
    for seed in 0..n {
        let im = render_image(assets, &Camera::lmo(), params, seed).expect("render");
        let (w, h2) = (im.width, im.height);
        h = fnv1a(h, &encode_png(&im.rgb, w, h2, PngKind::Rgb8).expect("png"));
        h = fnv1a(
            h,
            &encode_png(&im.contour, w, h2, PngKind::Gray8).expect("png"),
        );
        for g in &im.instances {
            h = fnv1a(h, &encode_mask_png(&g.mask).expect("png"));
            h = fnv1a(h, &encode_mask_png(&g.mask_visib).expect("png"));
            h = fnv1a(h, &encode_coord_png(&g.coord).expect("png"));
            for row in g.pose.rotation {
                for x in row {
                    h = fnv1a(h, &x.to_le_bytes());
                }
            }
        }
    }
    h
}

/// Every camera effect on in every image (blur, noise, JPEG), photo backgrounds half the time.
pub fn all_effects() -> SceneParams {
    SceneParams {
        p_blur: 0.5,
        p_noise: 1.0,
        p_jpeg: 0.5,
        ..SceneParams::default()
    }
}

/// Three cubes (ids 1, 5, 9) on one generated 300 x 200 photo: needs no data files.
pub fn cube_assets() -> SceneAssets {
    let objects = [(1u32, 80.0f32), (5, 120.0), (9, 60.0)]
        .iter()
        .map(|&(obj_id, side)| {
            let mesh = Mesh::cube(side, [0.8, 0.5, 0.3]);
            let half = f64::from(side) / 2.0;
            SceneObject {
                obj_id,
                radius: f64::from(mesh.radius()),
                mesh,
                box_min: [-half; 3],
                box_size: [2.0 * half; 3],
            }
        })
        .collect();
    let (pw, ph) = (300usize, 200usize);
    let data = (0..pw * ph)
        .flat_map(|i| {
            let (u, v) = (i % pw, i / pw);
            [
                (u * 255 / pw) as u8,
                (v * 255 / ph) as u8,
                ((u ^ v) & 0xFF) as u8,
            ]
        })
        .collect();
    SceneAssets {
        objects,
        distractors: Vec::new(),
        photos: vec![Photo {
            width: pw,
            height: ph,
            data,
        }],
        table: sccn_synth::table::TableAssets::default(),
    }
}

/// The 8 LM-O objects, the distractors and the background photos of `../shared/data`
/// (`SCCN_SHARED` overrides), as CI lays them out; panics (fails the test) when they are not all
/// there.
pub fn lmo_assets() -> SceneAssets {
    let data = std::env::var_os("SCCN_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
        .join("data");
    let inputs = ["lmo/models", "extra-objects", "backgrounds"];
    let missing: Vec<&str> = inputs
        .into_iter()
        .filter(|d| !data.join(d).is_dir())
        .collect();
    assert!(
        missing.is_empty(),
        "{missing:?} missing under {} (set SCCN_SHARED)",
        data.display()
    );
    let (_, objects) = load_objects(&data.join("lmo/models"), None).expect("LM-O models");
    SceneAssets {
        objects,
        distractors: load_distractors(&data.join("extra-objects"))
            .map(|d| d.0)
            .expect("distractors"),
        photos: load_photos(&data.join("backgrounds")).expect("photos"),
        table: sccn_synth::table::TableAssets::default(),
    }
}
