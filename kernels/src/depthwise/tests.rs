//! The op against a naive sum, bit for bit, on every path; shapes and errors.

use super::*;
use crate::test_util::same_bits;

/// Naive reference: every output element as bias + taps in row-major order, padding as zero.
fn reference(op: &DepthwiseConv2d, x: &[f32], h: usize, w: usize, k: &[f32], b: f32) -> Vec<f32> {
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
            ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8) as f32 / 16_777_216.0
                - 0.5
        })
        .collect()
}

#[test]
fn plane_matches_the_naive_sum_bit_for_bit() {
    // one scratch for every geometry: a change of geometry must re-zero it
    let mut scratch = PlaneScratch::default();
    for (kernel, stride, pad) in [
        ([3, 3], [1, 1], [1, 1, 1, 1]),
        ([5, 5], [1, 1], [2, 2, 2, 2]),
        ([5, 5], [2, 2], [2, 2, 2, 2]),
        ([5, 5], [2, 2], [2, 2, 1, 1]),
        ([3, 3], [2, 2], [1, 1, 1, 1]),
        ([5, 5], [2, 2], [1, 3, 2, 0]),
        ([4, 4], [3, 3], [1, 2, 0, 1]),
        ([3, 3], [2, 1], [0, 1, 2, 0]),
        ([1, 1], [1, 1], [0, 0, 0, 0]),
        ([3, 5], [1, 3], [0, 0, 0, 0]),
    ] {
        let op = DepthwiseConv2d {
            kernel,
            stride,
            pad,
        };
        for (h, w) in [
            (8, 8),
            (7, 13),
            (16, 5),
            (5, 5),
            (9, 37),
            (20, 64),
            (16, 16),
            (6, 121),
            (11, 200),
        ] {
            let k = data(kernel[0] * kernel[1], 7);
            let Some([ho, wo]) = op.output_hw(h, w) else {
                continue;
            };
            // two planes in a row through the same scratch (the second reuses its zeros)
            for seed in [1, 2] {
                let x = data(h * w, seed);
                let mut out = vec![f32::NAN; ho * wo];
                op.run_plane(&x, h, w, &k, 0.25, &mut out, &mut scratch);
                let want = reference(&op, &x, h, w, &k, 0.25);
                let same = same_bits(&out, &want);
                assert!(same, "{op:?} {h}x{w} seed {seed}");
            }
        }
    }
}

#[test]
fn many_planes_use_their_channel_taps() {
    let op = DepthwiseConv2d {
        kernel: [5, 5],
        stride: [2, 2],
        pad: [2, 2, 2, 2],
    };
    let (h, w, c, n) = (9, 12, 3, 2);
    let [ho, wo] = op.output_hw(h, w).unwrap();
    let x = data(n * c * h * w, 5);
    let k = data(c * 25, 6);
    let b = [0.5f32, -0.25, 1.0];
    let mut out = vec![f32::NAN; n * c * ho * wo];
    op.run_planes(&x, h, w, c, &k, &b, &mut out, &mut PlaneScratch::default());
    for p in 0..n * c {
        let ch = p % c;
        let want = reference(
            &op,
            &x[p * h * w..(p + 1) * h * w],
            h,
            w,
            &k[ch * 25..(ch + 1) * 25],
            b[ch],
        );
        let got = &out[p * ho * wo..(p + 1) * ho * wo];
        assert!(same_bits(got, &want), "plane {p}");
    }
}

