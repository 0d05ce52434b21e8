//! The plane-at-a-time path: output rows in register blocks over zero-padded phase planes, with
//! the shipped nets' 3x3 and 5x5 kernels fixed at compile time.

use super::*;

avx2_dispatch! {
    /// The plane-at-a-time path (scatter and rows), dispatched once per call: 8-wide f32 under
    /// AVX2, the same bits as the baseline build.
    pub(super) fn planes_dispatch, planes_avx2 => planes_body(
        g: &Geometry,
        input: &[f32],
        h: usize,
        w: usize,
        channels: usize,
        planes: usize,
        phases: &mut [f32],
        k: &[f32],
        bias: &[f32],
        out: &mut [f32],
    )
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn planes_body(
    g: &Geometry,
    input: &[f32],
    h: usize,
    w: usize,
    channels: usize,
    planes: usize,
    phases: &mut [f32],
    k: &[f32],
    bias: &[f32],
    out: &mut [f32],
) {
    let taps = g.kernel[0] * g.kernel[1];
    let (isz, osz) = (h * w, g.ho * g.wo);
    for p in 0..planes {
        let c = p % channels;
        scatter(g, &input[p * isz..(p + 1) * isz], h, w, phases);
        rows_body(
            g,
            phases,
            &k[c * taps..(c + 1) * taps],
            bias[c],
            &mut out[p * osz..(p + 1) * osz],
        );
    }
}

avx2_dispatch! {
    pub(super) fn dense_dispatch, dense_avx2 => dense_body(
        g: &Geometry,
        input: &[f32],
        h: usize,
        w: usize,
        cin: usize,
        cstride: usize,
        phases: &mut [f32],
        k: &[f32],
        bias: &[f32],
        out: &mut [f32],
    )
}

/// [`DepthwiseConv2d::run_dense`]: every input channel scattered into its phase planes, then
/// each output plane as one sum over the virtual kernel.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn dense_body(
    g: &Geometry,
    input: &[f32],
    h: usize,
    w: usize,
    cin: usize,
    cstride: usize,
    phases: &mut [f32],
    k: &[f32],
    bias: &[f32],
    out: &mut [f32],
) {
    let isz = h * w;
    for (c, dst) in phases.chunks_exact_mut(cstride).take(cin).enumerate() {
        scatter(g, &input[c * isz..(c + 1) * isz], h, w, dst);
    }
    let t = g.kernel[0] * g.kernel[1];
    let osz = g.ho * g.wo;
    for (o, &b) in bias.iter().enumerate() {
        rows_body(
            g,
            phases,
            &k[o * t..(o + 1) * t],
            b,
            &mut out[o * osz..(o + 1) * osz],
        );
    }
}

/// Output rows: blocks of 64, 32, 16, then 8 outputs accumulate in registers over the taps (then single
/// outputs); every output sums the bias and then the taps in row-major order (padding taps as
/// zeros), whatever the block or vector width, so results are bit-identical on every CPU.
#[inline(always)]
pub(super) fn rows_body(g: &Geometry, phases: &[f32], k: &[f32], bias: f32, out: &mut [f32]) {
    // The shipped nets' kernels, 3x3 and 5x5, with the tap count known at compile time: the
    // generic loop kept the weight address and the tap offsets on the stack and recomputed them
    // at every tap (a dozen scalar instructions beside four to eight vector products). Same
    // summation order, so the same bits.
    if !rows_fixed_any(g, phases, k, bias, out) {
        rows_generic(g, phases, k, bias, out);
    }
}

/// The compile-time kernels of [`rows_body`]: false (nothing written) where none fits.
#[inline(always)]
pub(super) fn rows_fixed_any(
    g: &Geometry,
    phases: &[f32],
    k: &[f32],
    bias: f32,
    out: &mut [f32],
) -> bool {
    match (g.kernel, g.stride[1]) {
        ([3, 3], 1) => rows_fixed::<9, 3, 1>(g, phases, k, bias, out),
        ([3, 3], 2) => rows_fixed::<9, 3, 2>(g, phases, k, bias, out),
        ([5, 5], 1) => rows_fixed::<25, 5, 1>(g, phases, k, bias, out),
        ([5, 5], 2) => rows_fixed::<25, 5, 2>(g, phases, k, bias, out),
        // dense convolutions of 2, 3 and 4 input channels (`run_dense`)
        ([6, 3], 1) => rows_fixed::<18, 3, 1>(g, phases, k, bias, out),
        ([9, 3], 1) => rows_fixed::<27, 3, 1>(g, phases, k, bias, out),
        ([12, 3], 1) => rows_fixed::<36, 3, 1>(g, phases, k, bias, out),
        ([12, 3], 2) => rows_fixed::<36, 3, 2>(g, phases, k, bias, out),
        _ => false,
    }
}

/// Whether [`rows_body`] has a compile-time kernel for a (virtual, see `run_dense`) kernel of
/// this size at this column stride: the arms of `rows_fixed_any` (a test checks that they
/// agree).
pub(crate) fn has_fixed_rows(kernel: [usize; 2], sx: usize) -> bool {
    matches!(
        (kernel, sx),
        ([3, 3] | [5, 5] | [12, 3], 1 | 2) | ([6, 3] | [9, 3], 1)
    )
}

