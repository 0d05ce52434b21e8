//! A depthwise 2D convolution op for tract, to use in place of tract's own (`--depthwise sccn`).
//!
//! Why: tract 0.23.10 has a hand-vectorised depthwise kernel only for wasm; on x86_64 and aarch64
//! its generic loops ran the shipped UNets' 11 depthwise convolutions 2.5-3.8x slower than ONNX
//! Runtime (per-op profile in `benches/README.md`), and they were a third of each net's time.
//! Status: this auto-vectorised version is correct (bit-exact against a naive sum, tested) but
//! measured 1.2-1.7x slower per layer than tract's own, so it is not the default; it is the
//! scaffold (graph rewrite, op, tests) for an explicit-SIMD kernel.
//! This op copies each channel plane once into a zero-padded scratch plane and computes blocks
//! of 16 outputs of a row at a time, accumulating in registers over the taps (the horizontal
//! stride is a compile-time constant for 1 and 2), which the compiler vectorises; every output
//! element still sums its bias and taps in one fixed order (bias, then row-major taps, padding
//! taps as zeros), so the result is the same on every CPU and with or without SIMD.
//!
//! [`replace_depthwise_convs`] swaps the op into a decluttered model before `into_optimized`, for
//! the convolutions it supports (f32, NCHW, OIHW kernel, group = channels, constant kernel and
//! bias, no dilation, explicit or no padding); anything else keeps tract's op.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat, PaddingSpec};
use tract_onnx::tract_core::ops::nn::DataFormat;

/// Largest kernel (taps) of the vector path; larger kernels take the scalar path.
const MAX_TAPS: usize = 49;

/// Geometry of one depthwise convolution (NCHW input, `[C, 1, kh, kw]` kernel, `[C]` bias).
#[derive(Debug, Clone, Hash, PartialEq, Eq)]
pub struct DepthwiseConv2d {
    /// Kernel height and width (px).
    pub kernel: [usize; 2],
    /// Stride along y and x (px, >= 1).
    pub stride: [usize; 2],
    /// Zero padding: top, left, bottom, right (px).
    pub pad: [usize; 4],
}

impl DepthwiseConv2d {
    /// Output height and width for an `h x w` input, or `None` when the kernel does not fit.
    pub fn output_hw(&self, h: usize, w: usize) -> Option<[usize; 2]> {
        let ph = h + self.pad[0] + self.pad[2];
        let pw = w + self.pad[1] + self.pad[3];
        if ph < self.kernel[0] || pw < self.kernel[1] || self.stride[0] == 0 || self.stride[1] == 0
        {
            return None;
        }
        Some([
            (ph - self.kernel[0]) / self.stride[0] + 1,
            (pw - self.kernel[1]) / self.stride[1] + 1,
        ])
    }

    /// Runs the convolution on one plane: `input` is `h x w`, `out` is the output plane
    /// ([`Self::output_hw`]), `k` the `kh x kw` taps, `bias` the channel's bias; `scratch` holds
    /// the zero-padded plane (resized as needed, so one buffer serves every call).
    #[allow(clippy::too_many_arguments)]
    pub fn run_plane(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        k: &[f32],
        bias: f32,
        out: &mut [f32],
        scratch: &mut Vec<f32>,
    ) {
        let Some([ho, wo]) = self.output_hw(h, w) else {
            return;
        };
        let (pt, pl) = (self.pad[0], self.pad[1]);
        let ph = h + pt + self.pad[2];
        let pw = w + pl + self.pad[3];
        scratch.clear();
        scratch.resize(ph * pw, 0.0);
        for y in 0..h {
            let dst = (y + pt) * pw + pl;
            scratch[dst..dst + w].copy_from_slice(&input[y * w..(y + 1) * w]);
        }
        match self.stride[1] {
            1 => self.rows::<1>(scratch, pw, k, bias, out, ho, wo),
            2 => self.rows::<2>(scratch, pw, k, bias, out, ho, wo),
            _ => self.rows_any(scratch, pw, k, bias, out, ho, wo),
        }
    }

