//! `sccn diagnose` end to end on the LM-O sample frame (a one-frame BOP scene) with the test-only
//! package (fixtures/test-package: hand-set nets, meaningless poses, the ape only): the table's
//! layout and counts, the ground-truth-mask planes, and clean failures for missing files.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};

mod common;
use common::{root, sccn, text};

const PACKAGE: &str = "fixtures/test-package";

/// A 60 mm cube as an ASCII PLY (the metrics need model points; the test package's poses are
/// meaningless anyway).
fn cube_ply() -> String {
    let mut s = String::from(
        "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\n\
         property float z\nelement face 12\nproperty list uchar int vertex_indices\nend_header\n",
    );
    for i in 0..8 {
        let c = |b: usize| if i & b != 0 { 30.0 } else { -30.0 };
        s += &format!("{} {} {}\n", c(1), c(2), c(4));
    }
    for f in [
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ] {
        s += &format!("3 {} {} {}\n", f[0], f[1], f[2]);
    }
    s
}

/// The sample frame as `DATASET/test/000002` with its ground truth and a cube for the ape.
fn dataset(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sccn-diagnose-{tag}-{}", std::process::id()));
    let scene = d.join("test/000002");
    std::fs::create_dir_all(scene.join("rgb")).unwrap();
    std::fs::create_dir_all(d.join("models")).unwrap();
    let s = root().join("fixtures/lmo-sample");
    std::fs::copy(s.join("rgb/000038.png"), scene.join("rgb/000038.png")).unwrap();
    for f in ["scene_gt.json", "scene_camera.json", "scene_gt_info.json"] {
        std::fs::copy(s.join(f), scene.join(f)).unwrap();
    }
    std::fs::copy(
        s.join("models_info.json"),
        d.join("models/models_info.json"),
    )
    .unwrap();
    std::fs::write(d.join("models/obj_000001.ply"), cube_ply()).unwrap();
    d
}

/// The cells of the table row that starts with `prefix`.
fn row(out: &str, prefix: &str) -> Vec<String> {
    let line = out
        .lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("no row {prefix:?} in\n{out}"));
    line.trim_matches('|')
        .split('|')
        .map(|c| c.trim().to_string())
        .collect()
}

fn scene_arg(d: &Path) -> String {
    d.join("test/000002").display().to_string()
}

#[test]
fn table_counts_the_frame_per_scene() {
    let d = dataset("table");
    // A targets file of the ape (the sample's own lists the other seven objects).
    let targets = d.join("targets.json");
    std::fs::write(
        &targets,
        r#"[{"im_id": 38, "inst_count": 1, "obj_id": 1, "scene_id": 2}]"#,
    )
    .unwrap();
    let out_md = d.join("diag.md");
    let with_targets = format!("{}={}", scene_arg(&d), targets.display());
    let o = sccn(&[
        "diagnose",
        "--model",
        PACKAGE,
        "--scene",
        &scene_arg(&d),
        "--scene",
        &with_targets,
        "--out",
        out_md.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    assert_eq!(std::fs::read_to_string(&out_md).unwrap(), out);
    let ape = row(&out, "| 1 | ape |");
    // obj, name, then 7 cells per scene.
    assert_eq!(ape.len(), 2 + 2 * 7, "{ape:?}");
    // The frame holds one ape, and the targets file lists it: one target in each.
    assert_eq!(ape[2], "1");
    assert_eq!(ape[9], "1");
    // The same frame and nets: the detection columns agree between the two scenes.
    assert_eq!(ape[3..7], ape[10..14]);
    // Percentages and rates parse (or are "-" where nothing was counted).
    for c in &ape[3..] {
        assert!(c == "-" || c.parse::<f64>().is_ok(), "{c}");
    }
    assert!(out.contains("[1] "), "{out}");
    assert!(out.contains("(1 frames)"), "{out}");
}

#[test]
fn ground_truth_mask_planes_need_the_masks() {
    let d = dataset("masks");
    let args = |s: &str| -> Vec<String> {
        [
            "diagnose", "--model", PACKAGE, "--scene", s, "--planes", "gt-mask",
        ]
        .iter()
        .map(|a| a.to_string())
        .collect()
    };
    let scene = scene_arg(&d);
    let a = args(&scene);
    let refs: Vec<&str> = a.iter().map(String::as_str).collect();
    let o = sccn(&refs);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("000038_000000.png") && err.contains("missing ground-truth visible mask"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    // Masks for every ground-truth entry (the ape's visible box filled): it runs.
    let info: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(d.join("test/000002/scene_gt_info.json")).unwrap(),
    )
    .unwrap();
    let dir = d.join("test/000002/mask_visib");
    std::fs::create_dir_all(&dir).unwrap();
    for (k, e) in info["38"].as_array().unwrap().iter().enumerate() {
        let b: Vec<i64> = e["bbox_visib"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_i64().unwrap())
            .collect();
        let img = image::GrayImage::from_fn(640, 480, |x, y| {
            let (x, y) = (i64::from(x), i64::from(y));
            let inside = k == 0 && x >= b[0] && x <= b[0] + b[2] && y >= b[1] && y <= b[1] + b[3];
            image::Luma([if inside { 255 } else { 0 }])
        });
        img.save(dir.join(format!("000038_{k:06}.png"))).unwrap();
    }
    let o = sccn(&refs);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    assert_eq!(row(&out, "| 1 | ape |")[2], "1");
    assert!(out.contains("ground-truth visible masks"), "{out}");
}

#[test]
fn missing_files_fail_cleanly() {
    let d = dataset("missing");
    std::fs::remove_file(d.join("test/000002/scene_gt_info.json")).unwrap();
    let o = sccn(&["diagnose", "--model", PACKAGE, "--scene", &scene_arg(&d)]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("scene_gt_info.json: missing"), "{err}");
    let o = sccn(&[
        "diagnose",
        "--model",
        PACKAGE,
        "--scene",
        "/nonexistent/test/000002",
    ]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("scene directory does not exist"), "{err}");
    let o = sccn(&[
        "diagnose",
        "--model",
        PACKAGE,
        "--scene",
        "/nonexistent/test/scene",
    ]);
    let (_, err) = text(&o);
    assert!(err.contains("not a BOP scene directory"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
