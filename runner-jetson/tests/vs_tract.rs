//! ONNX Runtime (CPU provider) against tract, the host runner's backend, on the same nets and
//! frames: net outputs within 1e-4 (fp32), and on the shipped sample frame the same detections
//! and boxes, poses within 0.1 mm and 0.01 degree.
//!
//! Needs ORT_DYLIB_PATH at build and run time (see tests/ort_cpu.rs); a build without it marks
//! the tests ignored. Checks the test package fixtures/test-package and the shipped models/lmo.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::path::{Path, PathBuf};

use sccn_app::backend::BackendProvider;
use sccn_app::camera::Camera;
use sccn_app::imageio;
use sccn_app::session::{FrameReport, Session};
use sccn_core::network::Network;
use sccn_host::{
    KernelSet, Precision as TractPrecision, TractBackend, TractOptions, TractProvider,
};
use sccn_jetson::cli::{OrtProvider, Precision};
use sccn_jetson::{EngineCache, ExecutionProviderKind, OrtBackend, OrtParams, OrtRuntime};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn note(line: &str) {
    // Straight to stderr: the harness captures eprintln! of passing tests.
    let _ = writeln!(std::io::stderr(), "{line}");
}

fn runtime() -> OrtRuntime {
    OrtRuntime::load(None).expect("ONNX Runtime does not load from ORT_DYLIB_PATH")
}

fn cpu_params() -> OrtParams {
    let mut p = OrtParams {
        providers: vec![ExecutionProviderKind::Cpu],
        require: Some(ExecutionProviderKind::Cpu),
        ..OrtParams::default()
    };
    p.tensorrt.cache = EngineCache::Off;
    p
}

/// Deterministic inputs in [-1, 1) (64-bit LCG, top bits).
fn inputs(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Nets to compare: the fixture UNet, the test package's nets and the shipped ones.
fn nets() -> Vec<PathBuf> {
    vec![
        root().join("runner-jetson/tests/fixtures/mini_unet.onnx"),
        root().join("fixtures/test-package/seg.onnx"),
        root().join("fixtures/test-package/cc.onnx"),
        root().join("models/lmo/seg.onnx"),
        root().join("models/lmo/cc.onnx"),
    ]
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn net_outputs_equal_tract_within_1e4() {
    let rt = runtime();
    for (i, path) in nets().into_iter().enumerate() {
        let mut ort = OrtBackend::load(&rt, &path, &cpu_params()).unwrap();
        let mut tract =
            TractBackend::load(&path, ort.input_shape(), ort.output_shape(), 1).unwrap();
        let x = inputs(ort.input_shape().len().unwrap(), i as u64);
        let n = ort.output_shape().len().unwrap();
        let (mut a, mut b) = (vec![0.0f32; n], vec![0.0f32; n]);
        ort.run(&x, &mut a).unwrap();
        tract.run(&x, &mut b).unwrap();
        let max = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        note(&format!("{}: max |ort - tract| = {max:e}", path.display()));
        assert!(max <= 1e-4, "{}: max abs difference {max}", path.display());
        // The comparison is not vacuous: the outputs vary.
        assert!(
            a.iter().any(|v| (v - a[0]).abs() > 1e-3),
            "{}",
            path.display()
        );
    }
}

fn frame<P: BackendProvider>(
    provider: &P,
    package: &Path,
    image: &Path,
    camera: &Camera,
) -> FrameReport {
    let mut session = Session::open(provider, package).unwrap();
    let rgb = imageio::load_rgb(image).unwrap();
    session.estimate(&rgb, camera, None).unwrap()
}

/// Angle between two row-major rotations, degrees.
fn angle_deg(r1: &[f64; 9], r2: &[f64; 9]) -> f64 {
    // trace(R1^T R2) = sum of the element-wise products.
    let tr: f64 = r1.iter().zip(r2).map(|(a, b)| a * b).sum();
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn sample_frame_gives_the_same_detections_and_poses() {
    let rt = runtime();
    let sample = root().join("fixtures/lmo-sample");
    let image = sample.join("rgb/000038.png");
    let camera = Camera::from_file(&sample.join("camera.json")).unwrap();
    let ort = OrtProvider::with_params(rt, cpu_params(), Precision::Fp32);
    let tract = TractProvider::new(&TractOptions {
        precision: TractPrecision::Fp32,
        threads: 1,
        kernels: KernelSet::Native,
        ..TractOptions::default()
    });
    for package in [
        root().join("fixtures/test-package"),
        root().join("models/lmo"),
    ] {
        let a = frame(&ort, &package, &image, &camera);
        let b = frame(&tract, &package, &image, &camera);
        assert_eq!(a.objects.len(), b.objects.len());
        let mut poses = 0;
        for (oa, ob) in a.objects.iter().zip(&b.objects) {
            let what = format!("{} obj {}", package.display(), oa.obj_id);
            assert_eq!(oa.obj_id, ob.obj_id, "{what}");
            assert_eq!(oa.present, ob.present, "{what}");
            assert_eq!(oa.poses.len(), ob.poses.len(), "{what}");
            assert_eq!(oa.failed.len(), ob.failed.len(), "{what}");
            let boxes = |r: &sccn_app::session::ObjectReport| {
                let mut v: Vec<[u32; 4]> = r.poses.iter().map(|p| p.box_xywh).collect();
                v.extend(r.failed.iter().map(|f| f.box_xywh));
                v.sort_unstable();
                v
            };
            assert_eq!(boxes(oa), boxes(ob), "{what}: boxes");
            for (pa, pb) in oa.poses.iter().zip(&ob.poses) {
                let dt =
                    pa.t.iter()
                        .zip(&pb.t)
                        .map(|(x, y)| (x - y) * (x - y))
                        .sum::<f64>()
                        .sqrt();
                let dr = angle_deg(&pa.r, &pb.r);
                note(&format!("{what}: |dt| = {dt:.2e} mm, dR = {dr:.2e} deg"));
                assert!(dt <= 0.1, "{what}: translation differs by {dt} mm");
                assert!(dr <= 0.01, "{what}: rotation differs by {dr} deg");
                poses += 1;
            }
        }
        assert!(poses > 0, "{}: no pose to compare", package.display());
    }
}
