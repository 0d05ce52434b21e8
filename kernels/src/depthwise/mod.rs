//! A depthwise 2D convolution op for tract, to use in place of tract's own (`--depthwise sccn`).
//!
//! Why: tract 0.23.10 has a hand-vectorised depthwise kernel only for wasm; on x86_64 and aarch64
//! its generic loops ran the shipped UNets' 11 depthwise convolutions 2.5-3.8x slower than ONNX
//! Runtime (per-op profile in `benches/LOG.md`), and they were a third of each net's time.
//!
//! How: each channel plane is copied once into zero-padded "phase" planes (one per stride phase,
//! so a stride-2 conv reads contiguous memory like a stride-1 one), then each output row is
//! computed in register blocks of 64, 32, 16 and 8 outputs, accumulating over the taps (rows under
//! 64 outputs two at a time at column stride 1, for more independent sums; 3x3 and 5x5 kernels
//! with their taps and column stride fixed at compile time, each kernel row sliced once so that
//! its taps are loads at constant offsets). Planes under 32 outputs wide go 8 channels at a time,
//! interleaved (the same compile-time kernels there). The code is compiled twice, for the baseline target and for AVX2 (picked at run time); neither uses FMA
//! and every output sums its bias and then its taps in row-major order (padding taps as zeros),
//! so the result is bit-identical on every CPU and path (tested against a naive sum).
//!
//! [`replace_depthwise_convs`] swaps the op into a decluttered model before `into_optimized`, for
//! the convolutions it supports (f32, NCHW or batch-less CHW, OIHW kernel, group = channels,
//! constant kernel and bias, no dilation, explicit or no padding); anything else keeps tract's op.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat, PaddingSpec};
use tract_onnx::tract_core::ops::nn::DataFormat;

