//! A pointwise (1x1) 2D convolution op for tract, to use in place of tract's matrix product
//! (`--pointwise sccn`).
//!
//! Why: tract turns a 1x1 convolution into a matrix product (`OptMatMul`) whose input is first
//! packed into panels (`OptMatMulPack`). On the shipped UNets the products are short (16 to 384
//! input channels) and wide (up to 19,200 pixels), so packing and panel overhead take a large
//! part of the time: the dense convs were the rest of tract's gap to ONNX Runtime once the
//! depthwise ones ran on sccn's op (per-op profile in `benches/LOG.md`).
//!
//! How: NCHW planes are already the layout a 1x1 convolution wants (each input channel a
//! contiguous run of pixels), so the op reads them in place: blocks of 4 output channels x 16
//! pixels are accumulated over the input channels (8 accumulators of 8 lanes with AVX2), the
//! weights repacked once at load as `[block][input channel][4]`. The code is compiled for the
//! baseline target and for AVX2 (picked at run time); neither uses FMA, and every output sums
//! its bias and then the input channels in ascending order, so the result is bit-identical on
//! every CPU and path (tested against a naive sum).
//!
//! [`replace_pointwise_convs`] swaps the op in for the 1x1 convolutions of a typed model before
//! it is decluttered (declutter would turn them into einsums): f32, NCHW, OIHW kernel, group 1,
//! stride 1, no padding, constant kernel, planes of at least 4,096 pixels and at most 64 output
//! channels (where it measured faster than tract). Anything else keeps tract's path.

use std::sync::Arc;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::array::TypedConcat;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat, PaddingSpec};
use tract_onnx::tract_core::ops::nn::DataFormat;

/// Smallest plane (pixels) the op takes a convolution for; see `supported`.
const MIN_PIXELS: usize = 4096;
/// Most output channels the op takes a convolution for; see `supported`.
const MAX_OUT_CHANNELS: usize = 64;
/// Output channels per register block.
const CO: usize = 4;
// `pixel_block` spells out the four accumulators.
const _: () = assert!(CO == 4);
/// Pixels per register block (two AVX2 registers of f32).
const PX: usize = 16;

/// A 1x1 convolution with its weights repacked for the kernel (see the module docs).
#[derive(Debug, Clone)]
pub struct PointwiseConv2d {
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Channels of each data input, in order (their sum is `cin`): a convolution of a channel
    /// concatenation reads the concatenated tensors in place.
    pub parts: Vec<usize>,
    /// `[cout.div_ceil(4)][cin][4]` weights (zeros past `cout`).
    packed: Arc<Vec<[f32; CO]>>,
    /// `[cout.div_ceil(4)][4]` biases (zeros past `cout`).
    bias: Arc<Vec<[f32; CO]>>,
    /// The bias comes as the op's last input at run time (a graph whose bias is not a constant
    /// before declutter folds it), not from `bias`.
    pub bias_input: bool,
}

// Equal when the weights have the same bits (so `Eq` holds: no NaN != NaN).
impl PartialEq for PointwiseConv2d {
    fn eq(&self, other: &Self) -> bool {
        let bits = |v: &[[f32; CO]]| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
        self.cin == other.cin
            && self.cout == other.cout
            && self.parts == other.parts
            && bits(&self.packed) == bits(&other.packed)
            && bits(&self.bias) == bits(&other.bias)
            && self.bias_input == other.bias_input
    }
}

impl Eq for PointwiseConv2d {}

impl PointwiseConv2d {
    /// The op for a `[cout, cin]` weight matrix (row-major, output channel first) and `cout`
    /// biases; `None` when the sizes do not match or a size is zero.
    pub fn new(cin: usize, cout: usize, weights: &[f32], bias: &[f32]) -> Option<Self> {
        if cin == 0 || cout == 0 || weights.len() != cin * cout || bias.len() != cout {
            return None;
        }
        let blocks = cout.div_ceil(CO);
        let mut packed = vec![[0.0f32; CO]; blocks * cin];
        let mut b = vec![[0.0f32; CO]; blocks];
        for co in 0..cout {
            let (blk, j) = (co / CO, co % CO);
            b[blk][j] = bias[co];
            for ci in 0..cin {
                packed[blk * cin + ci][j] = weights[co * cin + ci];
            }
        }
        Some(Self {
            cin,
            cout,
            parts: vec![cin],
            packed: Arc::new(packed),
            bias: Arc::new(b),
            bias_input: false,
        })
    }

