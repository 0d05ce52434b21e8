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

avx2_dispatch! {
    /// The plane-at-a-time path (scatter and rows), dispatched once per call: 8-wide f32 under
    /// AVX2, the same bits as the baseline build.
    fn planes_dispatch, planes_avx2 => planes_body(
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
fn planes_body(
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
    fn dense_dispatch, dense_avx2 => dense_body(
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
fn dense_body(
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

avx2_dispatch! {
    fn lanes_dispatch, lanes_avx2 => lanes_body(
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
fn lanes_body(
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
fn lane_row_fixed<const P: usize, const T: usize, const KW: usize, const SX: usize>(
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
fn lane_block<const P: usize>(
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
fn madd(acc: &mut [f32; LANES], w: &[f32; LANES], x: &[f32; LANES]) {
    for j in 0..LANES {
        acc[j] += w[j] * x[j];
    }
}

/// Output rows: blocks of 64, 32, 16, then 8 outputs accumulate in registers over the taps (then single
/// outputs); every output sums the bias and then the taps in row-major order (padding taps as
/// zeros), whatever the block or vector width, so results are bit-identical on every CPU.
#[inline(always)]
fn rows_body(g: &Geometry, phases: &[f32], k: &[f32], bias: f32, out: &mut [f32]) {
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
fn rows_fixed_any(g: &Geometry, phases: &[f32], k: &[f32], bias: f32, out: &mut [f32]) -> bool {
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
fn rows_fixed<const T: usize, const KW: usize, const SX: usize>(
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
fn kernel_row<'a, const B: usize, const T: usize, const KW: usize, const SX: usize>(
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
fn block_fixed<const B: usize, const T: usize, const KW: usize, const SX: usize>(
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
fn block2_fixed<const B: usize, const T: usize, const KW: usize, const SX: usize>(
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
fn rows_generic(g: &Geometry, phases: &[f32], k: &[f32], bias: f32, out: &mut [f32]) {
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
fn block<const B: usize>(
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
mod tests {
    use super::*;
    use crate::test_util::same_bits;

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
}
