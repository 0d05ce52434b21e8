//! `sccn pose-bench` end to end on a tiny hand-made BOP split: a 60 mm cube (faces of different
//! colours on black) ray-cast at two poses, with its visible masks and 16-bit coordinate images,
//! run with the test-only package (fixtures/test-package: the ape's colour-code box, which holds
//! the cube, and a hand-set net).

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};

mod common;
use common::sccn;

const W: usize = 640;
const H: usize = 480;
const K: [f64; 9] = [
    572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0,
];
const HALF: f64 = 30.0;

fn rot(ax: f64, ay: f64, az: f64) -> [[f64; 3]; 3] {
    let (a, b, c) = (ax.to_radians(), ay.to_radians(), az.to_radians());
    let rx = [
        [1.0, 0.0, 0.0],
        [0.0, a.cos(), -a.sin()],
        [0.0, a.sin(), a.cos()],
    ];
    let ry = [
        [b.cos(), 0.0, b.sin()],
        [0.0, 1.0, 0.0],
        [-b.sin(), 0.0, b.cos()],
    ];
    let rz = [
        [c.cos(), -c.sin(), 0.0],
        [c.sin(), c.cos(), 0.0],
        [0.0, 0.0, 1.0],
    ];
    let mul = |p: [[f64; 3]; 3], q: [[f64; 3]; 3]| {
        [0, 1, 2].map(|i| [0, 1, 2].map(|j| (0..3).map(|k| p[i][k] * q[k][j]).sum::<f64>()))
    };
    mul(rz, mul(ry, rx))
}

/// The cube as an ASCII PLY: a 5 x 5 vertex grid per face with the face's normal, triangulated.
fn cube_ply() -> String {
    let mut verts = Vec::new();
    let mut faces = Vec::new();
    for axis in 0..3 {
        for sign in [-1.0, 1.0] {
            let base = verts.len();
            for i in 0..5 {
                for j in 0..5 {
                    let mut p = [0.0; 3];
                    p[axis] = sign * HALF;
                    p[(axis + 1) % 3] = -HALF + 15.0 * i as f64;
                    p[(axis + 2) % 3] = -HALF + 15.0 * j as f64;
                    let mut n = [0.0; 3];
                    n[axis] = sign;
                    verts.push((p, n));
                }
            }
            for i in 0..4 {
                for j in 0..4 {
                    let v = base + i * 5 + j;
                    faces.push([v, v + 5, v + 1]);
                    faces.push([v + 1, v + 5, v + 6]);
                }
            }
        }
    }
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\n\
         property float z\nproperty float nx\nproperty float ny\nproperty float nz\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        verts.len(),
        faces.len()
    );
    for (p, n) in &verts {
        s += &format!("{} {} {} {} {} {}\n", p[0], p[1], p[2], n[0], n[1], n[2]);
    }
    for f in &faces {
        s += &format!("3 {} {} {}\n", f[0], f[1], f[2]);
    }
    s
}