    /// The same op reading its input channels from `parts.len()` tensors (channel counts
    /// `parts`, summing to `cin`; at most 8 parts), as if they were concatenated; `None` when
    /// they do not sum up or there are too many.
    pub fn with_parts(mut self, parts: Vec<usize>) -> Option<Self> {
        if parts.is_empty()
            || parts.len() > MAX_PARTS
            || parts.contains(&0)
            || parts.iter().sum::<usize>() != self.cin
        {
            return None;
        }
        self.parts = parts;
        Some(self)
    }

    /// Runs the convolution on `images` images: `input` is `[images][cin][hw]`, `out` is
    /// `[images][cout][hw]` (`hw` pixels per plane). Returns `false` (and leaves `out` as it is)
    /// when the slice lengths do not match or the op has several input parts.
    pub fn run(&self, input: &[f32], images: usize, hw: usize, out: &mut [f32]) -> bool {
        self.parts.len() == 1 && self.run_parts(&[input], images, hw, out)
    }

    /// Runs the convolution on `images` images whose channels come from `inputs` (one slice per
    /// part, `[images][parts[t]][hw]` each, concatenated along the channels), into `out`
    /// (`[images][cout][hw]`). Returns `false` (and leaves `out` as it is) when the slice
    /// lengths do not match.
    pub fn run_parts(&self, inputs: &[&[f32]], images: usize, hw: usize, out: &mut [f32]) -> bool {
        self.run_packed(inputs, &self.bias, images, hw, out)
    }

    /// [`Self::run_parts`] with the biases given here (`cout` of them) instead of the op's.
    pub fn run_parts_with_bias(
        &self,
        inputs: &[&[f32]],
        bias: &[f32],
        images: usize,
        hw: usize,
        out: &mut [f32],
    ) -> bool {
        if bias.len() != self.cout {
            return false;
        }
        let mut packed = vec![[0.0f32; CO]; self.cout.div_ceil(CO)];
        for (co, &b) in bias.iter().enumerate() {
            packed[co / CO][co % CO] = b;
        }
        self.run_packed(inputs, &packed, images, hw, out)
    }

    /// Checks the slice lengths, then runs with `bias` in the kernel's `[block][4]` layout.
    fn run_packed(
        &self,
        inputs: &[&[f32]],
        bias: &[[f32; CO]],
        images: usize,
        hw: usize,
        out: &mut [f32],
    ) -> bool {
        let sizes_ok = inputs.len() == self.parts.len()
            && inputs
                .iter()
                .zip(&self.parts)
                .all(|(x, &c)| x.len() == images * c * hw)
            && out.len() == images * self.cout * hw;
        if !sizes_ok {
            return false;
        }
        if hw == 0 || images == 0 {
            return true;
        }
        dispatch(self, inputs, bias, images, hw, out);
        true
    }
}

avx2_dispatch! {
    fn dispatch, body_avx2 => body(
        op: &PointwiseConv2d,
        inputs: &[&[f32]],
        bias: &[[f32; CO]],
        images: usize,
        hw: usize,
        out: &mut [f32],
    )
}

/// Most data inputs of one op (a channel concatenation of up to this many tensors).
const MAX_PARTS: usize = 8;

#[inline(always)]
fn body(
    op: &PointwiseConv2d,
    inputs: &[&[f32]],
    bias: &[[f32; CO]],
    images: usize,
    hw: usize,
    out: &mut [f32],
) {
    let cout = op.cout;
    for n in 0..images {
        // this image's planes of every part, with their channel counts
        let mut xs: [(&[f32], usize); MAX_PARTS] = [(&[], 0); MAX_PARTS];
        for (t, (x, &c)) in inputs.iter().zip(&op.parts).take(MAX_PARTS).enumerate() {
            xs[t] = (&x[n * c * hw..(n + 1) * c * hw], c);
        }
        let xs = &xs[..inputs.len().min(MAX_PARTS)];
        let y = &mut out[n * cout * hw..(n + 1) * cout * hw];
        // Pixel blocks outermost: a block's input (cin x 16 floats, 24 KiB at 384 channels)
        // stays in L1 while every output-channel block reads it.
        let mut p0 = 0;
        while p0 + PX <= hw {
            pixel_block::<PX>(op, xs, bias, hw, p0, y);
            p0 += PX;
        }
        while p0 + 4 <= hw {
            pixel_block::<4>(op, xs, bias, hw, p0, y);
            p0 += 4;
        }
        while p0 < hw {
            pixel_block::<1>(op, xs, bias, hw, p0, y);
            p0 += 1;
        }
    }
}

