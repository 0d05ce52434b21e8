//! An f32 -> int8 QuantizeLinear op for tract, in place of tract's `QuantizeLinearI8` in the
//! int8 (QDQ) nets.
//!
//! Why: in the shipped int8 nets tract keeps a QuantizeLinear after every activation and runs
//! it element by element through a rounding function with branches: 22 nodes took 59 % of the
//! int8 segmentation net's time (11.8 of 20.2 ms, `tract_profile`), the reason tract ran the
//! int8 files 2.4-2.5x slower than ONNX Runtime.
//!
//! How: the same arithmetic without branches, so that it vectorises: `x * scale` (tract stores
//! the reciprocal of the ONNX scale and multiplies), clamped to -128..=127 (NaN to 0, as
//! tract's saturating cast gives), rounded half to even by adding 1.5 x 2^23 and reading the
//! integer from the low bits of the sum. The result is the same byte as tract's op for every
//! f32 input (tested on edge cases, ties and random values, and on the shipped nets' outputs).
//! Only symmetric quantisation (zero point 0, what the training exports) is taken; anything
//! else keeps tract's op.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::element_wise::ElementWiseOp;
use tract_onnx::tract_core::ops::quant::QuantizeLinearI8;

/// 1.5 x 2^23: adding it to |v| <= 2^22 rounds v to an integer (ties to even) in the low bits.
const ROUNDER: f32 = 12_582_912.0;

/// QuantizeLinear to int8 with zero point 0: `clamp(round_ties_even(x * scale), -128, 127)`.
#[derive(Debug, Clone, PartialEq)]
pub struct QuantizeI8 {
    /// Multiplier (the reciprocal of ONNX's `y_scale`, as tract stores it).
    pub scale: f32,
}

impl Eq for QuantizeI8 {}

impl QuantizeI8 {
    /// Quantises `xs` into `ys` (same length; extra elements of the longer are left alone).
    pub fn run(&self, xs: &[f32], ys: &mut [i8]) {
        let s = self.scale;
        for (y, &x) in ys.iter_mut().zip(xs) {
            let v = x * s;
            // NaN -> 0 (tract's saturating cast); clamping before rounding gives the same
            // integer as rounding and then saturating (both are monotonic).
            let v = if v.is_nan() {
                0.0
            } else {
                v.clamp(-128.0, 127.0)
            };
            let k = (v + ROUNDER).to_bits() as i32 - ROUNDER.to_bits() as i32;
            *y = k as i8;
        }
    }
}

impl Op for QuantizeI8 {
    fn name(&self) -> StaticName {
        "SccnQuantizeLinearI8".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!("x {} (zero point 0)", self.scale)])
    }

    op_as_typed_op!();
}

impl EvalOp for QuantizeI8 {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        ensure!(inputs.len() == 1, "quantize: {} inputs", inputs.len());
        let x = inputs[0].to_plain_array_view::<f32>()?;
        let xs = x
            .as_slice()
            .ok_or_else(|| format_err!("quantize: input is not contiguous"))?;
        let mut out = Tensor::zero::<i8>(inputs[0].shape())?;
        let mut view = out.to_plain_array_view_mut::<i8>()?;
        let ys = view
            .as_slice_mut()
            .ok_or_else(|| format_err!("quantize: output is not contiguous"))?;
        ensure!(ys.len() == xs.len(), "quantize: output size");
        self.run(xs, ys);
        drop(view);
        Ok(tvec!(out.into_tvalue()))
    }
}

impl TypedOp for QuantizeI8 {
    as_op!();

    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        ensure!(inputs.len() == 1, "quantize: {} inputs", inputs.len());
        ensure!(
            inputs[0].datum_type == f32::datum_type(),
            "quantize: input of type {:?}",
            inputs[0].datum_type
        );
        Ok(tvec!(i8::fact(inputs[0].shape.clone())))
    }
}

/// Swaps [`QuantizeI8`] in for tract's f32 -> int8 QuantizeLinear nodes with zero point 0 of an
/// optimised model; returns how many. The output facts must stay the same (checked).
pub fn replace_quantize_ops(model: &mut TypedModel) -> TractResult<usize> {
    let mut replaced = 0;
    for id in 0..model.nodes().len() {
        let op = {
            let node = model.node(id);
            let Some(ew) = node.op_as::<ElementWiseOp>() else {
                continue;
            };
            let Some(q) = ew.0.downcast_ref::<QuantizeLinearI8>() else {
                continue;
            };
            if q.zero_point != 0 || node.inputs.len() != 1 {
                continue;
            }
            if model.outlet_fact(node.inputs[0])?.datum_type != f32::datum_type() {
                continue;
            }
            QuantizeI8 { scale: q.scale }
        };
        let before = model.node_output_facts(id)?[0].clone();
        let facts: TVec<TypedFact> = model.node_input_facts(id)?.into_iter().cloned().collect();
        let refs: TVec<&TypedFact> = facts.iter().collect();
        let after = op.output_facts(&refs)?;
        if after[0].datum_type != before.datum_type || after[0].shape != before.shape {
            continue;
        }
        model.node_mut(id).op = Box::new(op);
        replaced += 1;
    }
    Ok(replaced)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tract_onnx::tract_core::ops::quant::quantize_linear_f32_i8;

    fn check(scale: f32, xs: &[f32]) {
        let mut ys = vec![0i8; xs.len()];
        QuantizeI8 { scale }.run(xs, &mut ys);
        for (&x, &y) in xs.iter().zip(&ys) {
            assert_eq!(
                y,
                quantize_linear_f32_i8(x, scale, 0),
                "x {x} scale {scale}"
            );
        }
    }

    #[test]
    fn same_bytes_as_tracts_quantize_on_edge_cases_and_ties() {
        let mut xs = vec![
            0.0,
            -0.0,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            1e-30,
            -1e-30,
        ];
        // Every half step from -130 to 130 (ties round to even), and their neighbours.
        for k in -260..=260 {
            let t = k as f32 * 0.5;
            xs.extend([
                t,
                f32::from_bits(t.to_bits() + 1),
                f32::from_bits(t.to_bits().wrapping_sub(1)),
            ]);
        }
        for scale in [
            1.0f32,
            0.5,
            0.070_897_03,
            0.220_737_28,
            14.104_963,
            1e-3,
            1e3,
        ] {
            check(scale, &xs);
        }
    }

    #[test]
    fn same_bytes_as_tracts_quantize_on_random_values() {
        // A fixed LCG over all bit patterns, and over the activations' usual range.
        let mut state = 0x1234_5678_9abc_def0_u64;
        let mut next = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 32) as u32
        };
        let bits: Vec<f32> = (0..20_000).map(|_| f32::from_bits(next())).collect();
        let range: Vec<f32> = (0..20_000)
            .map(|_| (next() as f32 / u32::MAX as f32 - 0.5) * 80.0)
            .collect();
        for scale in [0.1f32, 3.7, 0.45] {
            check(scale, &bits);
            check(scale, &range);
        }
    }
}
