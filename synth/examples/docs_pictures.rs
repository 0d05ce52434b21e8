//! Writes the pictures of `synth/README.md` into `synth/docs/`: one render (seed 7, the 8 LM-O
//! objects with distractors), its coord images, its colour codes (core encoder) and its contour
//! map, each at half size (320 x 240).
//!
//! `cargo run --release -p sccn-synth --example docs_pictures`

use std::path::{Path, PathBuf};

use sccn_core::colorcode::{ColorCodeMode, ColorCodeSpec};
use sccn_synth::dataset::{PngKind, encode_png, load_distractors, load_objects, load_photos};
use sccn_synth::objects::choose_colorcode;
use sccn_synth::raster::Camera;
use sccn_synth::scene::{SceneAssets, SceneParams, render_image};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let data = std::env::var_os("SCCN_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("../../shared"))
        .join("data");
    let (infos, objects) = load_objects(&data.join("lmo/models"), None)?;
    let photos = load_photos(&data.join("backgrounds"))?;
    let (distractors, _) = load_distractors(&data.join("extra-objects"))?;
    let assets = SceneAssets {
        objects,
        distractors,
        photos,
        table: sccn_synth::table::TableAssets::default(),
    };
    let cam = Camera::lmo();
    let params = SceneParams {
        p_object: 1.0,
        p_cluster: 1.0,
        ..SceneParams::default()
    };
    let img = render_image(&assets, &cam, &params, 7)?;
    let (w, h) = (img.width, img.height);
    let n = w * h;
    let mut coord_rgb = vec![0u8; 3 * n];
    let mut code_rgb = vec![0u8; 3 * n];
    let mut sign_rgb = vec![0u8; 3 * n];
    for inst in &img.instances {
        let Some(obj) = assets.objects.iter().find(|o| o.obj_id == inst.obj_id) else {
            continue;
        };
        let Some(info) = infos.iter().find(|i| i.obj_id == inst.obj_id) else {
            continue;
        };
        let choice = choose_colorcode(info, obj);
        let mode = ColorCodeMode::from_name(choice.mode).unwrap_or(ColorCodeMode::Anisotropic);
        let r: [[f32; 3]; 3] =
            std::array::from_fn(|i| std::array::from_fn(|j| choice.r_sym[3 * i + j] as f32));
        let axes = [0, 1, 2].map(|i| choice.sym_axes.contains(&["x", "y", "z"][i]));
        let spec = ColorCodeSpec {
            mode,
            r_sym: r,
            box_min: choice.box_min.map(|v| v as f32),
            box_size: choice.box_size.map(|v| v as f32),
            sym_axes: axes,
        };
        for i in 0..n {
            if inst.mask_visib.at(i) == 0 {
                continue;
            }
            let q = inst.coord.at(i);
            let mut x = [0f32; 3];
            for c in 0..3 {
                coord_rgb[3 * i + c] = (q[c] >> 8) as u8;
                x[c] = (f64::from(q[c]) / 65535.0 * obj.box_size[c] + obj.box_min[c]) as f32;
            }
            let cc = spec.encode(x);
            for c in 0..3 {
                code_rgb[3 * i + c] = (cc.code[c].clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                sign_rgb[3 * i + c] = if cc.sign[c] > 0.0 { 230 } else { 60 };
            }
        }
    }
    let contour_rgb: Vec<u8> = img.contour.iter().flat_map(|&c| [c, c, c]).collect();
    let out = root.join("docs");
    std::fs::create_dir_all(&out)?;
    for (name, rgb, average) in [
        ("render.png", &img.rgb, true),
        ("coord.png", &coord_rgb, false),
        ("colorcode.png", &code_rgb, false),
        ("symmetry_sign.png", &sign_rgb, false),
        ("contour.png", &contour_rgb, false),
    ] {
        save_half(&out.join(name), rgb, w, h, average)?;
    }
    println!(
        "wrote {} instances' pictures to {}",
        img.instances.len(),
        out.display()
    );
    Ok(())
}

/// Half-size copy: 2x2 mean (photos) or max (sparse overlays, so thin contours survive).
fn save_half(path: &Path, rgb: &[u8], w: usize, h: usize, average: bool) -> std::io::Result<()> {
    let (w2, h2) = (w / 2, h / 2);
    let mut small = vec![0u8; 3 * w2 * h2];
    for y in 0..h2 {
        for x in 0..w2 {
            for c in 0..3 {
                let p =
                    |dx: usize, dy: usize| u32::from(rgb[3 * ((2 * y + dy) * w + 2 * x + dx) + c]);
                let v = if average {
                    (p(0, 0) + p(1, 0) + p(0, 1) + p(1, 1) + 2) / 4
                } else {
                    p(0, 0).max(p(1, 0)).max(p(0, 1)).max(p(1, 1))
                };
                small[3 * (y * w2 + x) + c] = v as u8;
            }
        }
    }
    let bytes = encode_png(&small, w2, h2, PngKind::Rgb8).map_err(std::io::Error::other)?;
    std::fs::write(path, bytes)
}