/// Largest kernel (taps) the op takes; larger depthwise kernels keep tract's op.
const MAX_TAPS: usize = 64;
/// Channels computed together on narrow planes (one AVX2 register of f32).
const LANES: usize = 8;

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
    /// the zero-padded plane between calls (one buffer serves every call and geometry).
    #[allow(clippy::too_many_arguments)]
    pub fn run_plane(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        k: &[f32],
        bias: f32,
        out: &mut [f32],
        scratch: &mut PlaneScratch,
    ) {
        self.run_planes(input, h, w, 1, k, &[bias], out, scratch);
    }

    /// Runs the convolution on consecutive planes of `channels` channels (any number of images):
    /// plane p of `input` (`h x w` each) uses taps `k[c * taps..]` and `bias[c]`, c = p %
    /// channels, and fills plane p of `out`. Planes that do not fit the slices are left as they
    /// are. The geometry is set up once for all planes (what makes the deep 4x4 and 8x8 levels
    /// with hundreds of channels cheap).
    #[allow(clippy::too_many_arguments)]
    pub fn run_planes(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        channels: usize,
        k: &[f32],
        bias: &[f32],
        out: &mut [f32],
        scratch: &mut PlaneScratch,
    ) {
        let Some([ho, wo]) = self.output_hw(h, w) else {
            return;
        };
        let [kh, kw] = self.kernel;
        let taps = kh * kw;
        if taps > MAX_TAPS
            || channels == 0
            || h * w == 0
            || ho * wo == 0
            || k.len() < taps * channels
            || bias.len() < channels
        {
            return;
        }
        let (pt, pl) = (self.pad[0], self.pad[1]);
        let ph = h + pt + self.pad[2];
        let pw = w + pl + self.pad[3];
        let [sy, sx] = self.stride;
        let planes = (input.len() / (h * w)).min(out.len() / (ho * wo));
        // Narrow outputs (the deep 4x4 .. 16x16 levels, hundreds of channels) go 8 channels at a
        // time, interleaved; wide ones a plane at a time along rows. Same summation order, so
        // the same bits either way.
        let lanes = channels >= LANES && wo < 32;
        let need = if lanes {
            ph * pw * LANES
        } else {
            ph.div_ceil(sy) * pw.div_ceil(sx) * sy * sx
        };
        // Every plane writes the same positions, so the padding zeros of the first plane stay
        // in place for the next ones: zero the buffer only when the geometry changes.
        let key = (h, w, lanes, self.clone());
        if scratch.zeroed_for.as_ref() != Some(&key) || scratch.buf.len() != need {
            scratch.buf.clear();
            scratch.buf.resize(need, 0.0);
            scratch.zeroed_for = Some(key);
        }
        if lanes {
            let g = LaneGeometry {
                kernel: [kh, kw],
                stride: [sy, sx],
                pad_top_left: [pt, pl],
                pw,
                ho,
                wo,
            };
            lanes_dispatch(
                &g,
                input,
                h,
                w,
                channels,
                planes,
                &mut scratch.buf,
                k,
                bias,
                out,
            );
            return;
        }
        // The zero-padded plane split into sy x sx phases (phase (qy, qx) holds the padded
        // pixels (qy + sy r, qx + sx c)), each phq x pwq. Output (oy, ox), tap (ky, kx) then reads
        // phase (ky % sy, kx % sx) at (oy + ky / sy, ox + kx / sx): for a run of outputs along a
        // row every tap is one contiguous run of memory at a fixed offset, whatever the stride.
        let phq = ph.div_ceil(sy);
        let pwq = pw.div_ceil(sx);
        let plane = phq * pwq;
        // each tap's offset into the phases, row-major (the summation order)
        let mut offs = [0usize; MAX_TAPS];
        for ky in 0..kh {
            for kx in 0..kw {
                offs[ky * kw + kx] = ((ky % sy) * sx + kx % sx) * plane + (ky / sy) * pwq + kx / sx;
            }
        }
        let g = Geometry {
            kernel: [kh, kw],
            stride: [sy, sx],
            pad_top_left: [pt, pl],
            pwq,
            plane,
            ho,
            wo,
            offs,
        };
        planes_dispatch(
            &g,
            input,
            h,
            w,
            channels,
            planes,
            &mut scratch.buf,
            k,
            bias,
            out,
        );
    }

    /// A dense (group 1) convolution of `cin` input channels with this geometry, on the same
    /// kernels: the `cin` padded input planes lie one after another in `scratch`, and each
    /// output is one "depthwise" sum over a virtual kernel of `cin x kh` rows (channel 0's rows,
    /// then channel 1's, ...), so it sums its bias, then channel 0's taps in row-major order, then
    /// channel 1's, and so on (padding taps as zeros, no FMA: the same bits on every CPU and
    /// path, tested against a naive sum). `input` holds `cin` planes of `h x w` (one image), `k`
    /// the `[cout][cin][kh][kw]` weights, `bias` `cout` values, `out` `cout` output planes.
    /// Returns false (having written nothing) when the sizes do not fit or the virtual kernel has
    /// more than 64 taps.
    #[allow(clippy::too_many_arguments)]
    pub fn run_dense(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        cin: usize,
        k: &[f32],
        bias: &[f32],
        out: &mut [f32],
        scratch: &mut PlaneScratch,
    ) -> bool {
        let Some([ho, wo]) = self.output_hw(h, w) else {
            return false;
        };
        let [kh, kw] = self.kernel;
        let taps = kh * kw;
        let cout = bias.len();
        if cin == 0
            || cout == 0
            || cin * taps > MAX_TAPS
            || h * w == 0
            || ho * wo == 0
            || input.len() < cin * h * w
            || k.len() < cout * cin * taps
            || out.len() < cout * ho * wo
        {
            return false;
        }
        let (pt, pl) = (self.pad[0], self.pad[1]);
        let ph = h + pt + self.pad[2];
        let pw = w + pl + self.pad[3];
        let [sy, sx] = self.stride;
        let (phq, pwq) = (ph.div_ceil(sy), pw.div_ceil(sx));
        let plane = phq * pwq;
        // one input channel's phase planes
        let cstride = sy * sx * plane;
        let need = cin * cstride;
        let key = (h, w, false, self.clone());
        if scratch.zeroed_for.as_ref() != Some(&key) || scratch.buf.len() != need {
            scratch.buf.clear();
            scratch.buf.resize(need, 0.0);
            scratch.zeroed_for = Some(key);
        }
        let mut offs = [0usize; MAX_TAPS];
        for c in 0..cin {
            for ky in 0..kh {
                for kx in 0..kw {
                    offs[c * taps + ky * kw + kx] = c * cstride
                        + ((ky % sy) * sx + kx % sx) * plane
                        + (ky / sy) * pwq
                        + kx / sx;
                }
            }
        }
        let g = Geometry {
            kernel: [cin * kh, kw],
            stride: [sy, sx],
            pad_top_left: [pt, pl],
            pwq,
            plane,
            ho,
            wo,
            offs,
        };
        dense_dispatch(
            &g,
            input,
            h,
            w,
            cin,
            cstride,
            &mut scratch.buf,
            k,
            bias,
            out,
        );
        true
    }
}

