//! The x86_64 SIMD kernels of the int8 ops. Every entry point checks that the CPU has its
//! features and that the slices hold what the kernel reads and writes, then enters the
//! `target_feature` code; loads and stores go through raw pointers into slices of the exact
//! length (the SAFETY comments say which).

use std::arch::x86_64::*;

use super::conv::{self, Layout, Pack, Plane};
use super::pointwise::CO;
use super::{Clamp, Path, Requant};
use crate::depthwise::DepthwiseConv2d;

/// The constants of one channel's vector requantisation (see `rq8`).
#[derive(Clone, Copy)]
struct Rq {
    m: i32,
    s: i32,
    /// `2^(s-1)`: the rounding term.
    rnd: i64,
    /// `2^(s-1) + 2^62`: the rounding term plus an offset that makes the sum non-negative.
    rnd_off: i64,
    /// `2^(62-s)` modulo 2^32: the offset after the shift.
    off: i32,
}

impl Rq {
    #[inline(always)]
    fn new(r: Requant) -> Self {
        let s = 31 + r.shift;
        Self {
            m: r.multiplier,
            s: s as i32,
            rnd: 1i64 << (s - 1),
            rnd_off: (1i64 << (s - 1)) + (1i64 << 62),
            off: (1u64 << (62 - s)) as u32 as i32,
        }
    }
}

/// [`Requant::apply`] on 8 lanes. AVX2 has no 64-bit arithmetic shift, so the product (|p| <
/// 2^62) plus the rounding term is offset by 2^62 to be non-negative, shifted logically, and the
/// offset (now `2^(62-s)`, exact since `s <= 62`) taken off in 32 bits (the result fits in i32).
#[target_feature(enable = "avx2")]
#[inline]
fn rq8(acc: __m256i, r: &Rq) -> __m256i {
    let m = _mm256_set1_epi32(r.m);
    let add = _mm256_set1_epi64x(r.rnd_off);
    let cnt = _mm_cvtsi32_si128(r.s);
    let even = _mm256_srl_epi64(_mm256_add_epi64(_mm256_mul_epi32(acc, m), add), cnt);
    let odd_acc = _mm256_srli_epi64::<32>(acc);
    let odd = _mm256_srl_epi64(_mm256_add_epi64(_mm256_mul_epi32(odd_acc, m), add), cnt);
    let q = _mm256_blend_epi32::<0b1010_1010>(even, _mm256_slli_epi64::<32>(odd));
    _mm256_sub_epi32(q, _mm256_set1_epi32(r.off))
}

/// [`Requant::apply`] on 16 lanes (AVX-512 has the 64-bit arithmetic shift).
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512vnni")]
#[inline]
fn rq16(acc: __m512i, r: &Rq) -> __m512i {
    let m = _mm512_set1_epi32(r.m);
    let rnd = _mm512_set1_epi64(r.rnd);
    let cnt = _mm_cvtsi32_si128(r.s);
    let even = _mm512_sra_epi64(_mm512_add_epi64(_mm512_mul_epi32(acc, m), rnd), cnt);
    let odd_acc = _mm512_srli_epi64::<32>(acc);
    let odd = _mm512_sra_epi64(_mm512_add_epi64(_mm512_mul_epi32(odd_acc, m), rnd), cnt);
    _mm512_mask_blend_epi32(0xAAAA, even, _mm512_slli_epi64::<32>(odd))
}

/// 16 requantised lanes to clamped bytes. `a`, `b` in "pack order": lane k of `a` then lane k
/// of `b` are consecutive outputs (the order `unpacklo` / `unpackhi` give); with `ORDERED`,
/// `a` and `b` hold outputs 0-7 and 8-15 instead.
#[target_feature(enable = "avx2")]
#[inline]
fn pack16<const ORDERED: bool>(a: __m256i, b: __m256i, c: Clamp) -> __m128i {
    let w = _mm256_packs_epi32(a, b);
    let bytes = _mm256_packs_epi16(w, w);
    // the first 8 bytes of each 128-bit lane
    let v = _mm256_castsi256_si128(_mm256_permute4x64_epi64::<0b1000>(bytes));
    // ordered inputs come out as dwords 0, 2, 1, 3
    let v = if ORDERED {
        _mm_shuffle_epi32::<0b11_01_10_00>(v)
    } else {
        v
    };
    _mm_min_epi8(_mm_max_epi8(v, _mm_set1_epi8(c.lo)), _mm_set1_epi8(c.hi))
}