/// Every output channel at pixels `p0 .. p0 + P`; input channels in order, part after part.
#[inline(always)]
fn pixel_block<const P: usize>(
    op: &PointwiseConv2d,
    xs: &[(&[f32], usize)],
    bias: &[[f32; CO]],
    hw: usize,
    p0: usize,
    y: &mut [f32],
) {
    let cin = op.cin;
    for (blk, (w, b)) in op.packed.chunks_exact(cin).zip(bias.iter()).enumerate() {
        // four separate accumulators (not one array) so that they stay in registers
        let mut a0 = [b[0]; P];
        let mut a1 = [b[1]; P];
        let mut a2 = [b[2]; P];
        let mut a3 = [b[3]; P];
        let mut ci0 = 0;
        for &(x, c) in xs {
            let Some(wp) = w.get(ci0..ci0 + c) else {
                return;
            };
            ci0 += c;
            for (cj, wv) in wp.iter().enumerate() {
                let Some(v) = x[cj * hw + p0..].first_chunk::<P>() else {
                    return;
                };
                axpy(&mut a0, wv[0], v);
                axpy(&mut a1, wv[1], v);
                axpy(&mut a2, wv[2], v);
                axpy(&mut a3, wv[3], v);
            }
        }
        for (j, a) in [a0, a1, a2, a3].iter().enumerate() {
            let co = blk * CO + j;
            if co < op.cout
                && let Some(dst) = y[co * hw + p0..].first_chunk_mut::<P>()
            {
                *dst = *a;
            }
        }
    }
}

/// `a += w * x`, lane by lane (a product then a sum, each rounded: no FMA).
#[inline(always)]
fn axpy<const P: usize>(a: &mut [f32; P], w: f32, x: &[f32; P]) {
    for l in 0..P {
        a[l] += w * x[l];
    }
}

impl Op for PointwiseConv2d {
    fn name(&self) -> StaticName {
        "SccnPointwiseConv2d".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!("{} -> {} channels", self.cin, self.cout)])
    }

    op_as_typed_op!();
}

impl EvalOp for PointwiseConv2d {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let data = self.parts.len();
        ensure!(
            inputs.len() == data + usize::from(self.bias_input),
            "pointwise conv: {} inputs for {} parts",
            inputs.len(),
            data
        );
        let bias: Option<Vec<f32>> = if self.bias_input {
            let b = inputs[data].to_plain_array_view::<f32>()?;
            Some(match b.len() {
                1 => vec![b.iter().next().copied().unwrap_or(0.0); self.cout],
                l if l == self.cout => b.iter().copied().collect(),
                l => bail!("pointwise conv: {l} biases for {} channels", self.cout),
            })
        } else {
            None
        };
        let s0 = inputs[0].shape().to_vec();
        ensure!(s0.len() == 4, "pointwise conv: input rank {}", s0.len());
        let (n, h, w) = (s0[0], s0[2], s0[3]);
        let mut views = Vec::with_capacity(inputs.len());
        for (x, &c) in inputs[..data].iter().zip(&self.parts) {
            ensure!(
                x.shape() == [n, c, h, w],
                "pointwise conv: input shape {:?}, expected {:?}",
                x.shape(),
                [n, c, h, w]
            );
            views.push(x.to_plain_array_view::<f32>()?);
        }
        let mut xs: Vec<&[f32]> = Vec::with_capacity(views.len());
        for v in &views {
            xs.push(
                v.as_slice()
                    .ok_or_else(|| format_err!("pointwise conv: input is not contiguous"))?,
            );
        }
        let mut output = Tensor::zero::<f32>(&[n, self.cout, h, w])?;
        let mut view = output.to_plain_array_view_mut::<f32>()?;
        let y = view
            .as_slice_mut()
            .ok_or_else(|| format_err!("pointwise conv: output is not contiguous"))?;
        let ran = match &bias {
            Some(b) => self.run_parts_with_bias(&xs, b, n, h * w, y),
            None => self.run_parts(&xs, n, h * w, y),
        };
        ensure!(ran, "pointwise conv: tensor sizes do not match the shapes");
        drop(view);
        Ok(tvec!(output.into_tvalue()))
    }
}