/// Ray-casts the cube at pose (r, t): RGB (face colours), visible mask, model points.
fn render(r: &[[f64; 3]; 3], t: [f64; 3]) -> (Vec<u8>, Vec<u8>, Vec<[f64; 3]>) {
    let mut rgb = vec![0u8; W * H * 3];
    let mut mask = vec![0u8; W * H];
    let mut coord = vec![[0.0; 3]; W * H];
    // Camera centre and rays in the model frame: o = -R^T t, d = R^T K^-1 (u, v, 1).
    let rt = |v: [f64; 3]| [0, 1, 2].map(|j| (0..3).map(|i| r[i][j] * v[i]).sum::<f64>());
    let o = rt([-t[0], -t[1], -t[2]]);
    let colours = [
        [230, 60, 60],
        [60, 230, 60],
        [60, 60, 230],
        [230, 230, 60],
        [60, 230, 230],
        [230, 60, 230],
    ];
    for v in 0..H {
        for u in 0..W {
            let d = rt([
                (u as f64 + 0.5 - K[2]) / K[0],
                (v as f64 + 0.5 - K[5]) / K[4],
                1.0,
            ]);
            let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
            for i in 0..3 {
                let (a, b) = ((-HALF - o[i]) / d[i], (HALF - o[i]) / d[i]);
                lo = lo.max(a.min(b));
                hi = hi.min(a.max(b));
            }
            if lo > hi || lo <= 0.0 {
                continue;
            }
            let x = [0, 1, 2].map(|i| o[i] + lo * d[i]);
            let axis = (0..3)
                .max_by(|&a, &b| x[a].abs().total_cmp(&x[b].abs()))
                .unwrap();
            let face = 2 * axis + usize::from(x[axis] > 0.0);
            let k = v * W + u;
            // A checker on each face gives the contour stage texture edges too.
            let a = ((x[(axis + 1) % 3] + 60.0) / 20.0) as i64
                + ((x[(axis + 2) % 3] + 60.0) / 20.0) as i64;
            let shade = if a % 2 == 0 { 1.0 } else { 0.7 };
            for c in 0..3 {
                rgb[3 * k + c] = (f64::from(colours[face][c]) * shade) as u8;
            }
            mask[k] = 255;
            coord[k] = x;
        }
    }
    (rgb, mask, coord)
}

fn write_png(path: &Path, w: usize, h: usize, color: image::ColorType, bytes: &[u8]) {
    image::save_buffer(path, bytes, w as u32, h as u32, color).unwrap();
}