/// 16 requantised lanes (in order) to clamped bytes.
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512vnni")]
#[inline]
fn pack16_512(a: __m512i, c: Clamp) -> __m128i {
    let v = _mm512_cvtsepi32_epi8(a);
    _mm_min_epi8(_mm_max_epi8(v, _mm_set1_epi8(c.lo)), _mm_set1_epi8(c.hi))
}

/// `x` (`[cin][hw]`) as `[cin.div_ceil(2)][hw]` lanes of two i16 (low: the even channel; a
/// missing last channel as 0) into `out`.
pub(super) fn interleave_pairs(x: &[i8], cin: usize, hw: usize, out: &mut [u32]) {
    #[target_feature(enable = "avx2")]
    fn body(x: &[i8], cin: usize, hw: usize, out: &mut [u32]) {
        for (j, dst) in out.chunks_exact_mut(hw).take(cin.div_ceil(2)).enumerate() {
            let a = &x[2 * j * hw..(2 * j + 1) * hw];
            if 2 * j + 1 < cin {
                let b = &x[(2 * j + 1) * hw..(2 * j + 2) * hw];
                for ((d, &u), &v) in dst.iter_mut().zip(a).zip(b) {
                    *d = u32::from(u as i16 as u16) | (u32::from(v as i16 as u16) << 16);
                }
            } else {
                for (d, &u) in dst.iter_mut().zip(a) {
                    *d = u32::from(u as i16 as u16);
                }
            }
        }
    }
    if Path::Avx2.available() {
        // SAFETY: the CPU has AVX2 (checked just above).
        unsafe { body(x, cin, hw, out) }
    }
}

/// `x` (`[cin][hw]`) as `[cin.div_ceil(4)][hw]` lanes of four bytes `x + 128` (low: the first
/// channel; missing channels as 128, their weights are 0) into `out`.
pub(super) fn interleave_quads(x: &[i8], cin: usize, hw: usize, out: &mut [u32]) {
    #[target_feature(enable = "avx2")]
    fn body(x: &[i8], cin: usize, hw: usize, out: &mut [u32]) {
        let u = |v: i8| u32::from(v as u8 ^ 0x80);
        for (q, dst) in out.chunks_exact_mut(hw).take(cin.div_ceil(4)).enumerate() {
            let rows = cin - 4 * q;
            let row = |k: usize| &x[(4 * q + k) * hw..(4 * q + k + 1) * hw];
            if rows >= 4 {
                let (a, b, c, d) = (row(0), row(1), row(2), row(3));
                for (i, o) in dst.iter_mut().enumerate() {
                    *o = u(a[i]) | (u(b[i]) << 8) | (u(c[i]) << 16) | (u(d[i]) << 24);
                }
            } else {
                dst.fill(0x8080_8080);
                for k in 0..rows {
                    for (o, &v) in dst.iter_mut().zip(row(k)) {
                        *o = (*o & !(0xff << (8 * k))) | (u(v) << (8 * k));
                    }
                }
            }
        }
    }
    if Path::Avx2.available() {
        // SAFETY: the CPU has AVX2 (checked just above).
        unsafe { body(x, cin, hw, out) }
    }
}

/// Whether the slices fit a pointwise kernel of `blocks`-wide pixel blocks over `n` channel
/// groups.
#[allow(clippy::too_many_arguments)]
fn pointwise_fits(
    xp: &[u32],
    n: usize,
    hw: usize,
    w: &[[i32; CO]],
    bias: &[i32],
    rq: &[Requant],
    out: &[i8],
    block: usize,
) -> bool {
    let cout = bias.len();
    hw >= block
        && rq.len() == cout
        && xp.len() >= n * hw
        && w.len() == cout.div_ceil(CO) * n
        && out.len() >= cout * hw
}