impl TypedOp for PointwiseConv2d {
    as_op!();

    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        ensure!(
            inputs.len() == self.parts.len() + usize::from(self.bias_input),
            "pointwise conv: {} inputs for {} parts",
            inputs.len(),
            self.parts.len()
        );
        let inputs = &inputs[..self.parts.len()];
        let s = &inputs[0].shape;
        ensure!(s.len() == 4, "pointwise conv: input rank {}", s.len());
        for (f, &c) in inputs.iter().zip(&self.parts) {
            ensure!(
                f.rank() == 4
                    && f.shape[1] == c.to_dim()
                    && f.shape[0] == s[0]
                    && f.shape[2] == s[2]
                    && f.shape[3] == s[3],
                "pointwise conv: input {:?} for a part of {c} channels of {:?}",
                f.shape,
                s
            );
        }
        let shape: TVec<TDim> = tvec![s[0].clone(), self.cout.to_dim(), s[2].clone(), s[3].clone()];
        Ok(tvec!(f32::fact(shape)))
    }
}

/// The op for `conv` when it is a 1x1 convolution this module runs, else `None`.
fn supported(model: &TypedModel, node: &TypedNode, conv: &Conv) -> Option<PointwiseConv2d> {
    let ps = &conv.pool_spec;
    if conv.q_params.is_some()
        || ps.data_format != DataFormat::NCHW
        || conv.kernel_fmt != KernelFormat::OIHW
        || conv.group != 1
        || ps.kernel_shape.as_slice() != [1, 1]
        || node.inputs.len() != 3
    {
        return None;
    }
    if ps
        .strides
        .as_ref()
        .is_some_and(|s| s.iter().any(|&x| x != 1))
    {
        return None;
    }
    match &ps.padding {
        PaddingSpec::Valid => {}
        PaddingSpec::Explicit(b, a) if b.iter().chain(a.iter()).all(|&p| p == 0) => {}
        _ => return None,
    }
    let facts: Vec<_> = node
        .inputs
        .iter()
        .map(|i| model.outlet_fact(*i).ok())
        .collect();
    let input_ok = facts[0].is_some_and(|f| f.datum_type == f32::datum_type() && f.rank() == 4);
    let kernel = facts[1].and_then(|f| f.konst.clone())?;
    let bias_fact = facts[2]?;
    if !input_ok
        || kernel.datum_type() != f32::datum_type()
        || bias_fact.datum_type != f32::datum_type()
    {
        return None;
    }
    let (cin, cout) = (ps.input_channels, ps.output_channels);
    if kernel.shape() != [cout, cin, 1, 1] {
        return None;
    }
    // Where this op measured faster than tract's product (benches/LOG.md, per node, the
    // shipped nets): wide planes and few output channels, where tract's packing of the input is
    // most of its time (0.50-0.73x of tract's time on the 19,200- and 4,800-pixel convs of the
    // segmentation net and the colour-code head). With fewer pixels or more output channels
    // tract's FMA kernels win (up to 1.5x on the colour-code net's 64-1,024-pixel levels), and
    // this op keeps one summation order without FMA, so it leaves those to tract.
    let hw = facts[0].and_then(|f| {
        f.shape
            .as_concrete()
            .map(|s| s.iter().skip(2).product::<usize>())
    })?;
    if hw < MIN_PIXELS || cout > MAX_OUT_CHANNELS {
        return None;
    }
    let kv = kernel.to_plain_array_view::<f32>().ok()?;
    let w = kv.as_slice()?;
    let Some(bias) = bias_fact.konst.clone() else {
        // a bias computed in the graph (constant only after declutter folds it): a run-time input
        let len = bias_fact
            .shape
            .iter()
            .try_fold(1usize, |a, d| Some(a * d.to_usize().ok()?))?;
        if len != 1 && len != cout {
            return None;
        }
        let mut op = PointwiseConv2d::new(cin, cout, w, &vec![0.0; cout])?;
        op.bias_input = true;
        return Some(op);
    };
    let bv = bias.to_plain_array_view::<f32>().ok()?;
    let b: Vec<f32> = match bv.len() {
        1 => vec![bv.iter().next().copied()?; cout],
        l if l == cout => bv.iter().copied().collect(),
        _ => return None,
    };
    PointwiseConv2d::new(cin, cout, w, &b)
}

