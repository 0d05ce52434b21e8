//! sccn's QuantizeLinear op gives the shipped int8 nets exactly tract's outputs.
#![allow(clippy::expect_used)]

use std::path::PathBuf;

use sccn_core::network::{Network, TensorShape};
use sccn_host::{DepthwiseImpl, OpChoice, PointwiseImpl, QuantizeImpl, TractBackend};

fn package() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/lmo")
}

/// Outputs of one int8 net with tract's and with sccn's QuantizeLinear on the same input.
fn both(file: &str, input: TensorShape, output: TensorShape) -> (Vec<f32>, Vec<f32>, usize) {
    let n: usize = input.n * input.c * input.h * input.w;
    // Deterministic input in the nets' range (RGB, contour and probabilities in [0, 1]).
    let x: Vec<f32> = (0..n).map(|i| ((i * 7919) % 1000) as f32 / 999.0).collect();
    let mut outs = Vec::new();
    let mut counts = Vec::new();
    for q in [QuantizeImpl::Tract, QuantizeImpl::Sccn] {
        let ops = OpChoice {
            depthwise: DepthwiseImpl::Sccn,
            pointwise: PointwiseImpl::Sccn,
            quantize: q,
        };
        let mut net =
            TractBackend::load_with(&package().join(file), input, output, 1, ops).expect("load");
        counts.push(net.sccn_quantize_ops());
        let mut y = vec![0.0f32; output.n * output.c * output.h * output.w];
        net.run(&x, &mut y).expect("run");
        outs.push(y);
    }
    // tract's path keeps its own op everywhere.
    assert_eq!(counts[0], 0, "{file}: sccn's op in the tract path");
    let replaced = counts[1];
    let b = outs.pop().unwrap_or_default();
    let a = outs.pop().unwrap_or_default();
    (a, b, replaced)
}

#[test]
fn shipped_int8_nets_give_the_same_bits_with_sccns_quantize() {
    for (file, input, output) in [
        (
            "seg.int8.onnx",
            TensorShape::nchw(1, 4, 120, 160),
            TensorShape::nchw(1, 9, 120, 160),
        ),
        (
            "cc.int8.onnx",
            TensorShape::nchw(1, 13, 64, 64),
            TensorShape::nchw(1, 6, 64, 64),
        ),
    ] {
        let (a, b, replaced) = both(file, input, output);
        assert!(
            replaced > 10,
            "{file}: {replaced} QuantizeLinear nodes replaced"
        );
        assert_eq!(a.len(), b.len());
        let differ = a
            .iter()
            .zip(&b)
            .filter(|(x, y)| x.to_bits() != y.to_bits())
            .count();
        assert_eq!(differ, 0, "{file}: {differ} output values differ");
        assert!(a.iter().any(|&v| v != 0.0), "{file}: all-zero output");
    }
}
