//! Goldens that the Python training code is checked against (`training/tests/test_core_goldens.py`).
//!
//! The training code recomputes contours, colour codes and crops in numpy; they must equal the
//! core bit for bit (issue 5). This test computes them with `sccn-core` on inputs defined by integer
//! formulas (written out again on the Python side) and compares with the committed
//! `tests/goldens/core_goldens.json`, so a change of the core's bits fails here first and the
//! Python side keeps checking against what the core really does. `SCCN_BLESS=1` rewrites the file.

#![allow(clippy::expect_used)] // test code: a failed expectation is a failed test

use sccn_core::colorcode::{ColorCodeMode, ColorCodeSpec};
use sccn_core::contour::{ContourParams, contour_map, contour_scores};
use sccn_core::crop::{CropParams, CropSources, crop_for_colorcode};
use sccn_core::image::{GrayView, GrayViewMut, PlanarF32View, PlanarF32ViewMut, Rgb8View};
use sccn_core::mask::ObjectBox;
use sccn_tests::reference_images::sobel_test_rgb;
use serde_json::{Value, json};
use sha2::{Digest, Sha256};
use std::path::PathBuf;

/// Probability planes by formula: plane c at (x, y) = ((x * 3 + y * 5 + c * 17) % 100) / 100.
fn formula_probabilities(channels: usize, w: usize, h: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(channels * w * h);
    for c in 0..channels {
        for y in 0..h {
            for x in 0..w {
                out.push(((x * 3 + y * 5 + c * 17) % 100) as f32 / 100.0);
            }
        }
    }
    out
}