/// [`rows_body`] for kernels of `T` taps, `KW` wide, at column stride `SX`: returns false
/// (having written nothing) when the geometry does not fit the slices, for the generic loop to
/// handle.
#[inline(always)]
pub(super) fn rows_fixed<const T: usize, const KW: usize, const SX: usize>(
    g: &Geometry,
    phases: &[f32],
    k: &[f32],
    bias: f32,
    out: &mut [f32],
) -> bool {
    let (pwq, wo, ho) = (g.pwq, g.wo, g.ho);
    let (Some(offs), Some(k)) = (g.offs.first_chunk::<T>(), k.first_chunk::<T>()) else {
        return false;
    };
    if g.kernel[1] != KW || g.stride[1] != SX || !T.is_multiple_of(KW) {
        return false;
    }
    let reach = offs.iter().copied().max().unwrap_or(0);
    // every read of the last output row stays inside `phases`
    if ho == 0 || wo == 0 || (ho - 1) * pwq + wo + reach > phases.len() || out.len() < ho * wo {
        return false;
    }
    // Rows narrower than 64 outputs go two at a time: one block of 32 has four accumulator
    // chains, too few to hide the add latency at every tap; two rows' blocks give eight. Not at
    // column stride 2, where each kernel row reads two phase rows: there two rows at a time were
    // 1.8x slower (96 x 64 x 64 5x5/2: 332-377 against 183-188 us, depthwise_min).
    let mut first = 0;
    if wo < 64 && SX == 1 {
        while first + 2 <= ho {
            let win = &phases[first * pwq..(first + 1) * pwq + wo + reach];
            let (r0, r1) = out[first * wo..(first + 2) * wo].split_at_mut(wo);
            let mut ox = 0;
            // Spelled out: the same three calls through a macro (slicing the outputs first)
            // compiled to a slower loop (192 x 32 x 32 3x3: 220 against 133 us, depthwise_min).
            if ox + 32 <= wo {
                block2_fixed::<32, T, KW, SX>(
                    win,
                    pwq,
                    offs,
                    k,
                    bias,
                    ox,
                    &mut r0[ox..ox + 32],
                    &mut r1[ox..ox + 32],
                );
                ox += 32;
            }
            if ox + 16 <= wo {
                block2_fixed::<16, T, KW, SX>(
                    win,
                    pwq,
                    offs,
                    k,
                    bias,
                    ox,
                    &mut r0[ox..ox + 16],
                    &mut r1[ox..ox + 16],
                );
                ox += 16;
            }
            if ox + 8 <= wo {
                block2_fixed::<8, T, KW, SX>(
                    win,
                    pwq,
                    offs,
                    k,
                    bias,
                    ox,
                    &mut r0[ox..ox + 8],
                    &mut r1[ox..ox + 8],
                );
                ox += 8;
            }
            for (r, row) in [r0, r1].into_iter().enumerate() {
                for (j, o) in row.iter_mut().enumerate().skip(ox) {
                    let mut acc = bias;
                    for (&off, &wt) in offs.iter().zip(k) {
                        acc += wt * win[r * pwq + off + j];
                    }
                    *o = acc;
                }
            }
            first += 2;
        }
    }
    for (oy, row) in out.chunks_exact_mut(wo).take(ho).enumerate().skip(first) {
        // the phase memory this output row reads: taps at offs[t] + x, x < wo
        let win = &phases[oy * pwq..oy * pwq + wo + reach];
        let mut ox = 0;
        while ox + 64 <= wo {
            block_fixed::<64, T, KW, SX>(win, offs, k, bias, ox, &mut row[ox..ox + 64]);
            ox += 64;
        }
        if ox + 32 <= wo {
            block_fixed::<32, T, KW, SX>(win, offs, k, bias, ox, &mut row[ox..ox + 32]);
            ox += 32;
        }
        if ox + 16 <= wo {
            block_fixed::<16, T, KW, SX>(win, offs, k, bias, ox, &mut row[ox..ox + 16]);
            ox += 16;
        }
        if ox + 8 <= wo {
            block_fixed::<8, T, KW, SX>(win, offs, k, bias, ox, &mut row[ox..ox + 8]);
            ox += 8;
        }
        for (j, o) in row.iter_mut().enumerate().skip(ox) {
            let mut acc = bias;
            for (&off, &wt) in offs.iter().zip(k) {
                acc += wt * win[off + j];
            }
            *o = acc;
        }
    }
    true
}

