//! TractBackend against hand-computed values of the tiny test nets (tests/fixtures, made by
//! make_test_nets.py): a 1x1 conv, its dynamic-shape twin, a NaN-producing Sqrt, a two-output net.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::PathBuf;

use sccn_core::network::{Network, NetworkError, NetworkErrorKind, TensorShape};
use sccn_host::{TractBackend, TractBackendError};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

const W: [[f32; 2]; 3] = [[1.0, 2.0], [-1.0, 0.5], [0.0, 3.0]];
const B: [f32; 3] = [0.5, -1.0, 2.0];

/// The 1x1 conv by hand: out[o][p] = sum_i W[o][i] in[i][p] + B[o], NCHW planes of 12 pixels.
fn conv_by_hand(input: &[f32], pixels: usize) -> Vec<f32> {
    let mut out = vec![0.0; 3 * pixels];
    for o in 0..3 {
        for p in 0..pixels {
            out[o * pixels + p] = W[o][0] * input[p] + W[o][1] * input[pixels + p] + B[o];
        }
    }
    out
}

#[test]
fn conv1x1_matches_hand_values() {
    let mut net = TractBackend::load(
        &fixture("conv1x1.onnx"),
        TensorShape::nchw(1, 2, 3, 4),
        TensorShape::nchw(1, 3, 3, 4),
        1,
    )
    .expect("loads");
    let input: Vec<f32> = (0..24).map(|i| i as f32 * 0.25 - 2.0).collect();
    let mut out = vec![0.0; 36];
    net.run(&input, &mut out).expect("runs");
    let want = conv_by_hand(&input, 12);
    for (a, b) in out.iter().zip(&want) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
    // The kept state gives the same bits on a second run.
    let mut again = vec![0.0; 36];
    net.run(&input, &mut again).expect("runs twice");
    assert_eq!(out, again);
}

#[test]
fn dynamic_input_is_fixed_to_the_manifest_shape() {
    let mut net = TractBackend::load(
        &fixture("conv1x1_dyn.onnx"),
        TensorShape::nchw(1, 2, 5, 2),
        TensorShape::nchw(1, 3, 5, 2),
        2,
    )
    .expect("loads with 2 threads");
    let input: Vec<f32> = (0..20).map(|i| (i as f32).sin()).collect();
    let mut out = vec![0.0; 30];
    net.run(&input, &mut out).expect("runs");
    let want = conv_by_hand(&input, 10);
    for (a, b) in out.iter().zip(&want) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
}