/// The AVX2 pointwise kernel on [`interleave_pairs`] input (`np` pairs); false (nothing
/// written) without AVX2, under 16 pixels or when the slices do not fit.
#[allow(clippy::too_many_arguments)]
pub(super) fn pointwise_avx2(
    xp: &[u32],
    np: usize,
    hw: usize,
    w: &[[i32; CO]],
    bias: &[i32],
    rq: &[Requant],
    clamp: Clamp,
    out: &mut [i8],
) -> bool {
    if !(Path::Avx2.available() && pointwise_fits(xp, np, hw, w, bias, rq, out, 16)) {
        return false;
    }
    // SAFETY: the CPU has AVX2 (checked just above).
    unsafe { pw256::<false>(xp, np, hw, w, bias, rq, clamp, out) };
    true
}

/// The AVX-VNNI pointwise kernel on [`interleave_quads`] input (`nq` quads, `bias` less 128 x
/// the weight sums); false as [`pointwise_avx2`].
#[allow(clippy::too_many_arguments)]
pub(super) fn pointwise_avxvnni(
    xp: &[u32],
    nq: usize,
    hw: usize,
    w: &[[i32; CO]],
    bias: &[i32],
    rq: &[Requant],
    clamp: Clamp,
    out: &mut [i8],
) -> bool {
    if !(Path::AvxVnni.available() && pointwise_fits(xp, nq, hw, w, bias, rq, out, 16)) {
        return false;
    }
    // SAFETY: the CPU has AVX2 and AVX-VNNI (checked just above).
    unsafe { pw256_vnni(xp, nq, hw, w, bias, rq, clamp, out) };
    true
}

#[target_feature(enable = "avx2,avxvnni")]
#[allow(clippy::too_many_arguments)]
fn pw256_vnni(
    xp: &[u32],
    n: usize,
    hw: usize,
    w: &[[i32; CO]],
    bias: &[i32],
    rq: &[Requant],
    clamp: Clamp,
    out: &mut [i8],
) {
    pw256::<true>(xp, n, hw, w, bias, rq, clamp, out)
}

/// Pointwise over 16-pixel blocks x 4 output channels: `vpmaddwd` on i16 pairs, or with `VNNI`
/// `vpdpbusd` on u8 quads (inlined into `pw256_vnni`, which enables AVX-VNNI).
#[target_feature(enable = "avx2")]
#[inline]
#[allow(clippy::too_many_arguments)]
fn pw256<const VNNI: bool>(
    xp: &[u32],
    n: usize,
    hw: usize,
    w: &[[i32; CO]],
    bias: &[i32],
    rq: &[Requant],
    clamp: Clamp,
    out: &mut [i8],
) {
    let cout = bias.len();
    let mut p = 0;
    loop {
        // the last block overlaps the one before (same sums, written twice)
        let p0 = p.min(hw - 16);
        for (blk, wb) in w.chunks_exact(n).enumerate() {
            let mut acc = [[_mm256_setzero_si256(); 2]; CO];
            for (xrow, wv) in xp.chunks_exact(hw).zip(wb) {
                let xs = &xrow[p0..p0 + 16];
                // SAFETY: `xs` holds 16 u32, two 32-byte vectors.
                let (x0, x1) = unsafe {
                    (
                        _mm256_loadu_si256(xs.as_ptr().cast()),
                        _mm256_loadu_si256(xs.as_ptr().add(8).cast()),
                    )
                };
                for (a, &wc) in acc.iter_mut().zip(wv) {
                    let wc = _mm256_set1_epi32(wc);
                    if VNNI {
                        // SAFETY: `VNNI` is only set by `pw256_vnni`, which enables AVX-VNNI.
                        unsafe {
                            a[0] = _mm256_dpbusd_avx_epi32(a[0], x0, wc);
                            a[1] = _mm256_dpbusd_avx_epi32(a[1], x1, wc);
                        }
                    } else {
                        a[0] = _mm256_add_epi32(a[0], _mm256_madd_epi16(x0, wc));
                        a[1] = _mm256_add_epi32(a[1], _mm256_madd_epi16(x1, wc));
                    }
                }
            }
            for (j, a) in acc.iter().enumerate() {
                let co = blk * CO + j;
                if co >= cout {
                    break;
                }
                let r = Rq::new(rq[co]);
                let b = _mm256_set1_epi32(bias[co]);
                let lo = rq8(_mm256_add_epi32(a[0], b), &r);
                let hi = rq8(_mm256_add_epi32(a[1], b), &r);
                let v = pack16::<true>(lo, hi, clamp);
                let dst = &mut out[co * hw + p0..co * hw + p0 + 16];
                // SAFETY: `dst` holds 16 bytes.
                unsafe { _mm_storeu_si128(dst.as_mut_ptr().cast(), v) };
            }
        }
        if p0 + 16 >= hw {
            break;
        }
        p += 16;
    }
}

