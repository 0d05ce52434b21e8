//! The `sccn` binary end to end: the demo command on the LM-O sample frame with the test-only
//! package (fixtures/test-package: hand-set nets, meaningless poses), and every kind of bad input
//! the issue lists: a clear message, exit code 1, never a panic.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::{root, sccn, text, tmp};

/// Exit code 1, the message on stderr, no panic.
fn assert_clean_failure(o: &Output, needle: &str) {
    let (out, err) = text(o);
    assert_eq!(o.status.code(), Some(1), "stdout {out}\nstderr {err}");
    assert!(err.contains(needle), "stderr lacks {needle:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

const FRAME: &str = "fixtures/lmo-sample/rgb/000038.png";
const PACKAGE: &str = "fixtures/test-package";

#[test]
fn help_has_examples() {
    let o = sccn(&["--help"]);
    let (out, _) = text(&o);
    assert!(o.status.success());
    assert!(out.contains("Examples:") && out.contains("sccn estimate --model models/lmo"));
    for sub in ["estimate", "eval", "stages", "contours", "bench"] {
        assert!(out.contains(sub), "{sub} missing from --help");
    }
}

#[test]
fn estimate_end_to_end_writes_json_and_overlay() {
    let d = tmp("estimate");
    let json = d.join("poses.json");
    let overlay = d.join("overlay.png");
    let o = sccn(&[
        "estimate",
        "--model",
        PACKAGE,
        "--image",
        FRAME,
        "--camera",
        "fixtures/lmo-sample/camera.json",
        "--json",
        json.to_str().unwrap(),
        "--overlay",
        overlay.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json written")).expect("json");
    let frame = &v[0];
    assert_eq!(frame["objects"][0]["obj_id"], 1);
    assert_eq!(frame["objects"][0]["name"], "ape");
    // The test nets mark contour cells as the object: it is present, with poses that are
    // rotations (whatever they are worth).
    assert_eq!(frame["objects"][0]["present"], true);
    for p in frame["objects"][0]["poses"].as_array().expect("poses") {
        let r: Vec<f64> = p["R"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let det = r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6])
            + r[2] * (r[3] * r[7] - r[4] * r[6]);
        assert!((det - 1.0).abs() < 1e-6, "det {det}");
        assert!(p["score"].as_f64().unwrap() <= 1.0);
    }
    assert_eq!(frame["timings_ms"].as_array().unwrap().len(), 8);
    let img = image::open(&overlay).expect("overlay png").to_rgb8();
    assert_eq!(img.dimensions(), (640, 480));
}

#[test]
fn contours_writes_a_binary_map() {
    let d = tmp("contours");
    let out = d.join("c.png");
    let o = sccn(&[
        "contours",
        "--image",
        FRAME,
        "--threshold",
        "5760",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{:?}", text(&o));
    let map = image::open(&out).expect("png").to_luma8();
    let on = map.pixels().filter(|p| p.0[0] == 255).count();
    assert!(map.pixels().all(|p| p.0[0] == 0 || p.0[0] == 255));
    // A cluttered real frame has edges, but not everywhere.
    assert!(on > 1000 && on < 640 * 480 / 2, "{on} contour pixels");
    // A threshold above the largest score gives an empty map.
    let o = sccn(&[
        "contours",
        "--image",
        FRAME,
        "--threshold",
        "146880",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let map = image::open(&out).expect("png").to_luma8();
    assert!(map.pixels().all(|p| p.0[0] == 0));
}

#[test]
fn stages_writes_one_picture_per_stage() {
    let d = tmp("stages");
    let o = sccn(&[
        "stages",
        "--model",
        PACKAGE,
        "--image",
        FRAME,
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{:?}", text(&o));
    for prefix in [
        "01_contours",
        "02_probability",
        "03_cells",
        "04_crop",
        "05_colorcode",
        "06_symmetry",
        "07_points",
        "08_overlay",
    ] {
        let found = std::fs::read_dir(&d)
            .unwrap()
            .any(|e| e.unwrap().file_name().to_string_lossy().starts_with(prefix));
        assert!(found, "no {prefix}*.png");
    }
}

/// `sccn --threads 1 bench` on the test package and the sample frame with `extra` arguments;
/// asserts it succeeds and returns its stdout.
fn bench_ok(extra: &[&str]) -> String {
    let mut args = vec![
        "--threads",
        "1",
        "bench",
        "--model",
        PACKAGE,
        "--image",
        FRAME,
    ];
    args.extend_from_slice(extra);
    let o = sccn(&args);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{extra:?}: {out}\n{err}");
    out
}

#[test]
fn bench_prints_a_percentile_table() {
    let o = sccn(&[
        "bench", "--model", PACKAGE, "--image", FRAME, "--frames", "3", "--warmup", "1",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    for row in [
        "contours",
        "seg_net",
        "cc_net",
        "pose",
        "total",
        "p99 ms",
        "max / p50",
    ] {
        assert!(out.contains(row), "{row} missing: {out}");
    }
    // Linux has a thread CPU clock: every frame is classed as on or off the CPU.
    if cfg!(target_os = "linux") {
        let line = out
            .lines()
            .find(|l| l.starts_with("frames off the CPU"))
            .unwrap_or_else(|| panic!("no off-CPU line: {out}"));
        let (preempted, kept) = (
            line.split(": ").nth(1).and_then(|r| r.split(' ').next()),
            line.split("the other ")
                .nth(1)
                .and_then(|r| r.split(':').next()),
        );
        let count = |x: Option<&str>| x.and_then(|v| v.parse::<usize>().ok());
        assert_eq!(
            count(preempted).zip(count(kept)).map(|(p, k)| p + k),
            Some(3),
            "{line}"
        );
    }
}

#[test]
fn bench_writes_every_frame_to_the_frames_csv() {
    // Two workers (each warmed up on its own thread, here with no warm-up at all): the CSV
    // holds every timed frame once, in frame order, and its stage times add up to at most the
    // frame's total.
    let d = tmp("bench-csv");
    let csv = d.join("frames.csv");
    let out = bench_ok(&[
        "--frames",
        "5",
        "--warmup",
        "0",
        "--workers",
        "2",
        "--frames-csv",
        csv.to_str().unwrap(),
    ]);
    if cfg!(target_os = "linux") {
        assert!(
            out.contains("kernel accounting of the timed frames (worker threads): "),
            "{out}"
        );
    }
    let body = std::fs::read_to_string(&csv).unwrap();
    let mut lines = body.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        &header[..8],
        &[
            "frame",
            "total_ms",
            "cpu_ms",
            "late_ms",
            "system_ms",
            "minor_faults",
            "major_faults",
            "involuntary_switches"
        ]
    );
    assert!(
        header.contains(&"seg_net_ms") && header.contains(&"pose_ms"),
        "{header:?}"
    );
    // Without --rate the late_ms column is empty (NaN here).
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|v| {
                    if v.is_empty() {
                        f64::NAN
                    } else {
                        v.parse::<f64>().unwrap()
                    }
                })
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), 5);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), header.len());
        assert_eq!(r[0], i as f64);
        assert!(r[3].is_nan(), "{r:?}");
        let stages: f64 = r[8..].iter().sum();
        assert!(r[1] > 0.0 && stages <= r[1] * 1.001 + 0.01, "{r:?}");
        // Kernel time is part of the thread's CPU time (sampled at the tick, so a frame may hold
        // up to a tick more than it ran); counts are whole.
        assert!(r[4] >= 0.0 && r[4] <= r[2] + 10.0, "{r:?}");
        assert!(
            r[5..8].iter().all(|c| *c >= 0.0 && c.fract() == 0.0),
            "{r:?}"
        );
    }
    // An unwritable path is an error, after the run, naming the file.
    let o = sccn(&[
        "bench",
        "--model",
        PACKAGE,
        "--image",
        FRAME,
        "--frames",
        "1",
        "--frames-csv",
        "/nonexistent-dir/frames.csv",
    ]);
    let (_, err) = text(&o);
    assert!(!o.status.success());
    assert!(err.contains("/nonexistent-dir/frames.csv"), "{err}");
}

#[test]
fn bench_probes_the_machine_next_to_every_frame() {
    // `--probe`: six machine probes after every timed frame, as columns of the CSV (after the
    // stages) and as the split of the summary; without it the CSV has no probe column.
    let d = tmp("bench-probe");
    let csv = d.join("frames.csv");
    let out = bench_ok(&[
        "--frames",
        "4",
        "--warmup",
        "1",
        "--probe",
        "--frames-csv",
        csv.to_str().unwrap(),
    ]);
    assert!(
        out.contains("machine probes after each frame, p50: alu "),
        "{out}"
    );
    assert!(out.contains("dram ") && out.contains("stream "), "{out}");
    assert!(
        out.contains("frames over 1.3x the median (the other "),
        "{out}"
    );
    // Each summary is one line of single-spaced words (a lost string continuation once left
    // runs of spaces in it).
    for l in out
        .lines()
        .filter(|l| l.starts_with("machine probes") || l.starts_with("next to the"))
    {
        assert!(!l.contains("  "), "{l}");
    }
    if cfg!(target_os = "linux") {
        assert!(out.contains("steal time over the run (all CPUs"), "{out}");
    }
    let body = std::fs::read_to_string(&csv).unwrap();
    let mut lines = body.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let probes = ["alu", "simd", "l2", "l3", "dram", "stream"].map(|p| format!("probe_{p}_us"));
    let tail: Vec<String> = header[header.len() - 6..]
        .iter()
        .map(|h| h.to_string())
        .collect();
    assert_eq!(tail, probes, "{header:?}");
    let mut n = 0;
    for l in lines {
        let v: Vec<&str> = l.split(',').collect();
        assert_eq!(v.len(), header.len(), "{l}");
        for us in &v[v.len() - 6..] {
            let us: f64 = us.parse().unwrap();
            assert!(us > 0.0 && us.is_finite(), "{l}");
        }
        n += 1;
    }
    assert_eq!(n, 4);
    bench_ok(&[
        "--frames",
        "1",
        "--warmup",
        "0",
        "--frames-csv",
        csv.to_str().unwrap(),
    ]);
    let body = std::fs::read_to_string(&csv).unwrap();
    assert!(!body.contains("probe_"), "{body}");
}

#[test]
fn bench_with_two_workers_reports_the_stream_throughput() {
    // Two sessions run frames from one queue; each frame is checked against the warm-up
    // frame's detections inside the bench (a mismatch fails the run).
    let out = bench_ok(&["--frames", "6", "--warmup", "1", "--workers", "2"]);
    assert!(
        out.contains("6 frames of") && out.contains("2 workers"),
        "{out}"
    );
    let line = out
        .lines()
        .find(|l| l.starts_with("throughput (6 frames /"))
        .unwrap_or_else(|| panic!("no throughput line: {out}"));
    let fps: f64 = line
        .rsplit(": ")
        .next()
        .and_then(|v| v.trim_end_matches(" FPS").parse().ok())
        .unwrap_or_else(|| panic!("unparsable: {line}"));
    assert!(fps > 0.0 && fps.is_finite(), "{line}");
    let o = sccn(&[
        "bench",
        "--model",
        PACKAGE,
        "--image",
        FRAME,
        "--workers",
        "0",
    ]);
    assert_clean_failure(&o, "--workers must be at least 1");
}

#[test]
fn truncated_and_unreadable_images_fail_cleanly() {
    let d = tmp("badimg");
    let bytes = std::fs::read(root().join(FRAME)).unwrap();
    let cut = d.join("cut.png");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let o = sccn(&[
        "estimate",
        "--model",
        PACKAGE,
        "--image",
        cut.to_str().unwrap(),
    ]);
    assert_clean_failure(&o, "cannot decode image");
    let o = sccn(&[
        "estimate",
        "--model",
        PACKAGE,
        "--image",
        "/nonexistent/x.png",
    ]);
    assert_clean_failure(&o, "cannot read image /nonexistent/x.png");
}

#[test]
fn image_of_another_size_fails_cleanly() {
    let d = tmp("size");
    let small = d.join("small.png");
    image::RgbImage::new(320, 240).save(&small).unwrap();
    let o = sccn(&[
        "estimate",
        "--model",
        PACKAGE,
        "--image",
        small.to_str().unwrap(),
    ]);
    assert_clean_failure(&o, "image is 320x240, package test-package expects 640x480");
}

#[test]
fn unknown_object_id_fails_cleanly() {
    let o = sccn(&[
        "estimate",
        "--model",
        PACKAGE,
        "--image",
        FRAME,
        "--objects",
        "1,99",
    ]);
    assert_clean_failure(&o, "unknown object id 99");
}

/// A copy of the test package with `seg.onnx` replaced by `net`.
fn package_with_seg(tag: &str, net: &Path) -> PathBuf {
    let d = tmp(tag);
    for f in ["manifest.json", "cc.onnx"] {
        std::fs::copy(root().join(PACKAGE).join(f), d.join(f)).unwrap();
    }
    std::fs::copy(net, d.join("seg.onnx")).unwrap();
    d
}

#[test]
fn model_file_of_the_wrong_shape_fails_cleanly() {
    let pkg = package_with_seg("shape", &root().join(PACKAGE).join("cc.onnx"));
    let o = sccn(&[
        "estimate",
        "--model",
        pkg.to_str().unwrap(),
        "--image",
        FRAME,
    ]);
    assert_clean_failure(&o, "seg.onnx");
    let (_, err) = text(&o);
    assert!(
        err.contains("1x4x240x320") && err.contains("[1, 5, 128, 128]"),
        "{err}"
    );
}

#[test]
fn nan_in_a_net_output_fails_cleanly() {
    let pkg = package_with_seg(
        "nan",
        &root().join("runner-host/tests/fixtures/seg_nan.onnx"),
    );
    let o = sccn(&[
        "estimate",
        "--model",
        pkg.to_str().unwrap(),
        "--image",
        FRAME,
    ]);
    assert_clean_failure(&o, "non-finite");
}

/// A NaN out of the colour-code net fails the frame cleanly on one thread and on the instance
/// threads (the test package's frame has 4 detections: both threads see the error).
#[test]
fn nan_in_the_colour_code_net_fails_cleanly_on_instance_threads() {
    let d = tmp("cc-nan");
    for f in ["manifest.json", "seg.onnx"] {
        std::fs::copy(root().join(PACKAGE).join(f), d.join(f)).unwrap();
    }
    std::fs::copy(
        root().join("runner-host/tests/fixtures/cc_nan.onnx"),
        d.join("cc.onnx"),
    )
    .unwrap();
    for threads in ["1", "2"] {
        let o = sccn(&[
            "estimate",
            "--model",
            d.to_str().unwrap(),
            "--image",
            FRAME,
            "--instance-threads",
            threads,
        ]);
        assert_clean_failure(&o, "non-finite");
        assert!(text(&o).1.contains("colour-code net"), "{:?}", text(&o));
    }
    let o = sccn(&[
        "estimate",
        "--model",
        PACKAGE,
        "--image",
        FRAME,
        "--instance-threads",
        "0",
    ]);
    assert_clean_failure(&o, "instance threads must be at least 1");
}

/// `bench` on the instance threads: every timed frame's detections are checked against a
/// one-thread run of the frame (the bench fails on a difference) and the header says how many
/// threads ran them.
#[test]
fn bench_on_instance_threads_checks_every_frame_against_one_thread() {
    let out = bench_ok(&["--frames", "6", "--warmup", "1", "--instance-threads", "2"]);
    assert!(
        out.contains("4 detections per frame, 1 worker, 2 instance threads per worker"),
        "{out}"
    );
    assert!(out.contains("summed over the instance threads"), "{out}");
}

#[test]
fn missing_package_fails_cleanly() {
    let o = sccn(&["estimate", "--model", "/nonexistent/pkg", "--image", FRAME]);
    assert_clean_failure(&o, "/nonexistent/pkg/manifest.json");
}

/// A BOP dataset of the sample frame (scene 2) plus `extra_broken` unreadable frames, with the
/// LM-O models_info (the caller adds meshes).
fn dataset(tag: &str, extra_broken: &[u32]) -> PathBuf {
    let d = tmp(tag);
    let scene = d.join("test/000002");
    std::fs::create_dir_all(scene.join("rgb")).unwrap();
    std::fs::create_dir_all(d.join("models")).unwrap();
    let s = root().join("fixtures/lmo-sample");
    std::fs::copy(s.join("rgb/000038.png"), scene.join("rgb/000038.png")).unwrap();
    let mut gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(s.join("scene_gt.json")).unwrap()).unwrap();
    let mut cam: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(s.join("scene_camera.json")).unwrap())
            .unwrap();
    // Broken frames reuse frame 38's ground truth and camera.
    for id in extra_broken {
        std::fs::write(scene.join(format!("rgb/{id:06}.png")), b"\x89PNG broken").unwrap();
        gt[id.to_string()] = gt["38"].clone();
        cam[id.to_string()] = cam["38"].clone();
    }
    std::fs::write(scene.join("scene_gt.json"), gt.to_string()).unwrap();
    std::fs::write(scene.join("scene_camera.json"), cam.to_string()).unwrap();
    std::fs::copy(
        s.join("models_info.json"),
        d.join("models/models_info.json"),
    )
    .unwrap();
    d
}

/// The ape's LM-O evaluation mesh from the project's shared data beside the checkout
/// (`SCCN_SHARED` overrides), as CI lays it out; a missing file fails the test.
fn lmo_eval_mesh() -> PathBuf {
    let shared = std::env::var_os("SCCN_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared"));
    let mesh = shared.join("data/lmo/models_eval/obj_000001.ply");
    assert!(
        mesh.is_file(),
        "the LM-O mesh {} is missing (set SCCN_SHARED)",
        mesh.display()
    );
    mesh
}

#[test]
fn eval_skips_and_counts_a_bad_frame() {
    let mesh = lmo_eval_mesh();
    let d = dataset("eval", &[40]);
    std::fs::create_dir_all(d.join("models_eval")).unwrap();
    std::fs::copy(mesh, d.join("models_eval/obj_000001.ply")).unwrap();
    let csv = d.join("res.csv");
    let o = sccn(&[
        "eval",
        "--model",
        PACKAGE,
        "--bop",
        d.to_str().unwrap(),
        "--scene",
        "2",
        "--results",
        csv.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    assert!(out.contains("1 frame(s) skipped"), "{out}");
    assert!(out.contains("ADD(-S) %") && out.contains("mean"), "{out}");
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(
        rows.lines().next(),
        Some("scene_id,im_id,obj_id,score,R,t,time")
    );
}

#[test]
fn empty_dataset_fails_cleanly() {
    let d = tmp("empty");
    let scene = d.join("test/000002");
    std::fs::create_dir_all(&scene).unwrap();
    std::fs::write(scene.join("scene_gt.json"), "{}").unwrap();
    std::fs::write(scene.join("scene_camera.json"), "{}").unwrap();
    let o = sccn(&[
        "eval",
        "--model",
        PACKAGE,
        "--bop",
        d.to_str().unwrap(),
        "--scene",
        "2",
    ]);
    assert_clean_failure(&o, "no target frame");
    let o = sccn(&[
        "eval",
        "--model",
        PACKAGE,
        "--bop",
        "/nonexistent",
        "--scene",
        "2",
    ]);
    assert_clean_failure(&o, "scene directory does not exist");
}

#[test]
fn generic_kernels_are_pinned_and_give_a_result() {
    let d = tmp("generic");
    let json = d.join("p.json");
    let o = sccn(&[
        "--kernels",
        "generic",
        "--precision",
        "fp32",
        "estimate",
        "--model",
        PACKAGE,
        "--image",
        FRAME,
        "--json",
        json.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let backend = v[0]["backend"].as_str().unwrap();
    // tract's ISA set after the edit: the bare architecture, no SIMD feature left.
    if cfg!(target_arch = "x86_64") {
        assert!(backend.contains("kernels Generic (x86_64)"), "{backend}");
    }
    assert!(backend.contains("fp32"), "{backend}");
}

#[test]
fn int8_without_int8_files_fails_cleanly() {
    let o = sccn(&[
        "--precision",
        "int8",
        "estimate",
        "--model",
        PACKAGE,
        "--image",
        FRAME,
    ]);
    assert_clean_failure(&o, "no onnx_int8 file for the segmentation net");
}

/// FNV-1a over the little-endian bytes of every R and t value of every pose, in report order.
fn pose_bits_hash(v: &serde_json::Value) -> (u64, usize) {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut n = 0;
    for o in v[0]["objects"].as_array().unwrap() {
        for p in o["poses"].as_array().unwrap() {
            let r = p["R"].as_array().unwrap();
            let t = p["t"].as_array().unwrap();
            for x in r.iter().chain(t) {
                for b in x.as_f64().unwrap().to_le_bytes() {
                    h ^= u64::from(b);
                    h = h.wrapping_mul(0x0000_0100_0000_01b3);
                }
                n += 1;
            }
        }
    }
    (h, n)
}

/// Pose bits of `estimate` with tract's generic kernels (the same bits on any x86_64), fp32, on
/// the sample frame with `model` and `extra` arguments, at 1 and at 2 instance threads (the
/// detections split over two threads give the same bits); returns the one-thread hash after
/// checking the two agree.
fn golden_pose_bits(tag: &str, model: &str, extra: &[&str]) -> (u64, usize) {
    let json = tmp(tag).join("p.json");
    let mut hashes = Vec::new();
    for threads in ["1", "2"] {
        let mut args = vec![
            "--kernels",
            "generic",
            "--precision",
            "fp32",
            "estimate",
            "--instance-threads",
            threads,
            "--model",
            model,
            "--image",
            FRAME,
            "--json",
            json.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = sccn(&args);
        assert!(o.status.success(), "{threads} threads: {:?}", text(&o));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        hashes.push(pose_bits_hash(&v));
    }
    assert_eq!(hashes[0], hashes[1], "1 and 2 instance threads differ");
    hashes[0]
}

/// End-to-end golden of the pose bits: the committed sample frame, the test package, tract's
/// generic kernels (the same bits on any x86_64), fp32. Computed once by this code; checked for
/// plausibility by hand (4 detections of the "ape", proper rotations, the same boxes and inlier
/// counts as with the native kernels, translations within 1e-5 mm of the native run). Any change
/// of bits anywhere in the pipeline shows here; re-bless only with a reason (what changed each
/// time: benches/LOG.md, "Golden re-blessings").
#[test]
#[cfg_attr(
    not(target_arch = "x86_64"),
    ignore = "the golden bits are those of tract's generic kernels on x86_64"
)]
fn golden_pose_bits_with_generic_kernels() {
    // Pins the hash of the R and t bits of the test package's 4 poses (48 values).
    assert_eq!(
        golden_pose_bits("golden", PACKAGE, &[]),
        (0x6f41_0dac_2b69_2c1c, 48)
    );
}

/// End-to-end golden on the shipped package: the committed sample frame, `models/lmo`, tract's
/// generic kernels, fp32 -> pose bits. Checked by hand when blessed: 8 poses, the same
/// detections, point and inlier counts as with the native kernels, every pose field within
/// 0.002 of the native run. Retraining the package changes these bits: re-bless with the new package (what
/// changed each time: benches/LOG.md, "Golden re-blessings").
#[test]
#[cfg_attr(
    not(target_arch = "x86_64"),
    ignore = "the golden bits are those of tract's generic kernels on x86_64"
)]
fn golden_pose_bits_of_the_shipped_package() {
    // Pins the hash of the R and t bits of models/lmo's 8 poses (96 values).
    assert_eq!(
        golden_pose_bits(
            "golden-lmo",
            "models/lmo",
            &["--camera", "fixtures/lmo-sample/camera.json"]
        ),
        (0x85d2_a0c5_26d6_f691, 96)
    );
}

/// The first CPU this process may run on (Linux: `Cpus_allowed_list` of /proc/self/status).
fn first_allowed_cpu() -> String {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let list = status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .unwrap()
        .trim();
    list.chars().take_while(char::is_ascii_digit).collect()
}

/// Pinned, real-time frame threads change nothing in the results: the golden pose bits of the
/// test package with the frame thread and its instance thread pinned; with SCHED_FIFO and locked
/// memory too where the process may use them, else a refusal that says what is missing.
#[test]
#[cfg_attr(
    not(all(target_os = "linux", target_arch = "x86_64")),
    ignore = "thread placement is Linux-only and the golden bits are x86_64's"
)]
fn placed_frame_threads_give_the_golden_pose_bits() {
    let golden = (0x6f41_0dac_2b69_2c1c, 48);
    let cpu = first_allowed_cpu();
    assert_eq!(
        golden_pose_bits("placed", PACKAGE, &["--pin-cpus", &cpu]),
        golden
    );
    let rt = ["--fifo-priority", "10", "--lock-memory"];
    let mut probe = vec!["estimate", "--model", PACKAGE, "--image", FRAME];
    probe.extend_from_slice(&rt);
    let o = sccn(&probe);
    if o.status.success() {
        let mut extra = vec!["--pin-cpus", &cpu];
        extra.extend_from_slice(&rt);
        assert_eq!(golden_pose_bits("placed-rt", PACKAGE, &extra), golden);
    } else {
        let (_, err) = text(&o);
        assert!(
            err.contains("CAP_SYS_NICE") || err.contains("CAP_IPC_LOCK"),
            "{err}"
        );
    }
}

