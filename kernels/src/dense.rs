//! A dense convolution op for tract for few input channels (a net's stem: RGB + contour in), to
//! use in place of tract's own (`--depthwise sccn` turns it on with the depthwise op).
//!
//! Why: the segmentation net's stem (4 -> 16 channels, 3x3, 160 x 120) became tract's
//! `DirectSpatialConv`, 0.75 ms of the net's 5.8 (ONNX Runtime: 0.41 ms); the same sums on the
//! kernels of [`crate::depthwise`] took 0.40 ms alone (benches/LOG.md).
//!
//! How: [`DepthwiseConv2d::run_dense`]: the input channels' padded planes lie one after another,
//! and each output is one sum over a virtual kernel of `cin x kh` rows: its bias, then channel
//! 0's taps in row-major order, then channel 1's, and so on, with no FMA: the same bits on every
//! CPU and path, and the order of tract's generic kernels (which skip the padding taps where
//! this op adds zeros: the same sums except where a partial sum is exactly -0).
//!
//! [`replace_dense_convs`] swaps the op into a decluttered model before `into_optimized`, for
//! the convolutions it takes (f32, which includes an int8 QDQ net's stem: after declutter it is
//! an f32 conv on dequantized values, like its depthwise convs; NCHW, OIHW kernel, group 1, 2-4
//! input channels, 3x3 kernel at stride 1 (or 4 channels at stride 2), constant kernel and bias,
//! no dilation, explicit or no padding); anything else keeps tract's op.

use crate::depthwise::{DepthwiseConv2d, PlaneScratch, plain_conv_geometry, replace_convs};
use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::cnn::Conv;

/// A dense 2D convolution of few input channels (see the module docs).
#[derive(Debug, Clone, Hash, PartialEq, Eq)]
pub struct DenseConv2d {
    /// The kernel size, stride and padding (px).
    pub geometry: DepthwiseConv2d,
    /// Input channels (2-4).
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
}

impl DenseConv2d {
    /// Whether the compile-time kernels of [`DepthwiseConv2d::run_dense`] cover this geometry
    /// (anything else would run its generic loop, slower than tract's op).
    fn has_fixed_kernel(&self) -> bool {
        let g = &self.geometry;
        g.kernel == [3, 3]
            && self.cin >= 2
            && crate::depthwise::has_fixed_rows([self.cin * 3, 3], g.stride[1])
    }
}

impl Op for DenseConv2d {
    fn name(&self) -> StaticName {
        "SccnDenseConv2d".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        let g = &self.geometry;
        Ok(vec![format!(
            "{} -> {} channels, kernel {:?} stride {:?} pad {:?}",
            self.cin, self.cout, g.kernel, g.stride, g.pad
        )])
    }

    op_as_typed_op!();
}

impl EvalOp for DenseConv2d {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let (input, kernel, bias) = args_3!(inputs);
        let shape = input.shape();
        ensure!(shape.len() == 4, "dense conv: input rank {}", shape.len());
        let (n, c, h, w) = (shape[0], shape[1], shape[2], shape[3]);
        let [kh, kw] = self.geometry.kernel;
        ensure!(
            c == self.cin && kernel.shape() == [self.cout, c, kh, kw],
            "dense conv: kernel shape {:?} for {c} input channels",
            kernel.shape()
        );
        let Some([ho, wo]) = self.geometry.output_hw(h, w) else {
            bail!("dense conv: kernel larger than the padded input {h}x{w}")
        };
        let input = input.to_plain_array_view::<f32>()?;
        let input = input
            .as_slice()
            .ok_or_else(|| format_err!("dense conv: input is not contiguous"))?;
        let kernel = kernel.to_plain_array_view::<f32>()?;
        let kernel = kernel
            .as_slice()
            .ok_or_else(|| format_err!("dense conv: kernel is not contiguous"))?;
        let bias = bias.to_plain_array_view::<f32>()?;
        let bias: Vec<f32> = match bias.len() {
            1 => vec![bias.iter().next().copied().unwrap_or(0.0); self.cout],
            l if l == self.cout => bias.iter().copied().collect(),
            l => bail!("dense conv: {l} biases for {} output channels", self.cout),
        };
        ensure!(
            input.len() == n * c * h * w,
            "dense conv: tensor sizes do not match the shapes"
        );
        let mut output = Tensor::zero::<f32>(&[n, self.cout, ho, wo])?;
        let mut view = output.to_plain_array_view_mut::<f32>()?;
        let out = view
            .as_slice_mut()
            .ok_or_else(|| format_err!("dense conv: output is not contiguous"))?;
        let mut scratch = PlaneScratch::default();
        let (isz, osz) = (c * h * w, self.cout * ho * wo);
        for i in 0..n {
            let done = self.geometry.run_dense(
                &input[i * isz..(i + 1) * isz],
                h,
                w,
                c,
                kernel,
                &bias,
                &mut out[i * osz..(i + 1) * osz],
                &mut scratch,
            );
            ensure!(done, "dense conv: sizes do not fit the kernel");
        }
        drop(view);
        Ok(tvec!(output.into_tvalue()))
    }
}

impl TypedOp for DenseConv2d {
    as_op!();

    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let s = &inputs[0].shape;
        ensure!(s.len() == 4, "dense conv: input rank {}", s.len());
        let (h, w) = (s[2].to_usize()?, s[3].to_usize()?);
        let Some([ho, wo]) = self.geometry.output_hw(h, w) else {
            bail!("dense conv: kernel larger than the padded input {h}x{w}")
        };
        let shape: TVec<TDim> = tvec![s[0].clone(), self.cout.to_dim(), ho.to_dim(), wo.to_dim()];
        Ok(tvec!(f32::fact(shape)))
    }
}