/// The data inputs of a 1x1 convolution whose input is `outlet`: the inputs of a channel
/// concatenation (rank-4 f32 tensors, at most 8) when `outlet` is one, with their channel counts;
/// else `outlet` itself with `cin` channels.
fn data_parts(model: &TypedModel, outlet: OutletId, cin: usize) -> Vec<(OutletId, usize)> {
    let node = model.node(outlet.node);
    if let Some(cat) = node.op_as::<TypedConcat>()
        && cat.axis == 1
        && (2..=MAX_PARTS).contains(&node.inputs.len())
    {
        let parts: Option<Vec<(OutletId, usize)>> = node
            .inputs
            .iter()
            .map(|&i| {
                let f = model.outlet_fact(i).ok()?;
                let c = f.shape.get(1)?.to_usize().ok()?;
                (f.datum_type == f32::datum_type() && f.rank() == 4 && c > 0).then_some((i, c))
            })
            .collect();
        if let Some(parts) = parts
            && parts.iter().map(|p| p.1).sum::<usize>() == cin
        {
            return parts;
        }
    }
    vec![(outlet, cin)]
}

/// Replaces every supported 1x1 convolution of a typed model (before declutter) by
/// [`PointwiseConv2d`]: the node drops its constant kernel input (and its bias input when that
/// is a constant), and a convolution of
/// a channel concatenation reads the concatenated tensors directly (tract would otherwise split
/// it into one product per part; a materialised concat of full-resolution planes measured
/// slower than either). A net with quantize / dequantize nodes (int8 QDQ) is left as it is.
/// Returns how many were replaced.
pub fn replace_pointwise_convs(model: &mut TypedModel) -> TractResult<usize> {
    // int8 (QDQ) nets keep tract's path: declutter folds their quantize / dequantize pairs
    // around the convolutions into integer products, which this f32 op would prevent.
    let quantized = model.nodes().iter().any(|n| {
        let name = n.op().name();
        name.starts_with("QuantizeLinear") || name.starts_with("DequantizeLinear")
    });
    if quantized {
        return Ok(0);
    }
    let mut replaced = 0;
    for id in 0..model.nodes().len() {
        let op = {
            let node = model.node(id);
            let Some(conv) = node.op_as::<Conv>() else {
                continue;
            };
            supported(model, node, conv)
        };
        let Some(op) = op else {
            continue;
        };
        let before = model.node_output_facts(id)?[0].shape.clone();
        let parts = data_parts(model, model.node(id).inputs[0], op.cin);
        let Some(op) = op.with_parts(parts.iter().map(|p| p.1).collect()) else {
            continue;
        };
        let bias_wire = model.node(id).inputs[2];
        let mut wires: Vec<OutletId> = parts.iter().map(|p| p.0).collect();
        if op.bias_input {
            wires.push(bias_wire);
        }
        let facts: Vec<TypedFact> = wires
            .iter()
            .map(|w| model.outlet_fact(*w).cloned())
            .collect::<TractResult<_>>()?;
        let refs: Vec<&TypedFact> = facts.iter().collect();
        let after = op.output_facts(&refs)?;
        ensure!(
            after[0].shape == before,
            "pointwise conv {}: shape {:?} where tract has {:?}",
            model.node(id).name,
            after[0].shape,
            before
        );
        // Unlink every input (the kernel and bias consts, and a bypassed concat, become dead
        // and are pruned), then wire the data parts.
        for slot in (0..model.node(id).inputs.len()).rev() {
            let src = model.node(id).inputs[slot];
            model.node_mut(src.node).outputs[src.slot]
                .successors
                .retain(|s| !(s.node == id && s.slot == slot));
            model.node_mut(id).inputs.remove(slot);
        }
        for (slot, outlet) in wires.iter().enumerate() {
            model.add_edge(*outlet, InletId::new(id, slot))?;
        }
        model.node_mut(id).op = Box::new(op);
        replaced += 1;
    }
    Ok(replaced)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::{same_bits, values};

    fn naive(
        cin: usize,
        cout: usize,
        w: &[f32],
        b: &[f32],
        x: &[f32],
        images: usize,
        hw: usize,
    ) -> Vec<f32> {
        let mut y = vec![0.0f32; images * cout * hw];
        for n in 0..images {
            for co in 0..cout {
                for p in 0..hw {
                    let mut s = b[co];
                    for ci in 0..cin {
                        s += w[co * cin + ci] * x[(n * cin + ci) * hw + p];
                    }
                    y[(n * cout + co) * hw + p] = s;
                }
            }
        }
        y
    }

    #[test]
    fn same_bits_as_the_naive_sum() {
        // channel counts around the 4-channel blocks, pixel counts around the 16- and 4-pixel
        // blocks (and the shipped nets' 16, 80, 300, 4800, 19200-pixel planes' remainders)
        for &(cin, cout) in &[(1, 1), (3, 5), (4, 4), (13, 7), (16, 32), (48, 9), (97, 3)] {
            for &hw in &[1usize, 3, 4, 15, 16, 17, 21, 64, 80, 301] {
                for images in [1usize, 2] {
                    let w = values(cin * cout, (cin * 31 + cout) as u32);
                    let b = values(cout, cout as u32 + 7);
                    let x = values(images * cin * hw, hw as u32 + 3);
                    let op = PointwiseConv2d::new(cin, cout, &w, &b).unwrap();
                    let mut y = vec![f32::NAN; images * cout * hw];
                    assert!(op.run(&x, images, hw, &mut y));
                    let want = naive(cin, cout, &w, &b, &x, images, hw);
                    let same = same_bits(&y, &want);
                    assert!(same, "cin {cin} cout {cout} hw {hw} images {images}");
                }
            }
        }
    }

    #[test]
    fn concatenated_parts_give_the_bits_of_the_concatenation() {
        let (cin, cout, hw) = (21, 6, 37);
        let w = values(cin * cout, 5);
        let b = values(cout, 6);
        let op = PointwiseConv2d::new(cin, cout, &w, &b).unwrap();
        for images in [1usize, 2] {
            let x = values(images * cin * hw, 9);
            let mut whole = vec![0.0f32; images * cout * hw];
            assert!(op.run(&x, images, hw, &mut whole));
            // the same channels split 5 + 16 across two tensors, per image
            let (c0, c1) = (5, 16);
            let mut a = Vec::new();
            let mut bb = Vec::new();
            for n in 0..images {
                a.extend_from_slice(&x[n * cin * hw..(n * cin + c0) * hw]);
                bb.extend_from_slice(&x[(n * cin + c0) * hw..(n + 1) * cin * hw]);
            }
            let split = op.clone().with_parts(vec![c0, c1]).unwrap();
            let mut y = vec![f32::NAN; images * cout * hw];
            assert!(split.run_parts(&[&a, &bb], images, hw, &mut y));
            assert!(
                y.iter()
                    .zip(&whole)
                    .all(|(p, q)| p.to_bits() == q.to_bits())
            );
            // a whole-input run of a split op, and parts that do not sum up, are refused
            assert!(!split.run(&x, images, hw, &mut y));
        }
        assert!(op.clone().with_parts(vec![5, 15]).is_none());
        assert!(op.clone().with_parts(vec![21, 0]).is_none());
        assert!(
            op.clone()
                .with_parts(vec![2, 2, 2, 2, 2, 2, 2, 2, 5])
                .is_none()
        );
        assert!(
            op.clone()
                .with_parts(vec![2, 2, 2, 2, 2, 2, 2, 7])
                .is_some()
        );
    }

    #[test]
    fn wrong_sizes_are_refused() {
        assert!(PointwiseConv2d::new(0, 3, &[], &[0.0; 3]).is_none());
        assert!(PointwiseConv2d::new(2, 3, &[0.0; 5], &[0.0; 3]).is_none());
        assert!(PointwiseConv2d::new(2, 3, &[0.0; 6], &[0.0; 2]).is_none());
        let op = PointwiseConv2d::new(2, 3, &[0.5; 6], &[0.0; 3]).unwrap();
        let mut y = vec![0.0; 3 * 4];
        assert!(!op.run(&[0.0; 7], 1, 4, &mut y));
        assert!(op.run(&[1.0; 8], 1, 4, &mut y));
        assert!(y.iter().all(|&v| v == 1.0));
    }
}
