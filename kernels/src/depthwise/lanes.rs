//! The channel-interleaved path for planes under 32 outputs wide: 8 channels at a time, the same
//! compile-time kernels and the same summation order as the row path.

use super::*;

avx2_dispatch! {
    pub(super) fn lanes_dispatch, lanes_avx2 => lanes_body(
        g: &LaneGeometry,
        input: &[f32],
        h: usize,
        w: usize,
        channels: usize,
        planes: usize,
        buf: &mut [f32],
        k: &[f32],
        bias: &[f32],
        out: &mut [f32],
    )
}

/// 8 channels at a time: their planes interleaved into one zero-padded buffer (pixel-major,
/// 8 floats per pixel), then every output pixel accumulates the 8 channels in one register,
/// bias first and then the taps in row-major order, as every other path does. Lanes past the
/// last channel hold stale values and are not written out.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn lanes_body(
    g: &LaneGeometry,
    input: &[f32],
    h: usize,
    w: usize,
    channels: usize,
    planes: usize,
    buf: &mut [f32],
    k: &[f32],
    bias: &[f32],
    out: &mut [f32],
) {
    let [kh, kw] = g.kernel;
    let [sy, sx] = g.stride;
    let [pt, pl] = g.pad_top_left;
    let (pw, ho, wo) = (g.pw, g.ho, g.wo);
    let taps = kh * kw;
    let (isz, osz) = (h * w, ho * wo);
    // tap offsets in pixels of the interleaved buffer (8 floats each)
    let mut offs = [0usize; MAX_TAPS];
    for ky in 0..kh {
        for kx in 0..kw {
            offs[ky * kw + kx] = ky * pw + kx;
        }
    }
    let offs = &offs[..taps];
    for img in 0..planes / channels {
        for c0 in (0..channels).step_by(LANES) {
            let nl = LANES.min(channels - c0);
            let mut wl = [[0f32; LANES]; MAX_TAPS];
            let mut bl = [0f32; LANES];
            for j in 0..nl {
                let c = c0 + j;
                bl[j] = bias[c];
                for (t, wt) in wl.iter_mut().enumerate().take(taps) {
                    wt[j] = k[c * taps + t];
                }
            }
            let first = (img * channels + c0) * isz;
            if nl == LANES {
                // a full group: one 8-lane store per pixel (8 scalar loads, one per plane)
                let src = &input[first..first + LANES * isz];
                let (pxm, _) = buf.as_chunks_mut::<LANES>();
                for y in 0..h {
                    let d0 = (y + pt) * pw + pl;
                    for (x, d) in pxm[d0..d0 + w].iter_mut().enumerate() {
                        let i = y * w + x;
                        for (j, v) in d.iter_mut().enumerate() {
                            *v = src[j * isz + i];
                        }
                    }
                }
            } else {
                for j in 0..nl {
                    let src = &input[first + j * isz..][..isz];
                    for (y, row) in src.chunks_exact(w).enumerate() {
                        let d0 = ((y + pt) * pw + pl) * LANES + j;
                        for (x, &v) in row.iter().enumerate() {
                            buf[d0 + x * LANES] = v;
                        }
                    }
                }
            }
            let wl = &wl[..taps];
            // the buffer as pixels of 8 lanes: fixed-size arrays, which the vectoriser turns
            // into one register each
            let (px, _) = buf.as_chunks::<LANES>();
            let ob = (img * channels + c0) * osz;
            for oy in 0..ho {
                let row = oy * sy * pw;
                let mut ox = 0;
                // 4 pixels at a time: 4 independent accumulator chains (one chain alone waits on
                // the add latency at every tap; blocks of 8 measured slower, the cc net's convs
                // 1.71-1.88 ms against 1.59-1.60, `examples/depthwise_min`); each pixel still sums
                // in the same order. The shipped nets' kernels go through `lane_row_fixed`
                // (taps known at compile time: 1.1-1.2x faster, benches/LOG.md), the rest and
                // any remainder through `lane_block`.
                let o0 = ob + oy * wo;
                let fixed = match (kh, kw, sx) {
                    (3, 3, 1) => {
                        lane_row_fixed::<4, 9, 3, 1>(px, pw, wl, bl, row, wo, nl, out, o0, osz)
                    }
                    (3, 3, 2) => {
                        lane_row_fixed::<4, 9, 3, 2>(px, pw, wl, bl, row, wo, nl, out, o0, osz)
                    }
                    (5, 5, 1) => {
                        lane_row_fixed::<4, 25, 5, 1>(px, pw, wl, bl, row, wo, nl, out, o0, osz)
                    }
                    (5, 5, 2) => {
                        lane_row_fixed::<4, 25, 5, 2>(px, pw, wl, bl, row, wo, nl, out, o0, osz)
                    }
                    _ => None,
                };
                if let Some(done) = fixed {
                    ox = done;
                }
                while ox + 4 <= wo {
                    lane_block::<4>(px, offs, wl, bl, row, ox, sx, nl, out, o0, osz);
                    ox += 4;
                }
                for ox in ox..wo {
                    let base = row + ox * sx;
                    let mut acc = bl;
                    for (&o, wt) in offs.iter().zip(wl) {
                        madd(&mut acc, wt, &px[base + o]);
                    }
                    let at = oy * wo + ox;
                    for (j, &a) in acc.iter().enumerate().take(nl) {
                        out[ob + j * osz + at] = a;
                    }
                }
            }
        }
    }
}