/// Copies the `h x w` input plane into the zero-padded phase planes (see `run_plane`).
#[inline(always)]
fn scatter(g: &Geometry, input: &[f32], h: usize, w: usize, phases: &mut [f32]) {
    let [sy, sx] = g.stride;
    let [pt, pl] = g.pad_top_left;
    let (pwq, plane) = (g.pwq, g.plane);
    for (y, src) in input.chunks_exact(w).take(h).enumerate() {
        let py = y + pt;
        let row0 = (py % sy) * sx * plane + (py / sy) * pwq;
        match sx {
            1 => phases[row0 + pl..row0 + pl + w].copy_from_slice(src),
            2 => {
                // pairs (x, x + 1) go to the two column phases, in the order the padding gives
                let (first, second) = if pl % 2 == 0 { (0, 1) } else { (1, 0) };
                let a = row0 + first * plane + pl / 2;
                let b = row0 + second * plane + pl.div_ceil(2);
                // The two destinations as disjoint slices (the even column phase lies below the
                // odd one), so that the split of the pairs vectorises (written through one slice
                // at two offsets it went element by element: the 5x5 stride-2 convs spent a large
                // part of their time here).
                let (lo, hi) = (a.min(b), a.max(b));
                let (head, tail) = phases.split_at_mut(hi);
                let (da, db) = if a < b {
                    (&mut head[lo..], &mut tail[..])
                } else {
                    (&mut tail[..], &mut head[lo..])
                };
                for ((pr, x), y) in src.chunks_exact(2).zip(da.iter_mut()).zip(db.iter_mut()) {
                    *x = pr[0];
                    *y = pr[1];
                }
                if w % 2 == 1 {
                    da[w / 2] = src[w - 1];
                }
            }
            _ => {
                for qx in 0..sx {
                    let x0 = (qx + sx - pl % sx) % sx;
                    if x0 >= w {
                        continue;
                    }
                    let dst = row0 + qx * plane + (x0 + pl) / sx;
                    let n = (w - x0).div_ceil(sx);
                    for (d, &v) in phases[dst..dst + n]
                        .iter_mut()
                        .zip(src[x0..].iter().step_by(sx))
                    {
                        *d = v;
                    }
                }
            }
        }
    }
}

/// Scratch memory of [`DepthwiseConv2d::run_plane`]: the phase planes (whose padding zeros are
/// written once per geometry and then kept).
#[derive(Debug, Default)]
pub struct PlaneScratch {
    buf: Vec<f32>,
    zeroed_for: Option<(usize, usize, bool, DepthwiseConv2d)>,
}

/// What the kernels need to know about one plane.
struct Geometry {
    kernel: [usize; 2],
    stride: [usize; 2],
    /// Zero padding above and left of the plane.
    pad_top_left: [usize; 2],
    /// Width of one phase row.
    pwq: usize,
    /// Length of one phase plane (with its slack).
    plane: usize,
    /// Output height and width.
    ho: usize,
    wo: usize,
    /// Each tap's offset into the phases, row-major.
    offs: [usize; MAX_TAPS],
}

/// Geometry of the channel-interleaved path.
struct LaneGeometry {
    kernel: [usize; 2],
    stride: [usize; 2],
    pad_top_left: [usize; 2],
    /// Padded plane width.
    pw: usize,
    ho: usize,
    wo: usize,
}

mod lanes;
mod rows;

use lanes::*;
pub(crate) use rows::has_fixed_rows;
use rows::*;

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
        // NCHW, or CHW: tract's declutter drops the batch axis of a chain of convs whose matrix
        // products it runs batch-less (the MBConv blocks of an EfficientNet encoder)
        let (n, c, h, w) = match *shape {
            [n, c, h, w] => (n, c, h, w),
            [c, h, w] => (1, c, h, w),
            _ => bail!("depthwise conv: input rank {}", shape.len()),
        };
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
        let mut output = if shape.len() == 3 {
            Tensor::zero::<f32>(&[c, ho, wo])?
        } else {
            Tensor::zero::<f32>(&[n, c, ho, wo])?
        };
        let mut view = output.to_plain_array_view_mut::<f32>()?;
        let out = view
            .as_slice_mut()
            .ok_or_else(|| format_err!("depthwise conv: output is not contiguous"))?;
        ensure!(
            input.len() == n * c * h * w && kernel.len() == c * taps,
            "depthwise conv: tensor sizes do not match the shapes"
        );
        let mut scratch = PlaneScratch::default();
        self.run_planes(input, h, w, c, kernel, &bias, out, &mut scratch);
        drop(view);
        Ok(tvec!(output.into_tvalue()))
    }
}

impl TypedOp for DepthwiseConv2d {
    as_op!();

    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let s = &inputs[0].shape;
        let r = s.len();
        ensure!(r == 4 || r == 3, "depthwise conv: input rank {r}");
        let (h, w) = (s[r - 2].to_usize()?, s[r - 1].to_usize()?);
        let Some([ho, wo]) = self.output_hw(h, w) else {
            bail!("depthwise conv: kernel larger than the padded input {h}x{w}")
        };
        let mut shape: TVec<TDim> = s.iter().take(r - 2).cloned().collect();
        shape.push(ho.to_dim());
        shape.push(wo.to_dim());
        Ok(tvec!(f32::fact(shape)))
    }
}