#[test]
fn wrong_model_shape_names_file_and_both_shapes() {
    let e = TractBackend::load(
        &fixture("conv1x1.onnx"),
        TensorShape::nchw(1, 4, 240, 320),
        TensorShape::nchw(1, 2, 240, 320),
        1,
    )
    .expect_err("file is 1x2x3x4");
    assert_eq!(e.kind(), NetworkErrorKind::ShapeMismatch);
    let msg = e.to_string();
    assert!(msg.contains("conv1x1.onnx"), "{msg}");
    assert!(msg.contains("1x4x240x320"), "{msg}");
    assert!(msg.contains("[1, 2, 3, 4]"), "{msg}");
    // Right input, wrong output channels.
    let e = TractBackend::load(
        &fixture("conv1x1_dyn.onnx"),
        TensorShape::nchw(1, 2, 3, 4),
        TensorShape::nchw(1, 6, 3, 4),
        1,
    )
    .expect_err("output has 3 channels");
    assert!(
        matches!(
            e,
            TractBackendError::ModelShape {
                which: "output",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn nan_output_is_non_finite_error() {
    let mut net = TractBackend::load(
        &fixture("nan.onnx"),
        TensorShape::nchw(1, 1, 2, 2),
        TensorShape::nchw(1, 1, 2, 2),
        1,
    )
    .expect("loads");
    let mut out = [0.0f32; 4];
    net.run(&[4.0, 9.0, 16.0, 25.0], &mut out).expect("finite");
    assert_eq!(out, [2.0, 3.0, 4.0, 5.0]);
    let e = net
        .run(&[4.0, -1.0, 16.0, 25.0], &mut out)
        .expect_err("sqrt(-1)");
    assert_eq!(e.kind(), NetworkErrorKind::NonFinite);
    assert!(
        matches!(e, TractBackendError::NonFinite { index: 1, .. }),
        "{e}"
    );
}

#[test]
fn slice_lengths_are_checked() {
    let mut net = TractBackend::load(
        &fixture("nan.onnx"),
        TensorShape::nchw(1, 1, 2, 2),
        TensorShape::nchw(1, 1, 2, 2),
        1,
    )
    .expect("loads");
    let mut out = [0.0f32; 4];
    let e = net.run(&[1.0; 3], &mut out).expect_err("short input");
    assert_eq!(e.kind(), NetworkErrorKind::ShapeMismatch);
    let mut short = [0.0f32; 5];
    assert!(net.run(&[1.0; 4], &mut short).is_err());
}

#[test]
fn bad_files_are_typed_errors() {
    let e = TractBackend::load(
        &fixture("two_outputs.onnx"),
        TensorShape::nchw(1, 1, 2, 2),
        TensorShape::nchw(1, 1, 2, 2),
        1,
    )
    .expect_err("two outputs");
    assert!(
        matches!(e, TractBackendError::Arity { outputs: 2, .. }),
        "{e}"
    );
    let e = TractBackend::load(
        &fixture("no-such.onnx"),
        TensorShape::nchw(1, 1, 2, 2),
        TensorShape::nchw(1, 1, 2, 2),
        1,
    )
    .expect_err("missing");
    assert_eq!(e.kind(), NetworkErrorKind::Backend);
    assert!(e.to_string().contains("no-such.onnx"));
    let junk = std::env::temp_dir().join(format!("sccn-junk-{}.onnx", std::process::id()));
    std::fs::write(&junk, b"definitely not protobuf \xff\xff\xff").expect("tmp");
    assert!(
        TractBackend::load(
            &junk,
            TensorShape::nchw(1, 1, 2, 2),
            TensorShape::nchw(1, 1, 2, 2),
            1
        )
        .is_err()
    );
}

/// Test input in [-1, 1] of `n` values.
fn test_input(n: usize) -> Vec<f32> {
    (0..n)
        .map(|i| ((i * 37) % 101) as f32 / 50.0 - 1.0)
        .collect()
}

/// The segmentation nets' input and output shapes (the shipped net's and the UNet fixture's).
fn seg_shapes() -> (TensorShape, TensorShape) {
    (
        TensorShape::nchw(1, 4, 120, 160),
        TensorShape::nchw(1, 9, 120, 160),
    )
}

/// A net of the shipped package (`models/lmo`), loaded with `ops`.
fn shipped(
    file: &str,
    (si, so): (TensorShape, TensorShape),
    ops: sccn_host::OpChoice,
) -> TractBackend {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/lmo");
    TractBackend::load_with(&dir.join(file), si, so, 1, ops).unwrap()
}

/// The paper's depthwise-separable UNet segmentation net (`tests/fixtures/unet-lmo`, the seg
/// net of an earlier LM-O package: 160 x 120, a 4 -> 16 channel 3x3 stem, wide 1x1 convs, one
/// of them over a concatenation with the input), fp32 or int8, loaded with `ops`.
fn unet_seg(file: &str, ops: sccn_host::OpChoice) -> TractBackend {
    let (si, so) = seg_shapes();
    TractBackend::load_with(&fixture("unet-lmo").join(file), si, so, 1, ops).unwrap()
}

/// Both segmentation nets' outputs on one test input.
fn seg_outputs(a: &mut TractBackend, b: &mut TractBackend) -> (Vec<f32>, Vec<f32>) {
    let input = test_input(4 * 120 * 160);
    let (mut oa, mut ob) = (vec![0.0; 9 * 120 * 160], vec![0.0; 9 * 120 * 160]);
    a.run(&input, &mut oa).unwrap();
    b.run(&input, &mut ob).unwrap();
    (oa, ob)
}

/// The largest absolute difference of two outputs.
fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max)
}

/// Two nets' logits agree to float rounding (1e-4 of the largest), and are not degenerate.
fn assert_logits_agree(a: &[f32], b: &[f32]) {
    let scale = a.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    let worst = max_abs_diff(a, b);
    assert!(scale > 1.0, "degenerate output (max |logit| {scale})");
    assert!(
        worst < 1e-4 * scale,
        "max abs diff {worst} (max |logit| {scale})"
    );
}

/// sccn's depthwise op in place of tract's, on the mini UNet of the jetson runner's tests (dw 5x5
/// stride 2, upsampling, concat): the rewrite finds the depthwise conv and the outputs agree.
#[test]
fn sccn_depthwise_op_agrees_with_tracts() {
    use sccn_host::{DepthwiseImpl, OpChoice};
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../runner-jetson/tests/fixtures/mini_unet.onnx");
    let (si, so) = (
        TensorShape::nchw(1, 5, 16, 16),
        TensorShape::nchw(1, 6, 16, 16),
    );
    let ops = |depthwise| OpChoice {
        depthwise,
        ..OpChoice::default()
    };
    let mut tract = TractBackend::load_with(&path, si, so, 1, ops(DepthwiseImpl::Tract)).unwrap();
    let mut sccn = TractBackend::load_with(&path, si, so, 1, ops(DepthwiseImpl::Sccn)).unwrap();
    assert_eq!(tract.sccn_depthwise_ops(), 0);
    assert!(sccn.sccn_depthwise_ops() >= 1, "no depthwise conv replaced");
    let input = test_input(5 * 16 * 16);
    let (mut a, mut b) = (vec![0.0; 6 * 256], vec![0.0; 6 * 256]);
    tract.run(&input, &mut a).unwrap();
    sccn.run(&input, &mut b).unwrap();
    let worst = max_abs_diff(&a, &b);
    assert!(worst < 1e-5, "max abs diff {worst}");
}

/// sccn's dense op for the UNet segmentation net's stem (4 -> 16 channels, 3x3), switched on
/// with the depthwise op: the rewrite takes the stem, also of the int8 net (whose stem, like its
/// depthwise convs, is an f32 conv on dequantized values after declutter), and nothing of the
/// colour-code net (13 input channels); the outputs agree with tract's to float rounding.
#[test]
fn sccn_dense_op_takes_the_stem_and_agrees_with_tracts() {
    use sccn_host::{DepthwiseImpl, OpChoice};
    let ops = |depthwise| OpChoice {
        depthwise,
        ..OpChoice::default()
    };
    let mut tract = unet_seg("seg.onnx", ops(DepthwiseImpl::Tract));
    let mut sccn = unet_seg("seg.onnx", ops(DepthwiseImpl::Sccn));
    assert_eq!(tract.sccn_dense_ops(), 0);
    assert_eq!(sccn.sccn_dense_ops(), 1);
    let cc = (
        TensorShape::nchw(1, 13, 64, 64),
        TensorShape::nchw(1, 6, 64, 64),
    );
    assert_eq!(
        shipped("cc.onnx", cc, ops(DepthwiseImpl::Sccn)).sccn_dense_ops(),
        0
    );
    let int8 = unet_seg("seg.int8.onnx", ops(DepthwiseImpl::Sccn));
    assert_eq!(int8.sccn_dense_ops(), 1);
    let (a, b) = seg_outputs(&mut tract, &mut sccn);
    assert_logits_agree(&a, &b);
}

/// sccn's 1x1 conv op in place of tract's matrix product, on the UNet segmentation net (its
/// wide 1x1 convs, one of a concatenation with the net's input): the rewrite takes 4 of them,
/// the outputs agree with tract's to float rounding, and int8 nets are left alone.
#[test]
fn sccn_pointwise_op_agrees_with_tracts() {
    use sccn_host::{DepthwiseImpl, OpChoice, PointwiseImpl};
    let load = |file: &str, pointwise| {
        let ops = OpChoice {
            depthwise: DepthwiseImpl::Sccn,
            pointwise,
            ..OpChoice::default()
        };
        unet_seg(file, ops)
    };
    let mut tract = load("seg.onnx", PointwiseImpl::Tract);
    let mut sccn = load("seg.onnx", PointwiseImpl::Sccn);
    assert_eq!(tract.sccn_pointwise_ops(), 0);
    assert_eq!(sccn.sccn_pointwise_ops(), 4);
    let (a, b) = seg_outputs(&mut tract, &mut sccn);
    assert_logits_agree(&a, &b);
    // the same bits on every run
    let mut c = vec![0.0; 9 * 120 * 160];
    sccn.run(&test_input(4 * 120 * 160), &mut c).unwrap();
    assert!(b.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()));
    let int8 = load("seg.int8.onnx", PointwiseImpl::Sccn);
    assert_eq!(
        int8.sccn_pointwise_ops(),
        0,
        "an int8 net's 1x1 convs went to the f32 op"
    );
}

/// The shipped package's nets (EfficientNet-Lite0 encoders, light decoders) on sccn's ops: the
/// rewrite takes every depthwise conv (15 per net), the segmentation net's 4-channel stem and
/// the 1x1 convs it can (the others stay on tract's matrix product), and the outputs agree with
/// tract's own ops to float rounding.
#[test]
fn shipped_nets_run_on_sccns_ops_and_agree_with_tracts() {
    use sccn_host::{DepthwiseImpl, OpChoice, PointwiseImpl};
    let ops = |depthwise, pointwise| OpChoice {
        depthwise,
        pointwise,
        ..OpChoice::default()
    };
    let cc = (
        TensorShape::nchw(1, 13, 64, 64),
        TensorShape::nchw(1, 6, 64, 64),
    );
    for (file, shapes, dense, pointwise) in
        [("seg.onnx", seg_shapes(), 1, 5), ("cc.onnx", cc, 0, 2)]
    {
        let mut tract = shipped(
            file,
            shapes,
            ops(DepthwiseImpl::Tract, PointwiseImpl::Tract),
        );
        let mut sccn = shipped(file, shapes, ops(DepthwiseImpl::Sccn, PointwiseImpl::Sccn));
        assert_eq!(tract.sccn_depthwise_ops(), 0, "{file}");
        assert_eq!(sccn.sccn_depthwise_ops(), 15, "{file}");
        assert_eq!(sccn.sccn_dense_ops(), dense, "{file}");
        assert_eq!(sccn.sccn_pointwise_ops(), pointwise, "{file}");
        let input = test_input(shapes.0.len().unwrap());
        let n = shapes.1.len().unwrap();
        let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
        tract.run(&input, &mut a).unwrap();
        sccn.run(&input, &mut b).unwrap();
        if file == "seg.onnx" {
            assert_logits_agree(&a, &b);
        } else {
            // sigmoid / tanh outputs in [-1, 1]
            let worst = max_abs_diff(&a, &b);
            assert!(worst < 1e-4, "{file}: max abs diff {worst}");
            assert!(a.iter().any(|&v| v != a[0]), "{file}: constant output");
        }
    }
}