fn sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn f32_bits(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn contour_golden(w: usize, h: usize, threshold: u32) -> Value {
    let rgb = sobel_test_rgb(w, h);
    let view = Rgb8View::packed(&rgb, w, h).expect("formula image is w x h");
    let mut scores = vec![0u32; w * h];
    contour_scores(&view, &mut scores).expect("scores buffer is w x h");
    let mut map = vec![0u8; w * h];
    let mut out = GrayViewMut::packed(&mut map, w, h).expect("map buffer is w x h");
    let count = contour_map(&view, &ContourParams { threshold }, &mut out).expect("same size");
    let score_bytes: Vec<u8> = scores.iter().flat_map(|s| s.to_le_bytes()).collect();
    json!({
        "image": "bench_sobel.test_image_rgb", "width": w, "height": h, "threshold": threshold,
        "scores_u32le_sha256": sha256(&score_bytes), "map_u8_sha256": sha256(&map), "count": count,
        "scores_first_row_16": &scores[..16.min(w)],
    })
}

fn colorcode_golden(mode: ColorCodeMode, sym_axes: [bool; 3]) -> Value {
    // A proper rotation (about z by 30 degrees, then x by -20), written out in f32.
    let (c1, s1) = (0.866_025_4_f32, 0.5_f32);
    let (c2, s2) = (0.939_692_6_f32, -0.342_020_15_f32);
    let r_sym = [
        [c1, -s1, 0.0],
        [c2 * s1, c2 * c1, -s2],
        [s2 * s1, s2 * c1, c2],
    ];
    let spec = ColorCodeSpec {
        mode,
        r_sym,
        box_min: [-41.5, -30.25, -17.0],
        box_size: [83.0, 61.5, 35.75],
        sym_axes,
    };
    spec.validate().expect("golden spec is valid");
    let mut points = Vec::new();
    let mut codes = Vec::new();
    let mut signs = Vec::new();
    let mut decoded = Vec::new();
    for k in 0..64i32 {
        // Points spread through (and a little beyond) the box, by formula.
        let p = [
            ((k * 37) % 97 - 48) as f32 * 0.91,
            ((k * 53) % 71 - 35) as f32 * 0.87,
            ((k * 29) % 41 - 20) as f32 * 0.83,
        ];
        let c = spec.encode(p);
        points.push(p.to_vec());
        codes.push(c.code.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
        signs.push(c.sign.to_vec());
        decoded.push(
            spec.decode(c.code, c.sign)
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>(),
        );
    }
    json!({
        "mode": mode.name(), "sym_axes": sym_axes, "r_sym": r_sym, "box_min": spec.box_min,
        "box_size": spec.box_size, "points": points, "code_f32_bits": codes, "signs": signs,
        "decoded_f32_bits": decoded,
    })
}

fn crop_golden(bbox: ObjectBox, prob_downscale: usize) -> Value {
    let (w, h) = (160usize, 120usize);
    let rgb = sobel_test_rgb(w, h);
    let rgb_view = Rgb8View::packed(&rgb, w, h).expect("w x h");
    let mut cmap = vec![0u8; w * h];
    let mut cmut = GrayViewMut::packed(&mut cmap, w, h).expect("w x h");
    contour_map(&rgb_view, &ContourParams { threshold: 3000 }, &mut cmut).expect("same size");
    let (pw, ph) = (w.div_ceil(prob_downscale), h.div_ceil(prob_downscale));
    let probs = formula_probabilities(3, pw, ph);
    let objects = [1usize, 2];
    let src = CropSources {
        rgb: rgb_view,
        contour: GrayView::packed(&cmap, w, h).expect("w x h"),
        probabilities: PlanarF32View::packed(&probs, 3, pw, ph).expect("3 planes"),
        prob_downscale,
        target: 2,
        objects: &objects,
    };
    let s = 64usize;
    let channels = 5 + objects.len();
    let mut tensor = vec![0f32; channels * s * s];
    let mut tview = PlanarF32ViewMut::packed(&mut tensor, channels, s, s).expect("tensor");
    let mut ccrop = vec![0u8; s * s];
    let mut cview = GrayViewMut::packed(&mut ccrop, s, s).expect("contour crop");
    let mut rgbcrop = vec![0u8; s * s * 3];
    let t = crop_for_colorcode(
        &src,
        &bbox,
        &CropParams { size: s },
        &mut tview,
        Some(&mut cview),
        Some(&mut rgbcrop),
    )
    .expect("golden crop is valid");
    json!({
        "image": "bench_sobel.test_image_rgb", "width": w, "height": h, "contour_threshold": 3000,
        "probabilities": "((x * 3 + y * 5 + c * 17) % 100) / 100 as f32, 3 planes",
        "prob_downscale": prob_downscale, "target": 2, "objects": objects,
        "box": [bbox.x0, bbox.y0, bbox.x1, bbox.y1], "size": s,
        "scale_f64_bits": t.scale.to_bits(), "offset": t.offset,
        "tensor_f32le_sha256": sha256(&f32_bits(&tensor)),
        "tensor_row0_f32_bits": tensor[s * (s / 2)..s * (s / 2) + 16].iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        "contour_crop_sha256": sha256(&ccrop), "rgb_crop_sha256": sha256(&rgbcrop),
    })
}

fn goldens() -> Value {
    let b = |x0, y0, x1, y1| ObjectBox { x0, y0, x1, y1 };
    json!({
        "about": "sccn-core outputs on formula inputs; written by tests/tests/python_goldens.rs (SCCN_BLESS=1), checked by training/tests/test_core_goldens.py",
        "contour": [contour_golden(97, 61, 1500), contour_golden(640, 480, 5760), contour_golden(33, 2, 900)],
        "colorcode": [
            colorcode_golden(ColorCodeMode::Standard, [false; 3]),
            colorcode_golden(ColorCodeMode::Anisotropic, [false; 3]),
            colorcode_golden(ColorCodeMode::SymmetricAnisotropic, [true, false, false]),
            colorcode_golden(ColorCodeMode::SymmetricAnisotropic, [false, true, true]),
        ],
        "crop": [crop_golden(b(40, 24, 112, 72), 2), crop_golden(b(0, 8, 24, 120), 1), crop_golden(b(150, 0, 160, 9), 2)],
    })
}

fn golden_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("goldens/core_goldens.json")
}

#[test]
fn python_goldens_match_the_core() {
    // Compared as text: serde_json's default float parser is not correctly rounded, so parsed
    // values could differ in the last bit while the written file is exact.
    let now = serde_json::to_string_pretty(&goldens()).expect("json") + "\n";
    let path = golden_path();
    if std::env::var_os("SCCN_BLESS").is_some() {
        std::fs::write(&path, &now).expect("write goldens");
    }
    let committed = std::fs::read_to_string(&path).expect("tests/goldens/core_goldens.json exists");
    assert!(
        committed == now,
        "the core's bits changed; check why, then rerun with SCCN_BLESS=1 and rerun the Python tests"
    );
}

#[test]
fn goldens_are_not_degenerate() {
    let g = goldens();
    // The contour goldens must hold real contours, and colour codes must differ between modes.
    for c in g["contour"].as_array().expect("array") {
        assert!(c["count"].as_u64().expect("count") > 0, "{c}");
    }
    let cc = g["colorcode"].as_array().expect("array");
    assert_ne!(cc[0]["code_f32_bits"], cc[1]["code_f32_bits"]);
    assert_ne!(cc[1]["code_f32_bits"], cc[2]["code_f32_bits"]);
    // Decoding returns the points (to f32 rounding) for the points inside the box.
    let spec_pts = cc[1]["points"].as_array().expect("points");
    let dec = cc[1]["decoded_f32_bits"].as_array().expect("decoded");
    for (p, d) in spec_pts.iter().zip(dec) {
        for i in 0..3 {
            let pv = p[i].as_f64().expect("f") as f32;
            let dv = f32::from_bits(d[i].as_u64().expect("bits") as u32);
            assert!((pv - dv).abs() <= 1e-3 * (1.0 + pv.abs()), "{pv} vs {dv}");
        }
    }
}