/// The AVX-512 VNNI pointwise kernel on [`interleave_quads`] input; false as
/// [`pointwise_avx2`].
#[allow(clippy::too_many_arguments)]
pub(super) fn pointwise_avx512(
    xp: &[u32],
    nq: usize,
    hw: usize,
    w: &[[i32; CO]],
    bias: &[i32],
    rq: &[Requant],
    clamp: Clamp,
    out: &mut [i8],
) -> bool {
    if !(Path::Avx512Vnni.available() && pointwise_fits(xp, nq, hw, w, bias, rq, out, 16)) {
        return false;
    }
    if hw >= 32 {
        // SAFETY: the CPU has AVX2 and AVX-512 F, BW, VL, VNNI (checked just above).
        unsafe { pw512::<2>(xp, nq, hw, w, bias, rq, clamp, out) };
    } else {
        // SAFETY: as above.
        unsafe { pw512::<1>(xp, nq, hw, w, bias, rq, clamp, out) };
    }
    true
}

/// Pointwise over `16 V`-pixel blocks x 4 output channels, `vpdpbusd` on u8 quads.
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512vnni")]
#[allow(clippy::too_many_arguments)]
fn pw512<const V: usize>(
    xp: &[u32],
    n: usize,
    hw: usize,
    w: &[[i32; CO]],
    bias: &[i32],
    rq: &[Requant],
    clamp: Clamp,
    out: &mut [i8],
) {
    let cout = bias.len();
    let px = 16 * V;
    let mut p = 0;
    loop {
        let p0 = p.min(hw - px);
        for (blk, wb) in w.chunks_exact(n).enumerate() {
            let mut acc = [[_mm512_setzero_si512(); V]; CO];
            for (xrow, wv) in xp.chunks_exact(hw).zip(wb) {
                let xs = &xrow[p0..p0 + px];
                let mut x = [_mm512_setzero_si512(); V];
                for (v, xv) in x.iter_mut().enumerate() {
                    // SAFETY: `xs` holds 16 V u32, V 64-byte vectors.
                    *xv = unsafe { _mm512_loadu_si512(xs.as_ptr().add(16 * v).cast()) };
                }
                for (a, &wc) in acc.iter_mut().zip(wv) {
                    let wc = _mm512_set1_epi32(wc);
                    for (av, &xv) in a.iter_mut().zip(&x) {
                        *av = _mm512_dpbusd_epi32(*av, xv, wc);
                    }
                }
            }
            for (j, a) in acc.iter().enumerate() {
                let co = blk * CO + j;
                if co >= cout {
                    break;
                }
                let r = Rq::new(rq[co]);
                let b = _mm512_set1_epi32(bias[co]);
                for (v, &av) in a.iter().enumerate() {
                    let q = pack16_512(rq16(_mm512_add_epi32(av, b), &r), clamp);
                    let at = co * hw + p0 + 16 * v;
                    let dst = &mut out[at..at + 16];
                    // SAFETY: `dst` holds 16 bytes.
                    unsafe { _mm_storeu_si128(dst.as_mut_ptr().cast(), q) };
                }
            }
        }
        if p0 + px >= hw {
            break;
        }
        p += px;
    }
}

/// Packs one input plane into its sheets with AVX2 (see `conv::pack_rows`); false (nothing
/// written) without AVX2, for strides other than 1 and 2 or a row buffer shorter than the
/// loads read.
pub(super) fn pack_plane(
    g: &DepthwiseConv2d,
    l: &Layout,
    x: &[i8],
    sheets: &mut [u32],
    row: &mut [u8],
) -> bool {
    let sx = g.stride[1];
    let need = l.pack.width() * (l.nq - 1) + sx * l.wo.max(8) + 12;
    if !(Path::Avx2.available() && (sx == 1 || sx == 2) && row.len() >= need) {
        return false;
    }
    // SAFETY: the CPU has AVX2 (checked just above).
    unsafe { pack_plane_avx2(g, l, x, sheets, row) };
    true
}