/// The kernel size, stride and padding of `conv` when it is a 2D convolution that sccn's ops
/// can take whatever its channels: f32 throughout, NCHW input of rank 4, OIHW kernel, constant
/// kernel and bias, no dilation, explicit or no padding; `None` otherwise.
pub(crate) fn plain_conv_geometry(
    model: &TypedModel,
    node: &TypedNode,
    conv: &Conv,
) -> Option<DepthwiseConv2d> {
    conv_geometry(model, node, conv, false)
}

/// [`plain_conv_geometry`], with `batchless` also for a CHW input of rank 3 (what tract's
/// declutter makes of the depthwise convs between batch-less matrix products).
fn conv_geometry(
    model: &TypedModel,
    node: &TypedNode,
    conv: &Conv,
    batchless: bool,
) -> Option<DepthwiseConv2d> {
    let ps = &conv.pool_spec;
    let chw = batchless && ps.data_format == DataFormat::CHW;
    if conv.q_params.is_some()
        || (ps.data_format != DataFormat::NCHW && !chw)
        || conv.kernel_fmt != KernelFormat::OIHW
        || ps.kernel_shape.len() != 2
        || node.inputs.len() != 3
        || ps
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
    let input_rank_ok = facts[0].is_some_and(|f| f.rank() == if chw { 3 } else { 4 });
    if !(f32_ok && consts && input_rank_ok) {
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

/// The op for `conv` when it is a depthwise convolution this module runs, else `None`.
fn supported(model: &TypedModel, node: &TypedNode, conv: &Conv) -> Option<DepthwiseConv2d> {
    let ps = &conv.pool_spec;
    let channels = ps.input_channels;
    if conv.group != channels
        || ps.output_channels != channels
        || ps.kernel_shape.iter().product::<usize>() > MAX_TAPS
    {
        return None;
    }
    let op = conv_geometry(model, node, conv, true)?;
    // Where tract's own op measured faster (benches/LOG.md): stride 1 on wide planes (rows of
    // 256 outputs or more: the first levels of a segmentation net at 320 x 240), which it runs
    // without copying the input. On 160-px rows (the 160 x 120 segmentation net's full-resolution
    // upsampler, 16 channels) sccn's took 1.15-1.34 ms against tract's 0.89-2.55 ms (median 1.25
    // against 2.35, five alternating runs), and on the 64-px colour-code net sccn's was faster at
    // every level. Both sum in the same order (the shipped package's pose bits are the same
    // either way), so mixing them changes no bit.
    let shape = model
        .outlet_fact(*node.inputs.first()?)
        .ok()
        .and_then(|f| f.shape.as_concrete().map(|s| s.to_vec()));
    if let Some(s) = shape
        && s.len() >= 3
        && op.stride == [1, 1]
        && op
            .output_hw(s[s.len() - 2], s[s.len() - 1])
            .is_some_and(|[_, wo]| wo >= 256)
    {
        return None;
    }
    Some(op)
}

/// Replaces every `Conv` node of a decluttered model for which `pick` gives an op by that op
/// (after checking that it gives tract's output shape); returns how many were replaced. `what`
/// names the op in errors.
pub(crate) fn replace_convs<O: TypedOp>(
    model: &mut TypedModel,
    what: &str,
    pick: impl Fn(&TypedModel, &TypedNode, &Conv) -> Option<O>,
) -> TractResult<usize> {
    let mut replaced = 0;
    for id in 0..model.nodes().len() {
        let op = {
            let node = model.node(id);
            let Some(conv) = node.op_as::<Conv>() else {
                continue;
            };
            pick(model, node, conv)
        };
        if let Some(op) = op {
            let before = model.node_output_facts(id)?[0].shape.clone();
            let facts: TVec<TypedFact> = model.node_input_facts(id)?.into_iter().cloned().collect();
            let refs: TVec<&TypedFact> = facts.iter().collect();
            let after = op.output_facts(&refs)?;
            ensure!(
                after[0].shape == before,
                "{what} {}: shape {:?} where tract has {:?}",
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

/// Replaces every supported depthwise convolution of a decluttered model by
/// [`DepthwiseConv2d`]; returns how many were replaced.
pub fn replace_depthwise_convs(model: &mut TypedModel) -> TractResult<usize> {
    replace_convs(model, "depthwise conv", supported)
}

#[cfg(test)]
mod tests;
