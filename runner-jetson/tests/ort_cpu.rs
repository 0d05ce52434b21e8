//! OrtBackend on ONNX Runtime's CPU provider, with the tiny nets of tests/fixtures/.
//!
//! Needs ONNX Runtime: set ORT_DYLIB_PATH to libonnxruntime.so.1.x (runner-jetson/setup_ort.sh
//! installs the PyPI wheel and prints the path) when building and running. A build without it
//! marks every test here ignored (`build.rs`), so `cargo test --workspace` works on a machine
//! without ONNX Runtime and shows them as skipped; `scripts/test-all.sh` sets it.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use sccn_core::network::{Network, NetworkError, NetworkErrorKind, TensorShape};
use sccn_jetson::{
    EngineCache, ExecutionProviderKind, OrtBackend, OrtBackendError, OrtParams, OrtRuntime,
};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("fixtures")
        .join(name)
}

/// The runtime from ORT_DYLIB_PATH (set at build time, so it must be set now too).
fn runtime() -> OrtRuntime {
    OrtRuntime::load(None).expect("ONNX Runtime does not load from ORT_DYLIB_PATH")
}

/// CPU-only params with a throw-away engine cache (TensorRT is never reached on a CPU build, but
/// the tests must not write into the user's cache).
fn params() -> OrtParams {
    let mut p = OrtParams::default();
    p.tensorrt.cache = EngineCache::Off;
    p
}

/// x[c][y][x] = (c*12 + y*4 + x) / 8 - 1.5: exact binary fractions, so the 1x1 conv's sums are
/// exact in f32 whatever the summation order.
fn conv_input() -> Vec<f32> {
    (0..24).map(|i| i as f32 / 8.0 - 1.5).collect()
}