/// The op for `conv` when it is a dense convolution this module runs, else `None`.
fn supported(model: &TypedModel, node: &TypedNode, conv: &Conv) -> Option<DenseConv2d> {
    if conv.group != 1 {
        return None;
    }
    let op = DenseConv2d {
        geometry: plain_conv_geometry(model, node, conv)?,
        cin: conv.pool_spec.input_channels,
        cout: conv.pool_spec.output_channels,
    };
    op.has_fixed_kernel().then_some(op)
}

/// Replaces every supported dense convolution of a decluttered model by [`DenseConv2d`];
/// returns how many were replaced.
pub fn replace_dense_convs(model: &mut TypedModel) -> TractResult<usize> {
    replace_convs(model, "dense conv", supported)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::test_util::{same_bits, values};

    /// bias, then channel by channel, taps in row-major order (padding taps as zeros)
    fn reference(
        g: &DepthwiseConv2d,
        x: &[f32],
        (cin, h, w): (usize, usize, usize),
        k: &[f32],
        bias: &[f32],
    ) -> Vec<f32> {
        let [ho, wo] = g.output_hw(h, w).unwrap();
        let [kh, kw] = g.kernel;
        let mut out = Vec::new();
        for (o, &b) in bias.iter().enumerate() {
            for oy in 0..ho {
                for ox in 0..wo {
                    let mut acc = b;
                    for c in 0..cin {
                        for ky in 0..kh {
                            for kx in 0..kw {
                                let iy = (oy * g.stride[0] + ky) as isize - g.pad[0] as isize;
                                let ix = (ox * g.stride[1] + kx) as isize - g.pad[1] as isize;
                                let inside =
                                    iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w;
                                let v = if inside {
                                    x[(c * h + iy as usize) * w + ix as usize]
                                } else {
                                    0.0
                                };
                                acc += k[((o * cin + c) * kh + ky) * kw + kx] * v;
                            }
                        }
                    }
                    out.push(acc);
                }
            }
        }
        out
    }

    #[test]
    fn dense_sums_match_the_naive_sum_bit_for_bit() {
        let mut scratch = PlaneScratch::default();
        for (cin, stride, pad) in [
            (4, [1, 1], [1, 1, 1, 1]),
            (3, [1, 1], [1, 1, 1, 1]),
            (2, [1, 1], [0, 1, 2, 0]),
            (4, [2, 2], [1, 1, 1, 1]),
            (4, [2, 1], [1, 0, 1, 1]),
            // no compile-time kernel: the generic loop
            (5, [1, 1], [1, 1, 1, 1]),
        ] {
            let g = DepthwiseConv2d {
                kernel: [3, 3],
                stride,
                pad,
            };
            for (h, w) in [(7, 9), (16, 40), (13, 70), (5, 131)] {
                let cout = 6;
                let x = values(cin * h * w, 3);
                let k = values(cout * cin * 9, 4);
                let b = values(cout, 5);
                let [ho, wo] = g.output_hw(h, w).unwrap();
                let mut out = vec![f32::NAN; cout * ho * wo];
                assert!(g.run_dense(&x, h, w, cin, &k, &b, &mut out, &mut scratch));
                let want = reference(&g, &x, (cin, h, w), &k, &b);
                assert!(
                    same_bits(&out, &want),
                    "cin {cin} {stride:?} {pad:?} {h}x{w}"
                );
            }
        }
    }

    #[test]
    fn sizes_that_do_not_fit_are_refused() {
        let g = DepthwiseConv2d {
            kernel: [3, 3],
            stride: [1, 1],
            pad: [1; 4],
        };
        let mut s = PlaneScratch::default();
        let (x, k, b) = (vec![0.0; 4 * 8 * 8], vec![0.0; 2 * 4 * 9], vec![0.0; 2]);
        let mut out = vec![0.0; 2 * 8 * 8];
        assert!(g.run_dense(&x, 8, 8, 4, &k, &b, &mut out, &mut s));
        // short input, short kernel, short output, too many taps
        assert!(!g.run_dense(&x[1..], 8, 8, 4, &k, &b, &mut out, &mut s));
        assert!(!g.run_dense(&x, 8, 8, 4, &k[1..], &b, &mut out, &mut s));
        assert!(!g.run_dense(&x, 8, 8, 4, &k, &b, &mut out[1..], &mut s));
        let x8 = vec![0.0; 8 * 8 * 8];
        assert!(!g.run_dense(&x8, 8, 8, 8, &vec![0.0; 2 * 8 * 9], &b, &mut out, &mut s));
        // and the op keeps tract's convolution for what it has no compile-time kernel for
        let op = |cin, kernel, stride| DenseConv2d {
            geometry: DepthwiseConv2d {
                kernel,
                stride,
                pad: [1; 4],
            },
            cin,
            cout: 16,
        };
        assert!(op(4, [3, 3], [1, 1]).has_fixed_kernel());
        assert!(op(4, [3, 3], [2, 2]).has_fixed_kernel());
        assert!(!op(5, [3, 3], [1, 1]).has_fixed_kernel());
        assert!(!op(3, [3, 3], [2, 2]).has_fixed_kernel());
        assert!(!op(4, [5, 5], [1, 1]).has_fixed_kernel());
        assert!(!op(1, [3, 3], [1, 1]).has_fixed_kernel());
    }
}