    /// Output rows for a horizontal stride `SX` known at compile time: blocks of 16 outputs
    /// accumulate in registers over the taps (bias first, then taps row-major: the order of
    /// every output element is fixed, whatever the vector width).
    #[allow(clippy::too_many_arguments)]
    fn rows<const SX: usize>(
        &self,
        padded: &[f32],
        pw: usize,
        k: &[f32],
        bias: f32,
        out: &mut [f32],
        ho: usize,
        wo: usize,
    ) {
        const B: usize = 16;
        let [kh, kw] = self.kernel;
        let sy = self.stride[0];
        // every tap's weight replicated across a block, so the inner loop is load-multiply-add
        // on whole vectors (no broadcast per tap and block)
        let mut wv = [[0.0f32; B]; MAX_TAPS];
        let taps = kh * kw;
        if taps > MAX_TAPS {
            return self.rows_any(padded, pw, k, bias, out, ho, wo);
        }
        for (t, v) in wv.iter_mut().enumerate().take(taps) {
            *v = [k[t]; B];
        }
        for oy in 0..ho {
            let row = &mut out[oy * wo..(oy + 1) * wo];
            let base = oy * sy * pw;
            let mut ox0 = 0;
            while ox0 + B <= wo {
                let mut acc = [bias; B];
                for ky in 0..kh {
                    let r = &padded[base + ky * pw + ox0 * SX..];
                    for kx in 0..kw {
                        let wt = &wv[ky * kw + kx];
                        let src = &r[kx..kx + (B - 1) * SX + 1];
                        for j in 0..B {
                            acc[j] += wt[j] * src[j * SX];
                        }
                    }
                }
                row[ox0..ox0 + B].copy_from_slice(&acc);
                ox0 += B;
            }
            for (ox, o) in row.iter_mut().enumerate().skip(ox0) {
                *o = self.one_output(padded, pw, k, bias, base + ox * SX);
            }
        }
    }

    /// Any horizontal stride, one output at a time (same order of operations).
    #[allow(clippy::too_many_arguments)]
    fn rows_any(
        &self,
        padded: &[f32],
        pw: usize,
        k: &[f32],
        bias: f32,
        out: &mut [f32],
        ho: usize,
        wo: usize,
    ) {
        let [sy, sx] = self.stride;
        for oy in 0..ho {
            for ox in 0..wo {
                out[oy * wo + ox] = self.one_output(padded, pw, k, bias, oy * sy * pw + ox * sx);
            }
        }
    }

    /// One output: bias, then the taps row-major, reading the padded plane from `origin`.
    fn one_output(&self, padded: &[f32], pw: usize, k: &[f32], bias: f32, origin: usize) -> f32 {
        let [kh, kw] = self.kernel;
        let mut acc = bias;
        for ky in 0..kh {
            let r = &padded[origin + ky * pw..];
            for kx in 0..kw {
                acc += k[ky * kw + kx] * r[kx];
            }
        }
        acc
    }
}

impl Op for DepthwiseConv2d {
    fn name(&self) -> StaticName {
        "SccnDepthwiseConv2d".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!(
            "kernel {:?} stride {:?} pad {:?}",
            self.kernel, self.stride, self.pad
        )])
    }

    op_as_typed_op!();
}

impl EvalOp for DepthwiseConv2d {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let (input, kernel, bias) = args_3!(inputs);
        let shape = input.shape();
        ensure!(
            shape.len() == 4,
            "depthwise conv: input rank {}",
            shape.len()
        );
        let (n, c, h, w) = (shape[0], shape[1], shape[2], shape[3]);
        ensure!(
            kernel.shape() == [c, 1, self.kernel[0], self.kernel[1]],
            "depthwise conv: kernel shape {:?} for {c} channels",
            kernel.shape()
        );
        let Some([ho, wo]) = self.output_hw(h, w) else {
            bail!("depthwise conv: kernel larger than the padded input {h}x{w}")
        };
        let input = input.to_plain_array_view::<f32>()?;
        let input = input
            .as_slice()
            .ok_or_else(|| format_err!("depthwise conv: input is not contiguous"))?;
        let kernel = kernel.to_plain_array_view::<f32>()?;
        let kernel = kernel
            .as_slice()
            .ok_or_else(|| format_err!("depthwise conv: kernel is not contiguous"))?;
        let bias = bias.to_plain_array_view::<f32>()?;
        let bias: Vec<f32> = match bias.len() {
            1 => vec![bias.iter().next().copied().unwrap_or(0.0); c],
            l if l == c => bias.iter().copied().collect(),
            l => bail!("depthwise conv: {l} biases for {c} channels"),
        };
        let taps = self.kernel[0] * self.kernel[1];
        let mut output = Tensor::zero::<f32>(&[n, c, ho, wo])?;
        let mut view = output.to_plain_array_view_mut::<f32>()?;
        let out = view
            .as_slice_mut()
            .ok_or_else(|| format_err!("depthwise conv: output is not contiguous"))?;
        let mut scratch = Vec::new();
        for (p, plane) in out.chunks_exact_mut(ho * wo).enumerate() {
            let ch = p % c;
            self.run_plane(
                &input[p * h * w..(p + 1) * h * w],
                h,
                w,
                &kernel[ch * taps..(ch + 1) * taps],
                bias[ch],
                plane,
                &mut scratch,
            );
        }
        drop(view);
        Ok(tvec!(output.into_tvalue()))
    }
}