/// relu(W x + b) of conv1x1_relu.onnx, computed here from the weights written by
/// make_fixtures.py.
fn conv_expected(x: &[f32]) -> Vec<f32> {
    let w = [[1.0f32, 2.0], [-1.0, 0.5], [0.25, -0.75]];
    let b = [0.5f32, -1.0, 0.0];
    let mut y = vec![0.0f32; 36];
    for o in 0..3 {
        for p in 0..12 {
            let v = w[o][0] * x[p] + w[o][1] * x[12 + p] + b[o];
            y[o * 12 + p] = v.max(0.0);
        }
    }
    y
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn conv_net_equals_hand_computed_output() {
    let rt = runtime();
    let mut net = OrtBackend::load(&rt, &fixture("conv1x1_relu.onnx"), &params()).unwrap();
    assert_eq!(net.input_shape(), TensorShape::nchw(1, 2, 3, 4));
    assert_eq!(net.output_shape(), TensorShape::nchw(1, 3, 3, 4));
    let x = conv_input();
    let mut y = vec![f32::NAN; 36];
    net.run(&x, &mut y).unwrap();
    let expected = conv_expected(&x);
    assert_eq!(y, expected);
    // Some outputs are clamped by the ReLU and some are not: the check covers both branches.
    assert!(expected.contains(&0.0) && expected.iter().any(|v| *v > 0.0));
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn cpu_only_library_reports_the_fallback() {
    let rt = runtime();
    let net = OrtBackend::load(&rt, &fixture("conv1x1_relu.onnx"), &params()).unwrap();
    let report = net.provider_report();
    assert_eq!(
        report.requested,
        ExecutionProviderKind::DEFAULT_ORDER.to_vec()
    );
    assert_eq!(report.registered, vec![ExecutionProviderKind::Cpu]);
    let failed: Vec<_> = report.unavailable.iter().map(|f| f.provider).collect();
    assert_eq!(
        failed,
        vec![ExecutionProviderKind::TensorRt, ExecutionProviderKind::Cuda]
    );
    assert!(report.unavailable.iter().all(|f| !f.reason.is_empty()));
    // The profiled warm-up run saw the net's nodes on the CPU provider and nowhere else.
    assert!(report.nodes_on(ExecutionProviderKind::Cpu).unwrap() >= 1);
    assert_eq!(report.nodes_on(ExecutionProviderKind::TensorRt), Some(0));
    assert_eq!(net.active_provider(), ExecutionProviderKind::Cpu);
    assert!(report.fell_back());
    let summary = report.summary();
    assert!(
        summary.starts_with("cpu (fallback; tensorrt unavailable: "),
        "{summary}"
    );
    assert_eq!(net.warm_up_times().len(), 1);
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn required_gpu_provider_on_cpu_library_is_an_error_naming_it() {
    let rt = runtime();
    for provider in [ExecutionProviderKind::TensorRt, ExecutionProviderKind::Cuda] {
        let mut p = params();
        p.require = Some(provider);
        let err = OrtBackend::load(&rt, &fixture("conv1x1_relu.onnx"), &p).unwrap_err();
        match &err {
            OrtBackendError::ProviderUnavailable {
                provider: got,
                reason,
            } => {
                assert_eq!(*got, provider);
                assert!(!reason.is_empty());
            }
            other => panic!("expected ProviderUnavailable, got {other:?}"),
        }
        let msg = err.to_string();
        assert!(
            msg.contains(&format!("execution provider {provider} is required")),
            "{msg}"
        );
        assert_eq!(err.kind(), NetworkErrorKind::Backend);
    }
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn required_cpu_runs_without_fallback() {
    let rt = runtime();
    let mut p = params();
    p.providers = vec![ExecutionProviderKind::Cpu];
    p.require = Some(ExecutionProviderKind::Cpu);
    let net = OrtBackend::load(&rt, &fixture("conv1x1_relu.onnx"), &p).unwrap();
    assert_eq!(net.active_provider(), ExecutionProviderKind::Cpu);
    assert!(!net.provider_report().fell_back());
    assert!(net.provider_report().unavailable.is_empty());
    assert_eq!(net.provider_report().summary(), "cpu");
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn required_provider_must_be_requested() {
    let rt = runtime();
    let mut p = params();
    p.providers = vec![ExecutionProviderKind::Cpu];
    p.require = Some(ExecutionProviderKind::TensorRt);
    let err = OrtBackend::load(&rt, &fixture("conv1x1_relu.onnx"), &p).unwrap_err();
    assert!(matches!(err, OrtBackendError::RequiredNotRequested { .. }));
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn without_warm_up_the_placement_is_unknown() {
    let rt = runtime();
    let mut p = params();
    p.warm_up_runs = 0;
    let mut net = OrtBackend::load(&rt, &fixture("conv1x1_relu.onnx"), &p).unwrap();
    assert_eq!(net.provider_report().placement, None);
    assert!(net.warm_up_times().is_empty());
    // Registration alone says CPU (the GPU providers failed to register).
    assert_eq!(net.active_provider(), ExecutionProviderKind::Cpu);
    let x = conv_input();
    let mut y = vec![0.0; 36];
    net.run(&x, &mut y).unwrap();
    assert_eq!(y, conv_expected(&x));
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn nets_that_are_not_sccn_nets_are_refused() {
    let rt = runtime();
    for (file, needle) in [
        ("two_outputs.onnx", "1 inputs and 2 outputs"),
        ("dynamic_batch.onnx", "dynamic or zero dimension"),
    ] {
        let err = OrtBackend::load(&rt, &fixture(file), &params()).unwrap_err();
        assert!(
            matches!(err, OrtBackendError::Signature { .. }),
            "{file}: {err:?}"
        );
        let msg = err.to_string();
        assert!(msg.contains(needle) && msg.contains(file), "{msg}");
    }
    let err = OrtBackend::load(&rt, &fixture("missing.onnx"), &params()).unwrap_err();
    assert!(matches!(err, OrtBackendError::ModelNotFound { .. }));
    // A file that is not ONNX at all.
    let err = OrtBackend::load(&rt, &fixture("make_fixtures.py"), &params()).unwrap_err();
    assert!(matches!(err, OrtBackendError::Session { .. }), "{err:?}");
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn bad_slices_and_non_finite_outputs_are_errors() {
    let rt = runtime();
    let mut net = OrtBackend::load(&rt, &fixture("sqrt.onnx"), &params()).unwrap();
    let mut y = [0.0f32; 4];
    net.run(&[1.0, 4.0, 9.0, 16.0], &mut y).unwrap();
    assert_eq!(y, [1.0, 2.0, 3.0, 4.0]);
    let err = net.run(&[1.0, 4.0, -1.0, 16.0], &mut y).unwrap_err();
    assert!(
        matches!(err, OrtBackendError::NonFinite { index: 2, .. }),
        "{err:?}"
    );
    assert_eq!(err.kind(), NetworkErrorKind::NonFinite);
    let err = net.run(&[1.0; 3], &mut y).unwrap_err();
    assert_eq!(err.kind(), NetworkErrorKind::ShapeMismatch);
    let err = net.run(&[1.0; 4], &mut [0.0; 5]).unwrap_err();
    assert_eq!(err.kind(), NetworkErrorKind::ShapeMismatch);
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn mini_unet_is_deterministic_and_in_range() {
    let rt = runtime();
    let mut p = params();
    p.intra_threads = Some(2);
    let mut net = OrtBackend::load(&rt, &fixture("mini_unet.onnx"), &p).unwrap();
    assert_eq!(net.output_shape(), TensorShape::nchw(1, 6, 16, 16));
    let x: Vec<f32> = (0..5 * 256)
        .map(|i| ((i * 37) % 101) as f32 / 50.0 - 1.0)
        .collect();
    let mut a = vec![0.0; 6 * 256];
    let mut b = vec![1.0; 6 * 256];
    net.run(&x, &mut a).unwrap();
    net.run(&x, &mut b).unwrap();
    assert_eq!(
        a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    // Channels 0..3 are sigmoid outputs, 3..6 tanh outputs.
    assert!(a[..3 * 256].iter().all(|v| (0.0..=1.0).contains(v)));
    assert!(a[3 * 256..].iter().all(|v| (-1.0..=1.0).contains(v)));
    assert!(a.iter().any(|v| *v != a[0]));
}