/// The blocks of `P` pixels of one output row for a kernel of `T` taps, `KW` wide, column
/// stride `SX` (the tap count, offsets and stride fixed at compile time; each kernel row's pixels
/// sliced once, so the taps are loads at constant offsets). Returns how many outputs it wrote
/// (a multiple of `P`, from the row's start), or `None` (nothing written) when `wl` does not
/// hold `T` taps.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn lane_row_fixed<const P: usize, const T: usize, const KW: usize, const SX: usize>(
    px: &[[f32; LANES]],
    pw: usize,
    wl: &[[f32; LANES]],
    bl: [f32; LANES],
    row: usize,
    wo: usize,
    nl: usize,
    out: &mut [f32],
    o0: usize,
    osz: usize,
) -> Option<usize> {
    let wl = wl.first_chunk::<T>()?;
    let mut ox = 0;
    'blocks: while ox + P <= wo {
        let mut acc = [bl; P];
        for ky in 0..T / KW {
            let start = row + ky * pw + ox * SX;
            let Some(r) = px.get(start..start + (P - 1) * SX + KW) else {
                break 'blocks;
            };
            for kx in 0..KW {
                let wt = &wl[ky * KW + kx];
                for (q, a) in acc.iter_mut().enumerate() {
                    madd(a, wt, &r[q * SX + kx]);
                }
            }
        }
        for j in 0..nl {
            let Some(dst) = out.get_mut(o0 + j * osz + ox..o0 + j * osz + ox + P) else {
                break 'blocks;
            };
            for (d, a) in dst.iter_mut().zip(&acc) {
                *d = a[j];
            }
        }
        ox += P;
    }
    Some(ox)
}

/// `P` consecutive output pixels of one row for the 8 channels of a group: `px` the interleaved
/// input, `row` the first input pixel of the output row, `ox` the first output column; writes
/// the `nl` real channels to `out` at `o0 + ox` of each channel plane (`osz` apart).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn lane_block<const P: usize>(
    px: &[[f32; LANES]],
    offs: &[usize],
    wl: &[[f32; LANES]],
    bl: [f32; LANES],
    row: usize,
    ox: usize,
    sx: usize,
    nl: usize,
    out: &mut [f32],
    o0: usize,
    osz: usize,
) {
    let mut acc = [bl; P];
    for (&o, wt) in offs.iter().zip(wl) {
        for (q, a) in acc.iter_mut().enumerate() {
            madd(a, wt, &px[row + (ox + q) * sx + o]);
        }
    }
    for j in 0..nl {
        let dst = &mut out[o0 + j * osz + ox..][..P];
        for (d, a) in dst.iter_mut().zip(&acc) {
            *d = a[j];
        }
    }
}

/// `acc += w * x`, lane by lane (a product, then a sum: no FMA).
#[inline(always)]
pub(super) fn madd(acc: &mut [f32; LANES], w: &[f32; LANES], x: &[f32; LANES]) {
    for j in 0..LANES {
        acc[j] += w[j] * x[j];
    }
}