#[target_feature(enable = "avx2")]
fn pack_plane_avx2(g: &DepthwiseConv2d, l: &Layout, x: &[i8], sheets: &mut [u32], row: &mut [u8]) {
    let (sx, pack) = (g.stride[1], l.pack);
    conv::pack_rows(g, l, x, sheets, row, |src, dst| {
        // SAFETY: `pack_plane` checked the stride and the row length (each sheet's part of
        // the row holds sx max(wo, 8) + 12 bytes); rows under 8 values go through `short`.
        unsafe {
            if dst.len() >= 8 {
                pack_row_avx2(src, sx, pack, dst);
            } else {
                let mut short = [0u32; 8];
                pack_row_avx2(src, sx, pack, &mut short);
                dst.copy_from_slice(&short[..dst.len()]);
            }
        }
    });
}

/// One row as `conv::pack_row` (value `u` of `dst` the pack's values of `row` from `sx * u`)
/// with AVX2 (under the test only: `pack_plane` runs the rows); false as `pack_plane`.
#[cfg(test)]
fn pack_row(row: &[u8], sx: usize, pack: Pack, dst: &mut [u32]) -> bool {
    let n = dst.len();
    if !(Path::Avx2.available() && (sx == 1 || sx == 2) && n >= 8 && row.len() >= sx * n + 12) {
        return false;
    }
    // SAFETY: the CPU has AVX2, and the loads read `row[..sx * n + 12]` at most (checked just
    // above).
    unsafe { pack_row_avx2(row, sx, pack, dst) };
    true
}

/// 8 values at a time (the last 8 overlapping the ones before): one byte shuffle makes the
/// overlapping windows of four bytes (quads) or the byte pairs that are then widened to i16
/// (pairs); stride 2 takes the windows from every other column, and its pairs are the row
/// itself, widened.
///
/// # Safety
/// `sx` is 1 or 2, `dst` holds 8 values or more and `row` `sx * dst.len() + 12` bytes or more.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn pack_row_avx2(row: &[u8], sx: usize, pack: Pack, dst: &mut [u32]) {
    #[rustfmt::skip]
    let (quads1, quads2) = (
        _mm256_setr_epi8(0, 1, 2, 3, 1, 2, 3, 4, 2, 3, 4, 5, 3, 4, 5, 6,
                         0, 1, 2, 3, 1, 2, 3, 4, 2, 3, 4, 5, 3, 4, 5, 6),
        _mm256_setr_epi8(0, 1, 2, 3, 2, 3, 4, 5, 4, 5, 6, 7, 6, 7, 8, 9,
                         0, 1, 2, 3, 2, 3, 4, 5, 4, 5, 6, 7, 6, 7, 8, 9),
    );
    let pairs1 = _mm_setr_epi8(0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8);
    let n = dst.len();
    let p = row.as_ptr();
    let mut u = 0;
    loop {
        let u0 = u.min(n - 8);
        // SAFETY: u0 + 8 <= n, and the loads read row[sx * u0..sx * u0 + 8 sx + 12] at most,
        // inside `row` (`pack_row` checked its length).
        let v = unsafe {
            match (pack, sx) {
                (Pack::Quads, 1) => _mm256_shuffle_epi8(
                    _mm256_loadu2_m128i(p.add(u0 + 4).cast(), p.add(u0).cast()),
                    quads1,
                ),
                (Pack::Quads, _) => _mm256_shuffle_epi8(
                    _mm256_loadu2_m128i(p.add(2 * u0 + 8).cast(), p.add(2 * u0).cast()),
                    quads2,
                ),
                (Pack::Pairs, 1) => _mm256_cvtepi8_epi16(_mm_shuffle_epi8(
                    _mm_loadu_si128(p.add(u0).cast()),
                    pairs1,
                )),
                (Pack::Pairs, _) => _mm256_cvtepi8_epi16(_mm_loadu_si128(p.add(2 * u0).cast())),
            }
        };
        // SAFETY: dst[u0..u0 + 8] lies in `dst`.
        unsafe { _mm256_storeu_si256(dst.as_mut_ptr().add(u0).cast(), v) };
        if u0 + 8 >= n {
            break;
        }
        u += 8;
    }
}