#[test]
fn narrow_planes_go_eight_channels_at_a_time_with_the_same_bits() {
    // 11 channels = one full block of 8 and a tail of 3; two images; one shared scratch
    let mut scratch = PlaneScratch::default();
    for (kernel, stride, pad, h, w) in [
        ([3, 3], [1, 1], [1, 1, 1, 1], 8, 8),
        ([5, 5], [2, 2], [2, 2, 2, 2], 16, 16),
        ([5, 5], [2, 2], [1, 3, 2, 0], 7, 13),
        ([3, 5], [2, 1], [0, 2, 1, 1], 6, 9),
        ([3, 3], [1, 1], [1, 1, 1, 1], 8, 8),
        // the compile-time kernels with row tails (widths not a multiple of 4)
        ([5, 5], [1, 1], [2, 2, 2, 2], 9, 11),
        ([3, 3], [2, 2], [1, 1, 1, 1], 10, 23),
        ([3, 3], [1, 1], [1, 1, 1, 1], 5, 30),
        ([3, 3], [1, 1], [0, 0, 0, 0], 4, 7),
    ] {
        let op = DepthwiseConv2d {
            kernel,
            stride,
            pad,
        };
        let (c, n) = (11, 2);
        let taps = kernel[0] * kernel[1];
        let [ho, wo] = op.output_hw(h, w).unwrap();
        assert!(wo < 32);
        let x = data(n * c * h * w, 8);
        let k = data(c * taps, 9);
        let b: Vec<f32> = (0..c).map(|i| i as f32 * 0.125 - 0.5).collect();
        let mut out = vec![f32::NAN; n * c * ho * wo];
        op.run_planes(&x, h, w, c, &k, &b, &mut out, &mut scratch);
        for p in 0..n * c {
            let ch = p % c;
            let want = reference(
                &op,
                &x[p * h * w..(p + 1) * h * w],
                h,
                w,
                &k[ch * taps..(ch + 1) * taps],
                b[ch],
            );
            let got = &out[p * ho * wo..(p + 1) * ho * wo];
            assert!(same_bits(got, &want), "{op:?} plane {p}");
        }
    }
}

#[test]
fn has_fixed_rows_lists_the_compile_time_kernels() {
    for kh in 1..=13 {
        for kw in 1..=6 {
            for sx in 1..=3 {
                if kh * kw > MAX_TAPS {
                    continue;
                }
                let g = Geometry {
                    kernel: [kh, kw],
                    stride: [1, sx],
                    pad_top_left: [0, 0],
                    pwq: 1,
                    plane: 1,
                    ho: 1,
                    wo: 1,
                    offs: [0; MAX_TAPS],
                };
                let (phases, k, mut out) = ([0.0f32; 4], [0.0f32; MAX_TAPS], [0.0f32; 1]);
                let ran = rows_fixed_any(&g, &phases, &k, 0.0, &mut out);
                assert_eq!(ran, has_fixed_rows([kh, kw], sx), "{kh}x{kw} stride {sx}");
            }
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

#[test]
fn batchless_chw_input_gives_the_nchw_result_without_the_batch_axis() {
    let op = DepthwiseConv2d {
        kernel: [5, 5],
        stride: [2, 2],
        pad: [1, 1, 2, 2],
    };
    let (c, h, w) = (3, 9, 12);
    let x = data(c * h * w, 5);
    let k = Tensor::from_shape(&[c, 1, 5, 5], &data(c * 25, 6)).unwrap();
    let b = Tensor::from_shape(&[c], &data(c, 7)).unwrap();
    let run = |shape: &[usize]| {
        let input = Tensor::from_shape(shape, &x).unwrap();
        let facts = op
            .output_facts(&[&f32::fact(
                shape.iter().map(|&d| d.to_dim()).collect::<TVec<_>>(),
            )])
            .unwrap();
        let r = EvalOp::eval(
            &op,
            &EvalContext::out_of_plan(),
            tvec!(
                input.into_tvalue(),
                k.clone().into_tvalue(),
                b.clone().into_tvalue()
            ),
        )
        .unwrap();
        let got = r[0]
            .to_plain_array_view::<f32>()
            .unwrap()
            .iter()
            .copied()
            .collect::<Vec<_>>();
        (
            facts[0].shape.as_concrete().map(|s| s.to_vec()),
            r[0].shape().to_vec(),
            got,
        )
    };
    let (f4, s4, nchw) = run(&[1, c, h, w]);
    let (f3, s3, chw) = run(&[c, h, w]);
    assert_eq!(s4, [1, c, 4, 6]);
    assert_eq!(s3, [c, 4, 6]);
    assert_eq!(f4.as_deref(), Some(&s4[..]));
    assert_eq!(f3.as_deref(), Some(&s3[..]));
    assert!(same_bits(&nchw, &chw));
    let one = reference(
        &op,
        &x[..h * w],
        h,
        w,
        &data(c * 25, 6)[..25],
        data(c, 7)[0],
    );
    assert!(same_bits(&one, &chw[..one.len()]));
}