/// The split `DATA/test_synth/000000` with two images of the cube.
fn dataset(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sccn-pose-bench-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let scene = d.join("test_synth").join("000000");
    for sub in ["rgb", "mask_visib", "coord"] {
        std::fs::create_dir_all(scene.join(sub)).unwrap();
    }
    std::fs::create_dir_all(d.join("models")).unwrap();
    std::fs::write(d.join("models").join("obj_000001.ply"), cube_ply()).unwrap();
    std::fs::write(
        d.join("models").join("models_info.json"),
        r#"{"1": {"diameter": 103.923, "min_x": -30.0, "min_y": -30.0, "min_z": -30.0, "size_x": 60.0, "size_y": 60.0, "size_z": 60.0}}"#,
    )
    .unwrap();
    let poses = [
        (rot(25.0, -30.0, 10.0), [-20.0, 15.0, 520.0]),
        (rot(-40.0, 20.0, 70.0), [35.0, -10.0, 610.0]),
    ];
    let (mut gt, mut info, mut cams) = (vec![], vec![], vec![]);
    for (im, (r, t)) in poses.iter().enumerate() {
        let (rgb, mask, coord) = render(r, *t);
        write_png(
            &scene.join("rgb").join(format!("{im:06}.png")),
            W,
            H,
            image::ColorType::Rgb8,
            &rgb,
        );
        write_png(
            &scene.join("mask_visib").join(format!("{im:06}_000000.png")),
            W,
            H,
            image::ColorType::L8,
            &mask,
        );
        let mut c16 = Vec::with_capacity(W * H * 6);
        for x in &coord {
            for v in x {
                let q = (((v + HALF) / 60.0 * 65535.0).round().clamp(0.0, 65535.0)) as u16;
                c16.extend_from_slice(&q.to_ne_bytes());
            }
        }
        write_png(
            &scene.join("coord").join(format!("{im:06}_000000.png")),
            W,
            H,
            image::ColorType::Rgb16,
            &c16,
        );
        let n = mask.iter().filter(|&&m| m != 0).count();
        let rf: Vec<f64> = r.iter().flatten().copied().collect();
        gt.push(format!(
            r#""{im}": [{{"cam_R_m2c": {rf:?}, "cam_t_m2c": {t:?}, "obj_id": 1}}]"#
        ));
        info.push(format!(
            r#""{im}": [{{"bbox_obj": [0, 0, 1, 1], "bbox_visib": [0, 0, 1, 1], "px_count_all": {n}, "px_count_valid": {n}, "px_count_visib": {n}, "visib_fract": 1.0}}]"#
        ));
        cams.push(format!(r#""{im}": {{"cam_K": {K:?}, "depth_scale": 1.0}}"#));
    }
    for (name, items) in [
        ("scene_gt.json", gt),
        ("scene_gt_info.json", info),
        ("scene_camera.json", cams),
    ] {
        std::fs::write(scene.join(name), format!("{{{}}}", items.join(", "))).unwrap();
    }
    d
}

fn rows(path: &Path) -> Vec<serde_json::Value> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v.as_array().unwrap().clone()
}

#[test]
fn exact_codes_give_exact_poses_and_runs_repeat() {
    let d = dataset("exact");
    let (j1, j2) = (d.join("a.json"), d.join("b.json"));
    let run = |json: &Path| {
        sccn(&[
            "--threads",
            "1",
            "pose-bench",
            "--model",
            "fixtures/test-package",
            "--bop",
            d.to_str().unwrap(),
            "--codes",
            "exact,noise:0.05,shrink:0.05,net",
            "--stage",
            "spec",
            "--stage",
            "points=both,margin=2,window=2,thr-crop=2,snap=32,rescale=1",
            "--json",
            json.to_str().unwrap(),
        ])
    };
    let out = run(&j1);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("| codes | stage | 1 | mean |"), "{stdout}");
    let r = rows(&j1);
    assert_eq!(r.len(), 8, "4 code sources x 2 stages");
    for row in &r {
        assert_eq!(row["crops"]["1"], 2);
    }
    // Exact codes of a cube seen whole: every pose within 0.1 d, depth right to 0.1% (SPEC) and
    // 1% (snapped onto the sharp-edged cube's table and rescaled).
    for (row, tol) in r[..2].iter().zip([1e-3, 1e-2]) {
        assert_eq!(row["codes"], "exact");
        assert_eq!(row["add_percent"]["1"], 100.0, "{row}");
        let depth: Vec<f64> = row["depth_ratio"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!(depth.iter().all(|q| (q - 1.0).abs() < tol), "{row}");
    }
    // A 5% shrinkage moves the plain pose by ~5% of 520-610 mm, over 0.1 d; the rescaled stage
    // takes most of it back (not all on a cube: its silhouette is sharp edges, where the surface
    // table's nearest vertex may sit on the other face).
    let median_depth = |row: &serde_json::Value| row["depth_ratio"][1].as_f64().unwrap();
    assert_eq!(r[4]["codes"], "shrink:0.05");
    assert_eq!(r[4]["add_percent"]["1"], 0.0, "{}", r[4]);
    assert!((median_depth(&r[4]) - 0.95).abs() < 0.01, "{}", r[4]);
    assert!((median_depth(&r[5]) - 1.0).abs() < 0.03, "{}", r[5]);
    // Same command, same rows (times aside).
    let out2 = run(&j2);
    assert!(out2.status.success());
    let strip = |mut v: Vec<serde_json::Value>| {
        for row in &mut v {
            row.as_object_mut().unwrap().remove("time_us");
        }
        v
    };
    assert_eq!(strip(r), strip(rows(&j2)));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_arguments_fail_cleanly() {
    let d = dataset("bad");
    let base = [
        "pose-bench",
        "--model",
        "fixtures/test-package",
        "--bop",
        d.to_str().unwrap(),
    ];
    for (extra, want) in [
        (vec!["--codes", "wobble:1"], "bad code error model"),
        (
            vec!["--codes", "net", "--crop-size", "64"],
            "--crop-size 64 with net codes",
        ),
        (vec!["--stage", "window=99"], "code window radius 99"),
        (vec!["--split", "nope"], "nope"),
    ] {
        let mut args: Vec<&str> = base.to_vec();
        args.extend(extra);
        let out = sccn(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let _ = std::fs::remove_dir_all(&d);
}