impl TypedOp for DepthwiseConv2d {
    as_op!();

    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let s = &inputs[0].shape;
        ensure!(s.len() == 4, "depthwise conv: input rank {}", s.len());
        let (h, w) = (s[2].to_usize()?, s[3].to_usize()?);
        let Some([ho, wo]) = self.output_hw(h, w) else {
            bail!("depthwise conv: kernel larger than the padded input {h}x{w}")
        };
        let shape: TVec<TDim> = tvec![s[0].clone(), s[1].clone(), ho.to_dim(), wo.to_dim()];
        Ok(tvec!(f32::fact(shape)))
    }
}

/// The op for `conv` when it is a depthwise convolution this module runs, else `None`.
fn supported(model: &TypedModel, node: &TypedNode, conv: &Conv) -> Option<DepthwiseConv2d> {
    let ps = &conv.pool_spec;
    let channels = ps.input_channels;
    if conv.q_params.is_some()
        || ps.data_format != DataFormat::NCHW
        || conv.kernel_fmt != KernelFormat::OIHW
        || conv.group != channels
        || ps.output_channels != channels
        || ps.kernel_shape.len() != 2
        || node.inputs.len() != 3
    {
        return None;
    }
    if ps
        .dilations
        .as_ref()
        .is_some_and(|d| d.iter().any(|&x| x != 1))
    {
        return None;
    }
    let facts: Vec<_> = node
        .inputs
        .iter()
        .map(|i| model.outlet_fact(*i).ok())
        .collect();
    let f32_ok = facts
        .iter()
        .all(|f| f.is_some_and(|f| f.datum_type == f32::datum_type()));
    let consts = facts[1..]
        .iter()
        .all(|f| f.is_some_and(|f| f.konst.is_some()));
    let input_rank4 = facts[0].is_some_and(|f| f.rank() == 4);
    if !(f32_ok && consts && input_rank4) {
        return None;
    }
    let pad = match &ps.padding {
        PaddingSpec::Valid => [0; 4],
        PaddingSpec::Explicit(b, a) if b.len() == 2 && a.len() == 2 => [b[0], b[1], a[0], a[1]],
        _ => return None,
    };
    let stride = match &ps.strides {
        None => [1, 1],
        Some(s) if s.len() == 2 && s.iter().all(|&x| x >= 1) => [s[0], s[1]],
        Some(_) => return None,
    };
    Some(DepthwiseConv2d {
        kernel: [ps.kernel_shape[0], ps.kernel_shape[1]],
        stride,
        pad,
    })
}

