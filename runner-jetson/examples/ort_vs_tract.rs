//! ONNX Runtime (CPU provider) against tract on the same nets and the same frame, in one run:
//! prints a markdown table of median / min latency and the tract/ORT ratio.
//!
//!     export ORT_DYLIB_PATH=$(runner-jetson/setup_ort.sh)
//!     cargo run --release -p sccn-jetson --example ort_vs_tract -- [--runs 30] [--frames 20]
//!
//! Nets: the fixture mini UNet, the test package's nets and, when present, models/lmo's. Frames:
//! the shipped sample frame through the whole pipeline (`Session::estimate`) of each package.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::time::Instant;

use sccn_app::backend::BackendProvider;
use sccn_app::camera::Camera;
use sccn_app::imageio;
use sccn_app::session::Session;
use sccn_core::network::Network;
use sccn_host::{
    KernelSet, Precision as TractPrecision, TractBackend, TractOptions, TractProvider,
};
use sccn_jetson::cli::{OrtProvider, Precision};
use sccn_jetson::{EngineCache, ExecutionProviderKind, OrtBackend, OrtParams, OrtRuntime};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn params(threads: usize) -> OrtParams {
    let mut p = OrtParams {
        providers: vec![ExecutionProviderKind::Cpu],
        require: Some(ExecutionProviderKind::Cpu),
        intra_threads: Some(threads),
        ..OrtParams::default()
    };
    p.tensorrt.cache = EngineCache::Off;
    p
}

/// (median, min) of `runs` timed calls after 3 untimed ones, ms.
fn time(runs: usize, mut f: impl FnMut()) -> (f64, f64) {
    for _ in 0..3 {
        f();
    }
    let mut ms: Vec<f64> = (0..runs.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    (ms[ms.len() / 2], ms[0])
}

fn arg(name: &str, default: usize) -> usize {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn frame_ms<P: BackendProvider>(provider: &P, package: &Path, frames: usize) -> (f64, f64) {
    let sample = root().join("fixtures/lmo-sample");
    let camera = Camera::from_file(&sample.join("camera.json")).unwrap();
    let rgb = imageio::load_rgb(&sample.join("rgb/000038.png")).unwrap();
    let mut session = Session::open(provider, package).unwrap();
    time(frames, || {
        session.estimate(&rgb, &camera, None).unwrap();
    })
}

fn main() {
    let runs = arg("--runs", 30);
    let frames = arg("--frames", 20);
    let rt = OrtRuntime::load(None).expect("set ORT_DYLIB_PATH (runner-jetson/setup_ort.sh)");
    println!("ONNX Runtime: {}", rt.library().display());
    println!("runs per net: {runs}, frames per package: {frames}; times in ms, median (min)\n");
    println!(
        "| net | shape in -> out | ORT CPU 1 thr | ORT CPU 2 thr | tract 1 thr | tract / ORT (1 thr) |"
    );
    println!("|---|---|---|---|---|---|");
    let mut nets = vec![
        root().join("runner-jetson/tests/fixtures/mini_unet.onnx"),
        root().join("fixtures/test-package/seg.onnx"),
        root().join("fixtures/test-package/cc.onnx"),
    ];
    for name in ["seg.onnx", "cc.onnx"] {
        let p = root().join("models/lmo").join(name);
        if p.is_file() {
            nets.push(p);
        }
    }
    for path in &nets {
        let mut o1 = OrtBackend::load(&rt, path, &params(1)).unwrap();
        let mut o2 = OrtBackend::load(&rt, path, &params(2)).unwrap();
        let (si, so) = (o1.input_shape(), o1.output_shape());
        let mut tr = TractBackend::load(path, si, so, 1).unwrap();
        let x: Vec<f32> = (0..si.len().unwrap())
            .map(|i| ((i * 37) % 101) as f32 / 50.0 - 1.0)
            .collect();
        let mut y = vec![0.0f32; so.len().unwrap()];
        let a = time(runs, || o1.run(&x, &mut y).unwrap());
        let b = time(runs, || o2.run(&x, &mut y).unwrap());
        let c = time(runs, || tr.run(&x, &mut y).unwrap());
        let name = path
            .strip_prefix(root())
            .unwrap_or(path)
            .display()
            .to_string();
        println!(
            "| {name} | {si} -> {so} | {:.2} ({:.2}) | {:.2} ({:.2}) | {:.2} ({:.2}) | {:.2} |",
            a.0,
            a.1,
            b.0,
            b.1,
            c.0,
            c.1,
            c.0 / a.0
        );
    }
    println!(
        "\n| package, whole frame (sample 000038) | ORT CPU 1 thr | ORT CPU 2 thr | tract 1 thr | tract / ORT (1 thr) |"
    );
    println!("|---|---|---|---|---|");
    let mut packages = vec![root().join("fixtures/test-package")];
    if root().join("models/lmo/manifest.json").is_file() {
        packages.push(root().join("models/lmo"));
    }
    let tract = TractProvider::new(&TractOptions {
        precision: TractPrecision::Fp32,
        threads: 1,
        kernels: KernelSet::Native,
        ..TractOptions::default()
    });
    for package in &packages {
        let a = frame_ms(
            &OrtProvider::with_params(rt.clone(), params(1), Precision::Fp32),
            package,
            frames,
        );
        let b = frame_ms(
            &OrtProvider::with_params(rt.clone(), params(2), Precision::Fp32),
            package,
            frames,
        );
        let c = frame_ms(&tract, package, frames);
        let name = package
            .strip_prefix(root())
            .unwrap_or(package)
            .display()
            .to_string();
        println!(
            "| {name} | {:.2} ({:.2}) | {:.2} ({:.2}) | {:.2} ({:.2}) | {:.2} |",
            a.0,
            a.1,
            b.0,
            b.1,
            c.0,
            c.1,
            c.0 / a.0
        );
    }
}