/// What the 256-bit conv kernel multiplies with: `vpmaddwd` on pairs (AVX2), `vpdpbusd` on
/// quads (AVX-VNNI, or AVX-512 VNNI on 256 bits).
const MADD: u8 = 0;
const AVX_VNNI: u8 = 1;
const VL_VNNI: u8 = 2;

/// Runs a depthwise / dense plane on `path`; false (nothing written) when the CPU lacks the
/// path, the plane has under 8 outputs, its sheets are not in the path's pack or the slices do
/// not fit.
pub(super) fn conv_plane(path: Path, a: &Plane, out: &mut [i8]) -> bool {
    if !(path.available() && a.hw >= 8 && a.pack == Pack::of(path) && a.fits(out)) {
        return false;
    }
    match path {
        // SAFETY (all three): the CPU has the path's features (checked above); `a.fits`
        // checked that every group's reads for the plane's outputs lie in `a.x` and that `out`
        // holds them.
        Path::Avx2 => unsafe { plane_avx2(a, out) },
        Path::AvxVnni => unsafe { plane_avxvnni(a, out) },
        Path::Avx512Vnni => unsafe { plane_avx512(a, out) },
        Path::Reference => return false,
    }
    true
}

/// The group count of a plane as a compile-time constant `N` for the nets' kernels (3x3 and
/// 5x5 as quads: 3 and 10 groups, as pairs: 6 and 15; the 4-channel 3x3 stem: 12 and 24), so
/// that the loop over the groups unrolls and the weights stay in registers; `N = 0` counts
/// them at run time.
macro_rules! by_groups {
    ($n:expr, $f:ident $(::<$m:ident>)? ($($arg:expr),*)) => {
        match $n {
            3 => $f::<$($m,)? 3>($($arg),*),
            6 => $f::<$($m,)? 6>($($arg),*),
            10 => $f::<$($m,)? 10>($($arg),*),
            12 => $f::<$($m,)? 12>($($arg),*),
            15 => $f::<$($m,)? 15>($($arg),*),
            24 => $f::<$($m,)? 24>($($arg),*),
            _ => $f::<$($m,)? 0>($($arg),*),
        }
    };
}

#[target_feature(enable = "avx2")]
fn plane_avx2(a: &Plane, out: &mut [i8]) {
    by_groups!(a.offs.len(), plane256::<MADD>(a, out))
}

#[target_feature(enable = "avx2,avxvnni")]
fn plane_avxvnni(a: &Plane, out: &mut [i8]) {
    by_groups!(a.offs.len(), plane256::<AVX_VNNI>(a, out))
}

/// 32 or 16 outputs at a time on 512 bits; planes under 16 outputs on 256.
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512vnni")]
fn plane_avx512(a: &Plane, out: &mut [i8]) {
    if a.hw >= 16 {
        by_groups!(a.offs.len(), plane512(a, out))
    } else {
        by_groups!(a.offs.len(), plane256::<VL_VNNI>(a, out))
    }
}

/// The first outputs of the runs of `b` outputs that cover `0..hw` (`hw >= b`), the last run
/// overlapping the one before.
#[inline(always)]
fn runs(hw: usize, b: usize) -> impl Iterator<Item = usize> {
    (0..hw.div_ceil(b)).map(move |k| (k * b).min(hw - b))
}

/// The sums of outputs `i..i + 8 V` on 256 bits: one load and one multiply-add per group and
/// 8 outputs. No closures here or in the callers: the intrinsics must inline into the
/// `target_feature` function that runs them.
///
/// # Safety
/// The caller enables AVX2 and the features of mode `M` and has `x[o + i..o + i + 8 V]` in
/// bounds for every `o` of `offs`.
#[inline(always)]
unsafe fn sums256<const M: u8, const V: usize>(
    x: *const u32,
    i: usize,
    offs: &[usize],
    ws: &[u32],
    bias: __m256i,
) -> [__m256i; V] {
    let mut acc = [bias; V];
    for (&o, &w) in offs.iter().zip(ws) {
        for (v, s) in acc.iter_mut().enumerate() {
            // SAFETY: the caller's contract.
            unsafe {
                let w = _mm256_set1_epi32(w as i32);
                let xv = _mm256_loadu_si256(x.add(o + i + 8 * v).cast());
                *s = match M {
                    MADD => _mm256_add_epi32(*s, _mm256_madd_epi16(xv, w)),
                    AVX_VNNI => _mm256_dpbusd_avx_epi32(*s, xv, w),
                    _ => _mm256_dpbusd_epi32(*s, xv, w),
                };
            }
        }
    }
    acc
}