/// Replaces every supported depthwise convolution of a decluttered model by
/// [`DepthwiseConv2d`]; returns how many were replaced.
pub fn replace_depthwise_convs(model: &mut TypedModel) -> TractResult<usize> {
    let mut replaced = 0;
    for id in 0..model.nodes().len() {
        let op = {
            let node = model.node(id);
            let Some(conv) = node.op_as::<Conv>() else {
                continue;
            };
            supported(model, node, conv)
        };
        if let Some(op) = op {
            let before = model.node_output_facts(id)?[0].shape.clone();
            let facts: TVec<TypedFact> = model.node_input_facts(id)?.into_iter().cloned().collect();
            let refs: TVec<&TypedFact> = facts.iter().collect();
            let after = op.output_facts(&refs)?;
            ensure!(
                after[0].shape == before,
                "depthwise conv {}: shape {:?} where tract has {:?}",
                model.node(id).name,
                after[0].shape,
                before
            );
            model.node_mut(id).op = Box::new(op);
            replaced += 1;
        }
    }
    Ok(replaced)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Naive reference: every output element as bias + taps in row-major order, padding as zero.
    fn reference(
        op: &DepthwiseConv2d,
        x: &[f32],
        h: usize,
        w: usize,
        k: &[f32],
        b: f32,
    ) -> Vec<f32> {
        let [ho, wo] = op.output_hw(h, w).unwrap();
        let mut out = vec![0.0; ho * wo];
        for oy in 0..ho {
            for ox in 0..wo {
                let mut acc = b;
                for ky in 0..op.kernel[0] {
                    for kx in 0..op.kernel[1] {
                        let iy = (oy * op.stride[0] + ky) as isize - op.pad[0] as isize;
                        let ix = (ox * op.stride[1] + kx) as isize - op.pad[1] as isize;
                        let v = if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                            x[iy as usize * w + ix as usize]
                        } else {
                            0.0 // zero padding, multiplied like any tap
                        };
                        acc += k[ky * op.kernel[1] + kx] * v;
                    }
                }
                out[oy * wo + ox] = acc;
            }
        }
        out
    }

    fn data(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| {
                ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8) as f32
                    / 16_777_216.0
                    - 0.5
            })
            .collect()
    }

    #[test]
    fn plane_matches_the_naive_sum_bit_for_bit() {
        for (kernel, stride, pad) in [
            ([3, 3], [1, 1], [1, 1, 1, 1]),
            ([5, 5], [2, 2], [2, 2, 2, 2]),
            ([5, 5], [2, 2], [2, 2, 1, 1]),
            ([3, 3], [2, 1], [0, 1, 2, 0]),
            ([1, 1], [1, 1], [0, 0, 0, 0]),
            ([3, 5], [1, 3], [0, 0, 0, 0]),
        ] {
            let op = DepthwiseConv2d {
                kernel,
                stride,
                pad,
            };
            for (h, w) in [(8, 8), (7, 13), (16, 5), (5, 5), (9, 37), (20, 64)] {
                let x = data(h * w, 1);
                let k = data(kernel[0] * kernel[1], 7);
                let Some([ho, wo]) = op.output_hw(h, w) else {
                    continue;
                };
                let mut out = vec![f32::NAN; ho * wo];
                let mut scratch = vec![f32::NAN; 3];
                op.run_plane(&x, h, w, &k, 0.25, &mut out, &mut scratch);
                let want = reference(&op, &x, h, w, &k, 0.25);
                let same = out
                    .iter()
                    .zip(&want)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{op:?} {h}x{w}");
            }
        }
    }

    #[test]
    fn output_size_and_too_small_input() {
        let op = DepthwiseConv2d {
            kernel: [5, 5],
            stride: [2, 2],
            pad: [2, 2, 2, 2],
        };
        assert_eq!(op.output_hw(128, 128), Some([64, 64]));
        assert_eq!(op.output_hw(240, 320), Some([120, 160]));
        let big = DepthwiseConv2d {
            kernel: [7, 7],
            stride: [1, 1],
            pad: [0; 4],
        };
        assert_eq!(big.output_hw(3, 10), None);
    }

    #[test]
    fn eval_checks_shapes_instead_of_panicking() {
        let op = DepthwiseConv2d {
            kernel: [3, 3],
            stride: [1, 1],
            pad: [1, 1, 1, 1],
        };
        let x = Tensor::from_shape(&[1, 2, 4, 4], &data(32, 3)).unwrap();
        let bad_k = Tensor::from_shape(&[3, 1, 3, 3], &data(27, 4)).unwrap();
        let b = Tensor::from_shape(&[2], &[0.0f32, 1.0]).unwrap();
        let r = EvalOp::eval(
            &op,
            &EvalContext::out_of_plan(),
            tvec!(
                x.clone().into_tvalue(),
                bad_k.into_tvalue(),
                b.clone().into_tvalue()
            ),
        );
        assert!(r.is_err());
        let k = Tensor::from_shape(&[2, 1, 3, 3], &data(18, 4)).unwrap();
        let r = EvalOp::eval(
            &op,
            &EvalContext::out_of_plan(),
            tvec!(x.into_tvalue(), k.into_tvalue(), b.into_tvalue()),
        )
        .unwrap();
        assert_eq!(r[0].shape(), &[1, 2, 4, 4]);
    }
}