#[test]
#[cfg_attr(
    not(target_os = "linux"),
    ignore = "thread placement is Linux-only (elsewhere every placement is refused as unsupported)"
)]
fn a_placement_the_system_cannot_give_is_refused_before_the_first_frame() {
    let json = tmp("placed-bad").join("p.json");
    for (flags, says) in [
        (
            &["--pin-cpus", "100000"][..],
            "--pin-cpus: CPU 100000 is not one this process may run on",
        ),
        (&["--fifo-priority", "100"][..], "100 is not in 1..=99"),
    ] {
        for cmd in ["estimate", "bench"] {
            let mut args = vec![cmd, "--model", PACKAGE, "--image", FRAME];
            if cmd == "estimate" {
                args.extend_from_slice(&["--json", json.to_str().unwrap()]);
            }
            args.extend_from_slice(flags);
            let o = sccn(&args);
            let (out, err) = text(&o);
            assert!(!o.status.success(), "{cmd} {flags:?}: {out}");
            assert!(err.contains(says), "{cmd} {flags:?}: {err}");
            assert!(!err.contains("panicked"), "{err}");
        }
    }
    assert!(!json.exists(), "no result written");
}

/// `bench --rate`: frames released at a camera's rate wait for their release, so the run takes
/// at least (frames - 1) / rate; the report counts late frames and gives the latency from
/// release; a bad rate is refused.
#[test]
fn bench_at_a_rate_releases_frames_like_a_camera() {
    let csv = tmp("rate").join("frames.csv");
    let out = bench_ok(&[
        "--frames",
        "6",
        "--warmup",
        "1",
        "--rate",
        "20",
        "--frames-csv",
        csv.to_str().unwrap(),
    ]);
    assert!(
        out.contains("released at 20 Hz: ") && out.contains("latency from release p50"),
        "{out}"
    );
    let line = out
        .lines()
        .find(|l| l.starts_with("throughput (6 frames /"))
        .unwrap_or_else(|| panic!("no throughput line: {out}"));
    let wall_s: f64 = line
        .split(" / ")
        .nth(1)
        .and_then(|w| w.split(" s wall").next())
        .and_then(|w| w.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    // Frame 5 is released 0.25 s after frame 0.
    assert!(wall_s >= 0.25, "{line}");
    let body = std::fs::read_to_string(&csv).unwrap();
    let late: Vec<f64> = body
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect();
    assert_eq!(late.len(), 6);
    assert!(late.iter().all(|l| *l >= 0.0), "{late:?}");
    for bad in ["--rate=0", "--rate=-5", "--rate=inf"] {
        let o = sccn(&[
            "bench", "--model", PACKAGE, "--image", FRAME, "--frames", "1", bad,
        ]);
        let (_, err) = text(&o);
        assert!(!o.status.success());
        assert!(
            err.contains("--rate must be a positive number"),
            "{bad}: {err}"
        );
    }
}

/// `sccn` with `input` on its stdin.
fn sccn_with_stdin(args: &[&str], input: &str) -> Output {
    sccn_with_stdin_bytes(args, input.as_bytes())
}

/// `sccn` with `input` on its stdin (written from another thread, so that a child that writes
/// a lot before reading all of it cannot deadlock the test).
fn sccn_with_stdin_bytes(args: &[&str], input: &[u8]) -> Output {
    use std::io::Write as _;
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_sccn"))
        .args(args)
        .current_dir(root())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("runs");
    let mut stdin = child.stdin.take().expect("stdin");
    let input = input.to_vec();
    // A child that stops reading early (an error) closes the pipe: the write error is expected.
    let writer = std::thread::spawn(move || {
        let _ = stdin.write_all(&input);
    });
    let out = child.wait_with_output().expect("runs");
    let _ = writer.join();
    out
}

fn json_lines(o: &Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

/// `sccn stream` (the shared stream mode, on tract): one JSON line per path read from stdin, a
/// missing image an error line that does not end the stream, the same frame the same bits as
/// `estimate`, and the same poses on two pinned instance threads.
#[test]
fn stream_from_stdin_gives_estimates_poses_line_by_line() {
    let json = tmp("stream").join("p.json");
    let o = sccn(&[
        "--threads",
        "1",
        "estimate",
        "--model",
        PACKAGE,
        "--image",
        FRAME,
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{:?}", text(&o));
    let estimated: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let input = format!("{FRAME}\nfixtures/lmo-sample/missing.png\n{FRAME}\n");
    let args = [
        "--threads",
        "1",
        "stream",
        "--model",
        PACKAGE,
        "--stdin",
        "--warm-up",
        "1",
    ];
    let o = sccn_with_stdin(&args, &input);
    let (_, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("stream: ready") && err.contains("stream: 3 frames"),
        "{err}"
    );
    let lines = json_lines(&o);
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0]["image"], FRAME);
    assert_eq!(lines[0]["objects"], estimated[0]["objects"]);
    assert_eq!(lines[2]["objects"], estimated[0]["objects"]);
    assert!(lines[1]["error"].as_str().unwrap().contains("missing.png"));
    let mut placed = args.to_vec();
    placed.extend_from_slice(&["--instance-threads", "2"]);
    let cpu = if cfg!(target_os = "linux") {
        first_allowed_cpu()
    } else {
        String::new()
    };
    if cfg!(target_os = "linux") {
        placed.extend_from_slice(&["--pin-cpus", &cpu]);
    }
    let o = sccn_with_stdin(&placed, &format!("{FRAME}\n"));
    assert!(o.status.success(), "{:?}", text(&o));
    assert_eq!(json_lines(&o)[0]["objects"], estimated[0]["objects"]);

    // The same pixels as a binary PPM (a camera's raw frame): the same poses, and a load time.
    let rgb = image::open(root().join(FRAME)).unwrap().into_rgb8();
    let ppm = tmp("stream").join("frame.ppm");
    let mut bytes = format!("P6\n{} {}\n255\n", rgb.width(), rgb.height()).into_bytes();
    bytes.extend_from_slice(rgb.as_raw());
    std::fs::write(&ppm, bytes).unwrap();
    let o = sccn_with_stdin(&args, &format!("{}\n", ppm.display()));
    assert!(o.status.success(), "{:?}", text(&o));
    let line = &json_lines(&o)[0];
    assert_eq!(line["objects"], estimated[0]["objects"]);
    assert!(
        line["load_ms"].as_f64().is_some_and(|ms| ms >= 0.0),
        "{line}"
    );

    // The frames themselves on stdin (--ppm-stdin): two whole frames, then a cut one.
    let frame = std::fs::read(&ppm).unwrap();
    let mut piped = frame.clone();
    piped.extend_from_slice(&frame);
    piped.extend_from_slice(&frame[..frame.len() / 2]);
    let o = sccn_with_stdin_bytes(
        &[
            "--threads",
            "1",
            "stream",
            "--model",
            PACKAGE,
            "--ppm-stdin",
        ],
        &piped,
    );
    let (_, err) = text(&o);
    assert!(o.status.success(), "{err}");
    let lines = json_lines(&o);
    assert_eq!(lines.len(), 3, "{lines:?}");
    for (i, line) in lines[..2].iter().enumerate() {
        assert_eq!(line["image"], format!("stdin:{i}"));
        assert_eq!(line["objects"], estimated[0]["objects"]);
    }
    assert_eq!(lines[2]["image"], "stdin:2");
    assert!(
        lines[2]["error"]
            .as_str()
            .unwrap()
            .contains("ended inside a frame"),
        "{}",
        lines[2]
    );
    // --latest on the pipe: frames 0..5 in stream order, each run or skipped, the newest (5)
    // always run; which of the others are skipped depends on how fast the frames come.
    let mut six = Vec::new();
    for _ in 0..6 {
        six.extend_from_slice(&frame);
    }
    let o = sccn_with_stdin_bytes(
        &[
            "--threads",
            "1",
            "stream",
            "--model",
            PACKAGE,
            "--ppm-stdin",
            "--latest",
        ],
        &six,
    );
    assert!(o.status.success(), "{:?}", text(&o));
    let lines = json_lines(&o);
    assert_eq!(lines.len(), 6, "{lines:?}");
    for (i, line) in lines.iter().enumerate() {
        assert_eq!(line["image"], format!("stdin:{i}"));
        if line.get("skipped").is_some() {
            assert!(i < 5, "the newest frame is never skipped");
            assert!(line.get("objects").is_none());
        } else {
            assert_eq!(line["objects"], estimated[0]["objects"], "{line}");
        }
    }
    // Not a PNM stream at all: one error line, then the end.
    let o = sccn_with_stdin(&["stream", "--model", PACKAGE, "--ppm-stdin"], "hello\n");
    let lines = json_lines(&o);
    assert_eq!(lines.len(), 1);
    assert!(
        lines[0]["error"].as_str().unwrap().contains("magic"),
        "{}",
        lines[0]
    );
}

/// `sccn stream --dir --latest`: of the images waiting, only the newest runs; the older ones are
/// written as skipped. `--follow` / `--latest` need `--dir`.
#[test]
fn stream_latest_runs_only_the_newest_waiting_image() {
    let dir = tmp("stream-latest").join("frames");
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["b.png", "c.png", "a.png"] {
        std::fs::copy(root().join(FRAME), dir.join(name)).unwrap();
    }
    std::fs::write(dir.join("notes.txt"), "not an image").unwrap();
    let d = dir.to_str().unwrap();
    let base = ["stream", "--model", PACKAGE, "--warm-up", "0", "--dir", d];
    let o = sccn(&base);
    assert!(o.status.success(), "{:?}", text(&o));
    let all = json_lines(&o);
    let names: Vec<&str> = all.iter().map(|l| l["image"].as_str().unwrap()).collect();
    assert_eq!(names.len(), 3);
    assert!(
        names[0].ends_with("a.png") && names[2].ends_with("c.png"),
        "{names:?}"
    );
    let mut latest = base.to_vec();
    latest.push("--latest");
    let o = sccn(&latest);
    assert!(o.status.success(), "{:?}", text(&o));
    let lines = json_lines(&o);
    assert_eq!(lines.len(), 3);
    for (line, name) in lines[..2].iter().zip(["a.png", "b.png"]) {
        assert!(line["image"].as_str().unwrap().ends_with(name), "{line}");
        assert_eq!(line["skipped"], "a newer image was waiting");
        assert!(line.get("objects").is_none());
    }
    assert!(lines[2]["image"].as_str().unwrap().ends_with("c.png"));
    assert_eq!(lines[2]["objects"], all[2]["objects"]);
    for flag in ["--latest", "--follow"] {
        let o = sccn_with_stdin(&["stream", "--model", PACKAGE, "--stdin", flag], "");
        let (_, err) = text(&o);
        assert!(!o.status.success(), "{flag}");
        assert!(err.contains("with --dir"), "{flag}: {err}");
    }
}

/// `sccn stream --dir --follow`: an image renamed into the directory after the stream is ready
/// gets its line (with either way of waiting: inotify, and polling).
#[test]
fn stream_follow_runs_images_renamed_in_later() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    for watch in ["notify", "poll"] {
        let base = tmp(&format!("follow-{watch}"));
        let dir = base.join("frames");
        std::fs::create_dir_all(&dir).unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_sccn"))
            .args([
                "stream",
                "--model",
                PACKAGE,
                "--warm-up",
                "0",
                "--dir",
                dir.to_str().unwrap(),
                "--follow",
                "--watch",
                watch,
            ])
            .current_dir(root())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("runs");
        let stderr = child.stderr.take().expect("stderr");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = std::sync::mpsc::channel::<(bool, String)>();
        let tx_err = tx.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let _ = tx_err.send((false, line));
            }
        });
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = tx.send((true, line));
            }
        });
        let wait = std::time::Duration::from_secs(120);
        let mut got = None;
        let mut log = Vec::new();
        // Ready first, then the image arrives.
        while let Ok((is_out, line)) = rx.recv_timeout(wait) {
            log.push(line.clone());
            if !is_out && line.contains("stream: ready") {
                let staged = base.join("a.png");
                std::fs::copy(root().join(FRAME), &staged).unwrap();
                std::fs::rename(&staged, dir.join("a.png")).unwrap();
            }
            if is_out {
                got = Some(line);
                break;
            }
        }
        let _ = child.kill();
        let _ = child.wait();
        let line = got.unwrap_or_else(|| panic!("{watch}: no line: {log:?}"));
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert!(
            v["image"].as_str().unwrap().ends_with("a.png"),
            "{watch}: {line}"
        );
        assert!(
            !v["objects"].as_array().unwrap().is_empty(),
            "{watch}: {line}"
        );
    }
}