/// [`sums256`] on 512 bits (16 outputs per vector, quads).
///
/// # Safety
/// The caller enables AVX-512 F, BW, VL and VNNI and has `x[o + i..o + i + 16 V]` in bounds
/// for every `o` of `offs`.
#[inline(always)]
unsafe fn sums512<const V: usize>(
    x: *const u32,
    i: usize,
    offs: &[usize],
    ws: &[u32],
    bias: __m512i,
) -> [__m512i; V] {
    let mut acc = [bias; V];
    for (&o, &w) in offs.iter().zip(ws) {
        for (v, s) in acc.iter_mut().enumerate() {
            // SAFETY: the caller's contract.
            unsafe {
                let w = _mm512_set1_epi32(w as i32);
                let xv = _mm512_loadu_si512(x.add(o + i + 16 * v).cast());
                *s = _mm512_dpbusd_epi32(*s, xv, w);
            }
        }
    }
    acc
}

/// 16 (or, under 16 outputs, 8) outputs at a time on 256 bits. Only called from the
/// `target_feature` functions of mode `M`.
#[inline(always)]
fn plane256<const M: u8, const N: usize>(a: &Plane, out: &mut [i8]) {
    let n = if N == 0 { a.w.len() } else { N };
    // SAFETY: the callers enable AVX2 and the mode's features and checked `a.fits(out)` and
    // `a.hw >= 8`; `runs` gives i with i + B <= a.hw, so the groups read a.x[o + i..o + i + B]
    // and the stores write out[i..i + B].
    unsafe {
        let (offs, ws) = (&a.offs[..n], &a.w[..n]);
        let r = Rq::new(a.rq);
        let bias = _mm256_set1_epi32(a.bias);
        let x = a.x.as_ptr();
        if a.hw >= 16 {
            for i in runs(a.hw, 16) {
                let [lo, hi] = sums256::<M, 2>(x, i, offs, ws, bias);
                let v = pack16::<true>(rq8(lo, &r), rq8(hi, &r), a.clamp);
                _mm_storeu_si128(out.as_mut_ptr().add(i).cast(), v);
            }
        } else {
            for i in runs(a.hw, 8) {
                let [s] = sums256::<M, 1>(x, i, offs, ws, bias);
                let q = rq8(s, &r);
                _mm_storel_epi64(
                    out.as_mut_ptr().add(i).cast(),
                    pack16::<true>(q, q, a.clamp),
                );
            }
        }
    }
}

