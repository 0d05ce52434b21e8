//! A tiny BOP split written to a temporary directory for the unit tests (two objects, an
//! anisotropic ellipse and a symmetric box over a textured background, the layout of
//! sccn-synth; like `sccn_train/tinybop.py`).

use std::path::{Path, PathBuf};

use sccn_synth::rng::Rng;

/// Frame size of the tiny split.
pub const W: usize = 120;
/// Frame size of the tiny split.
pub const H: usize = 96;

fn write_png(
    path: &Path,
    w: usize,
    h: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) {
    let f = std::fs::File::create(path).expect("create png");
    let mut e = png::Encoder::new(std::io::BufWriter::new(f), w as u32, h as u32);
    e.set_color(color);
    e.set_depth(depth);
    e.write_header()
        .expect("header")
        .write_image_data(data)
        .expect("png data");
}

/// Writes the split `train_synth` (one scene of `frames` frames) under a fresh directory named
/// after `tag` and returns the dataset root.
pub fn tiny_split(tag: &str, frames: usize) -> PathBuf {
    let root = std::env::temp_dir().join(format!("sccn-sampler-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let scene = root.join("train_synth").join("000000");
    for d in ["rgb", "mask_visib", "coord"] {
        std::fs::create_dir_all(scene.join(d)).expect("mkdir");
    }
    std::fs::create_dir_all(root.join("models")).expect("mkdir");
    std::fs::write(
        root.join("models").join("models_info.json"),
        r#"{"1": {"diameter": 100.0, "min_x": -40.0, "min_y": -30.0, "min_z": -20.0, "size_x": 80.0, "size_y": 60.0, "size_z": 40.0},
            "2": {"diameter": 120.0, "min_x": -50.0, "min_y": -25.0, "min_z": -30.0, "size_x": 100.0, "size_y": 50.0, "size_z": 60.0}}"#,
    )
    .expect("write");
    std::fs::write(
        root.join("sccn_objects.json"),
        r#"{"contour_threshold": 5760, "objects": {
            "1": {"mode": "anisotropic", "r_sym": [1,0,0,0,1,0,0,0,1], "sym_axes": [], "box_min": [-40,-30,-20], "box_size": [80,60,40]},
            "2": {"mode": "symmetric_anisotropic", "r_sym": [1,0,0,0,1,0,0,0,1], "sym_axes": ["x"], "box_min": [-50,-25,-30], "box_size": [100,50,60]}}}"#,
    )
    .expect("write");
    let mut rng = Rng::new(42);
    let (mut gt_json, mut info_json) = (Vec::new(), Vec::new());
    for im in 0..frames {
        let mut rgb: Vec<u8> = (0..W * H * 3).map(|_| 40 + rng.below(40) as u8).collect();
        let mut owner = vec![0u8; W * H];
        let mut coords = vec![vec![0u16; W * H * 3]; 2];
        let (mut gts, mut infos) = (Vec::new(), Vec::new());
        for (k, obj) in [1u32, 2].into_iter().enumerate() {
            let (cx, cy) = (
                rng.range(30.0, W as f64 - 30.0),
                rng.range(25.0, H as f64 - 25.0),
            );
            let (rx, ry) = (rng.range(12.0, 22.0), rng.range(10.0, 18.0));
            for y in 0..H {
                for x in 0..W {
                    let (u, v) = ((x as f64 - cx) / rx, (y as f64 - cy) / ry);
                    let inside = if obj == 1 {
                        u * u + v * v < 1.0
                    } else {
                        u.abs() < 1.0 && v.abs() < 1.0
                    };
                    if inside {
                        let p = y * W + x;
                        owner[p] = k as u8 + 1;
                        let (cu, cv) = ((u + 1.0) / 2.0, (v + 1.0) / 2.0);
                        let cz = 0.5 + 0.5 * (3.0 * cu + 2.0 * cv).sin();
                        let c = [cu, cv, cz].map(|t| (t.clamp(0.0, 1.0) * 65535.0).round() as u16);
                        coords[k][p * 3..p * 3 + 3].copy_from_slice(&c);
                        let col = [60.0 + 180.0 * cu, 60.0 + 180.0 * cv, 60.0 + 150.0 * cz];
                        for c in 0..3 {
                            rgb[p * 3 + c] = col[c] as u8;
                        }
                    }
                }
            }
            gts.push(format!(
                r#"{{"cam_R_m2c": [1,0,0,0,1,0,0,0,1], "cam_t_m2c": [0,0,500], "obj_id": {obj}}}"#
            ));
        }
        for (k, coord) in coords.iter_mut().enumerate() {
            let mask: Vec<u8> = owner
                .iter()
                .map(|&o| if o == k as u8 + 1 { 255 } else { 0 })
                .collect();
            let n = mask.iter().filter(|&&m| m != 0).count();
            let b = crate::dataset::mask_box(&mask, W, H).unwrap_or((0, 0, 0, 0));
            for (p, m) in mask.iter().enumerate() {
                if *m == 0 {
                    coord[p * 3..p * 3 + 3].fill(0);
                }
            }
            let bytes: Vec<u8> = coord.iter().flat_map(|v| v.to_be_bytes()).collect();
            let name = format!("{im:06}_{k:06}.png");
            write_png(
                &scene.join("mask_visib").join(&name),
                W,
                H,
                png::ColorType::Grayscale,
                png::BitDepth::Eight,
                &mask,
            );
            write_png(
                &scene.join("coord").join(&name),
                W,
                H,
                png::ColorType::Rgb,
                png::BitDepth::Sixteen,
                &bytes,
            );
            infos.push(format!(
                r#"{{"bbox_obj": [{}, {}, {}, {}], "bbox_visib": [{}, {}, {}, {}], "px_count_all": {n}, "px_count_valid": {n}, "px_count_visib": {n}, "visib_fract": 1.0}}"#,
                b.0, b.1, b.2 - b.0, b.3 - b.1, b.0, b.1, b.2 - b.0, b.3 - b.1
            ));
        }
        write_png(
            &scene.join("rgb").join(format!("{im:06}.png")),
            W,
            H,
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &rgb,
        );
        gt_json.push(format!(r#""{im}": [{}]"#, gts.join(", ")));
        info_json.push(format!(r#""{im}": [{}]"#, infos.join(", ")));
    }
    std::fs::write(
        scene.join("scene_gt.json"),
        format!("{{{}}}", gt_json.join(", ")),
    )
    .expect("write");
    std::fs::write(
        scene.join("scene_gt_info.json"),
        format!("{{{}}}", info_json.join(", ")),
    )
    .expect("write");
    root
}