/// The phase rows that kernel row `ky` reads for `B` outputs from `i0`: tap `kx` reads row
/// `kx % SX` at `kx / SX`. Each slice is checked once, so the taps are loads at constant offsets
/// from one base (indexing every tap through its offset into the window, each with its own
/// bounds check, kept an address register per tap and took up to 1.8x the time on the 32- and
/// 40-wide 3x3 convs, benches/LOG.md).
#[inline(always)]
pub(super) fn kernel_row<'a, const B: usize, const T: usize, const KW: usize, const SX: usize>(
    win: &'a [f32],
    offs: &[usize; T],
    ky: usize,
    i0: usize,
) -> Option<[&'a [f32]; SX]> {
    let mut rows: [&[f32]; SX] = [&[]; SX];
    for (qx, row) in rows.iter_mut().enumerate().take(KW) {
        let start = offs.get(ky * KW + qx)? + i0;
        *row = win.get(start..start + B + (KW - 1 - qx) / SX)?;
    }
    Some(rows)
}

/// `B` consecutive outputs of one row from its phase window `win`, starting at output `i0`.
#[inline(always)]
pub(super) fn block_fixed<const B: usize, const T: usize, const KW: usize, const SX: usize>(
    win: &[f32],
    offs: &[usize; T],
    k: &[f32; T],
    bias: f32,
    i0: usize,
    out: &mut [f32],
) {
    let mut acc = [bias; B];
    for ky in 0..T / KW {
        let Some(rows) = kernel_row::<B, T, KW, SX>(win, offs, ky, i0) else {
            return;
        };
        for kx in 0..KW {
            let Some(src) = rows[kx % SX]
                .get(kx / SX..)
                .and_then(|s| s.first_chunk::<B>())
            else {
                return;
            };
            let wt = k[ky * KW + kx];
            for j in 0..B {
                acc[j] += wt * src[j];
            }
        }
    }
    out.copy_from_slice(&acc);
}

/// [`block_fixed`] for two output rows at once (`pitch` apart in `win`, the phase row length):
/// their accumulators are independent, so each tap has twice the chains.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn block2_fixed<const B: usize, const T: usize, const KW: usize, const SX: usize>(
    win: &[f32],
    pitch: usize,
    offs: &[usize; T],
    k: &[f32; T],
    bias: f32,
    i0: usize,
    out0: &mut [f32],
    out1: &mut [f32],
) {
    let mut a0 = [bias; B];
    let mut a1 = [bias; B];
    for ky in 0..T / KW {
        let (Some(r0), Some(r1)) = (
            kernel_row::<B, T, KW, SX>(win, offs, ky, i0),
            kernel_row::<B, T, KW, SX>(win, offs, ky, i0 + pitch),
        ) else {
            return;
        };
        for kx in 0..KW {
            let (Some(s0), Some(s1)) = (
                r0[kx % SX]
                    .get(kx / SX..)
                    .and_then(|s| s.first_chunk::<B>()),
                r1[kx % SX]
                    .get(kx / SX..)
                    .and_then(|s| s.first_chunk::<B>()),
            ) else {
                return;
            };
            let wt = k[ky * KW + kx];
            for j in 0..B {
                a0[j] += wt * s0[j];
                a1[j] += wt * s1[j];
            }
        }
    }
    out0.copy_from_slice(&a0);
    out1.copy_from_slice(&a1);
}

/// [`rows_body`] for any kernel.
#[inline(always)]
pub(super) fn rows_generic(g: &Geometry, phases: &[f32], k: &[f32], bias: f32, out: &mut [f32]) {
    let [kh, kw] = g.kernel;
    let (pwq, wo) = (g.pwq, g.wo);
    let taps = kh * kw;
    let (offs, k) = (&g.offs[..taps], &k[..taps]);
    for (oy, row) in out.chunks_exact_mut(wo).take(g.ho).enumerate() {
        let base = oy * pwq;
        let mut ox = 0;
        // the widest blocks first: more independent accumulator chains per tap
        while ox + 64 <= wo {
            block::<64>(phases, offs, k, bias, base + ox, &mut row[ox..ox + 64]);
            ox += 64;
        }
        if ox + 32 <= wo {
            block::<32>(phases, offs, k, bias, base + ox, &mut row[ox..ox + 32]);
            ox += 32;
        }
        if ox + 16 <= wo {
            block::<16>(phases, offs, k, bias, base + ox, &mut row[ox..ox + 16]);
            ox += 16;
        }
        if ox + 8 <= wo {
            block::<8>(phases, offs, k, bias, base + ox, &mut row[ox..ox + 8]);
            ox += 8;
        }
        for (j, o) in row.iter_mut().enumerate().skip(ox) {
            let mut acc = bias;
            for (&off, &wt) in offs.iter().zip(k) {
                acc += wt * phases[off + base + j];
            }
            *o = acc;
        }
    }
}

/// `B` consecutive outputs of one row, starting at index `i0` of a phase row.
#[inline(always)]
pub(super) fn block<const B: usize>(
    phases: &[f32],
    offs: &[usize],
    k: &[f32],
    bias: f32,
    i0: usize,
    out: &mut [f32],
) {
    let mut acc = [bias; B];
    for (&o, &wt) in offs.iter().zip(k) {
        let src = &phases[o + i0..o + i0 + B];
        for j in 0..B {
            acc[j] += wt * src[j];
        }
    }
    out.copy_from_slice(&acc);
}