/// 32 (or 16) outputs at a time on 512 bits with `vpdpbusd` on quads. Only called from
/// `plane_avx512`.
#[inline(always)]
fn plane512<const N: usize>(a: &Plane, out: &mut [i8]) {
    let n = if N == 0 { a.w.len() } else { N };
    // SAFETY: the caller enables AVX-512 F, BW, VL and VNNI and checked `a.fits(out)` and
    // `a.hw >= 16`; `runs` gives i with i + B <= a.hw (as in `plane256`).
    unsafe {
        let (offs, ws) = (&a.offs[..n], &a.w[..n]);
        let r = Rq::new(a.rq);
        let bias = _mm512_set1_epi32(a.bias);
        let x = a.x.as_ptr();
        if a.hw >= 32 {
            for i in runs(a.hw, 32) {
                let [s0, s1] = sums512::<2>(x, i, offs, ws, bias);
                let q0 = pack16_512(rq16(s0, &r), a.clamp);
                let q1 = pack16_512(rq16(s1, &r), a.clamp);
                _mm_storeu_si128(out.as_mut_ptr().add(i).cast(), q0);
                _mm_storeu_si128(out.as_mut_ptr().add(i + 16).cast(), q1);
            }
        } else {
            for i in runs(a.hw, 16) {
                let [s] = sums512::<1>(x, i, offs, ws, bias);
                let q = pack16_512(rq16(s, &r), a.clamp);
                _mm_storeu_si128(out.as_mut_ptr().add(i).cast(), q);
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::int8::test_util::{MULTIPLIERS, int8s};

    #[target_feature(enable = "avx2")]
    fn rq8_lanes(acc: &[i32; 8], r: Requant) -> [i32; 8] {
        let mut out = [0i32; 8];
        // SAFETY: both arrays hold 32 bytes.
        unsafe {
            let v = rq8(_mm256_loadu_si256(acc.as_ptr().cast()), &Rq::new(r));
            _mm256_storeu_si256(out.as_mut_ptr().cast(), v);
        }
        out
    }

    #[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512vnni")]
    fn rq16_lanes(acc: &[i32; 16], r: Requant) -> [i32; 16] {
        let mut out = [0i32; 16];
        // SAFETY: both arrays hold 64 bytes.
        unsafe {
            let v = rq16(_mm512_loadu_si512(acc.as_ptr().cast()), &Rq::new(r));
            _mm512_storeu_si512(out.as_mut_ptr().cast(), v);
        }
        out
    }

    #[test]
    #[cfg_attr(
        not(sccn_cpu_avx2),
        ignore = "the CPU that built the tests has no AVX2"
    )]
    fn simd_row_packing_is_the_plain_one() {
        assert!(Path::Avx2.available());
        let row: Vec<u8> = int8s(200, 9).into_iter().map(|v| v as u8).collect();
        let mut packed = 0;
        for pack in [Pack::Pairs, Pack::Quads] {
            for sx in 1..=3 {
                for n in 1..=40 {
                    for start in [0, 1, 5] {
                        let src = &row[start..start + sx * n + 12];
                        let mut want = vec![0u32; n];
                        conv::pack_row(src, sx, pack, &mut want);
                        let mut got = vec![0x5a5a_5a5au32; n];
                        let simd = pack_row(src, sx, pack, &mut got);
                        assert_eq!(simd, sx <= 2 && n >= 8, "{pack:?} sx {sx} n {n}");
                        if simd {
                            assert_eq!(got, want, "{pack:?} sx {sx} n {n} start {start}");
                            packed += 1;
                        }
                    }
                }
            }
        }
        assert!(packed > 0);
        // a row shorter than the loads read is refused
        let mut got = [0u32; 8];
        assert!(!pack_row(&row[..8 + 11], 1, Pack::Quads, &mut got));
    }

    /// Edge accumulators, each lane different (so a lane mix-up shows).
    const ACCS: [i32; 16] = [
        i32::MIN,
        i32::MAX,
        i32::MIN + 1,
        i32::MAX - 1,
        -(1 << 30),
        1 << 30,
        -65_537,
        65_535,
        -3,
        3,
        -2,
        2,
        -1,
        1,
        0,
        -123_456_789,
    ];

    fn requants() -> Vec<Requant> {
        (0..=31)
            .flat_map(|s| MULTIPLIERS.map(|m| Requant::new(m, s).unwrap()))
            .collect()
    }

    #[test]
    #[cfg_attr(
        not(sccn_cpu_avx2),
        ignore = "the CPU that built the tests has no AVX2"
    )]
    fn avx2_requantisation_is_the_scalar_one_on_edge_values() {
        assert!(Path::Avx2.available());
        for r in requants() {
            for half in ACCS.chunks_exact(8) {
                let acc: [i32; 8] = half.try_into().unwrap();
                // SAFETY: the CPU has AVX2 (asserted above).
                let got = unsafe { rq8_lanes(&acc, r) };
                let want = acc.map(|a| r.apply(a) as i32);
                assert_eq!(got, want, "{r:?}");
            }
        }
    }

    #[test]
    #[cfg_attr(
        not(sccn_cpu_avx512vnni),
        ignore = "the CPU that built the tests has no AVX-512 VNNI"
    )]
    fn avx512_requantisation_is_the_scalar_one_on_edge_values() {
        assert!(Path::Avx512Vnni.available());
        for r in requants() {
            // SAFETY: the CPU has the features (asserted above).
            let got = unsafe { rq16_lanes(&ACCS, r) };
            assert_eq!(got, ACCS.map(|a| r.apply(a) as i32), "{r:?}");
        }
    }
}
