//! The x86_64 SIMD kernels of the int8 ops. Every entry point checks that the CPU has its
//! features and that the slices hold what the kernel reads and writes, then enters the
//! `target_feature` code; loads and stores go through raw pointers into slices of the exact
//! length (the SAFETY comments say which).

use std::arch::x86_64::*;

use super::conv::Plane;
use super::pointwise::CO;
use super::{Clamp, Path, Requant};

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

/// Runs `block` (the `B` outputs from flat index `i`, see [`Plane`]) over a plane: row by row
/// when rows hold a block (the last block of a row overlapping the one before), else over the
/// flat index, keeping the outputs that are not in the padding columns. False when the plane
/// holds no block.
#[inline(always)]
fn drive<const B: usize>(
    a: &Plane,
    out: &mut [i8],
    mut block: impl FnMut(usize) -> [i8; B],
) -> bool {
    let (pwq, ho, wo) = (a.pwq, a.ho, a.wo);
    let flat = a.flat_len();
    if wo >= B {
        for oy in 0..ho {
            let mut ox = 0;
            loop {
                let x0 = ox.min(wo - B);
                let v = block(oy * pwq + x0);
                out[oy * wo + x0..oy * wo + x0 + B].copy_from_slice(&v);
                if x0 + B >= wo {
                    break;
                }
                ox += B;
            }
        }
        true
    } else if flat >= B {
        let mut i = 0;
        loop {
            let i0 = i.min(flat - B);
            let v = block(i0);
            let (mut oy, mut ox) = (i0 / pwq, i0 % pwq);
            for &q in &v {
                if ox < wo {
                    out[oy * wo + ox] = q;
                }
                ox += 1;
                if ox == pwq {
                    ox = 0;
                    oy += 1;
                }
            }
            if i0 + B >= flat {
                break;
            }
            i += B;
        }
        true
    } else {
        false
    }
}

/// Runs a depthwise / dense plane on `path`; false (nothing written) when the CPU lacks the
/// path, the plane holds no SIMD block or the slices do not fit.
pub(super) fn conv_plane(path: Path, a: &Plane, out: &mut [i8]) -> bool {
    if !(path.available() && a.fits(out)) {
        return false;
    }
    match path {
        // SAFETY (all three): the CPU has the path's features (checked above); `a.fits`
        // checked that every tap's read of the flat range lies in `a.ph`.
        Path::Avx2 => unsafe { plane256::<false>(a, out) },
        Path::AvxVnni => unsafe { plane256_vnni(a, out) },
        Path::Avx512Vnni => unsafe { plane512(a, out) },
        Path::Reference => false,
    }
}

#[target_feature(enable = "avx2,avxvnni")]
fn plane256_vnni(a: &Plane, out: &mut [i8]) -> bool {
    plane256::<true>(a, out)
}

/// 16 outputs at a time: each pair of taps interleaved as i16 pairs, `vpmaddwd` (or with
/// `VNNI` the fused `vpdpwssd`).
#[target_feature(enable = "avx2")]
#[inline]
fn plane256<const VNNI: bool>(a: &Plane, out: &mut [i8]) -> bool {
    drive::<16>(a, out, |i| {
        let mut lo = _mm256_set1_epi32(a.bias);
        let mut hi = lo;
        let ph = a.ph.as_ptr();
        for (o, &w) in a.offs.chunks_exact(2).zip(a.wp) {
            // SAFETY: `Plane::fits` checked that offs + the flat range lies in `ph`, and
            // `drive` passes i with i + 16 <= the flat range.
            let (x0, x1) = unsafe {
                (
                    _mm256_loadu_si256(ph.add(o[0] + i).cast()),
                    _mm256_loadu_si256(ph.add(o[1] + i).cast()),
                )
            };
            let wv = _mm256_set1_epi32(w);
            let (l, h) = (_mm256_unpacklo_epi16(x0, x1), _mm256_unpackhi_epi16(x0, x1));
            if VNNI {
                // SAFETY: `VNNI` is only set by `plane256_vnni`, which enables AVX-VNNI.
                unsafe {
                    lo = _mm256_dpwssd_avx_epi32(lo, l, wv);
                    hi = _mm256_dpwssd_avx_epi32(hi, h, wv);
                }
            } else {
                lo = _mm256_add_epi32(lo, _mm256_madd_epi16(l, wv));
                hi = _mm256_add_epi32(hi, _mm256_madd_epi16(h, wv));
            }
        }
        let r = Rq::new(a.rq);
        let v = pack16::<false>(rq8(lo, &r), rq8(hi, &r), a.clamp);
        let mut b = [0i8; 16];
        // SAFETY: `b` holds 16 bytes.
        unsafe { _mm_storeu_si128(b.as_mut_ptr().cast(), v) };
        b
    })
}

/// 32 outputs at a time with `vpdpwssd` on 512 bits; planes without a 32-output block go 16 at
/// a time (AVX2, present on every AVX-512 CPU).
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512vnni")]
fn plane512(a: &Plane, out: &mut [i8]) -> bool {
    if a.wo < 32 && a.flat_len() < 32 {
        return plane256::<false>(a, out);
    }
    drive::<32>(a, out, |i| {
        let mut lo = _mm512_set1_epi32(a.bias);
        let mut hi = lo;
        let ph = a.ph.as_ptr();
        for (o, &w) in a.offs.chunks_exact(2).zip(a.wp) {
            // SAFETY: as in `plane256`, with i + 32 <= the flat range.
            let (x0, x1) = unsafe {
                (
                    _mm512_loadu_si512(ph.add(o[0] + i).cast()),
                    _mm512_loadu_si512(ph.add(o[1] + i).cast()),
                )
            };
            let wv = _mm512_set1_epi32(w);
            lo = _mm512_dpwssd_epi32(lo, _mm512_unpacklo_epi16(x0, x1), wv);
            hi = _mm512_dpwssd_epi32(hi, _mm512_unpackhi_epi16(x0, x1), wv);
        }
        let r = Rq::new(a.rq);
        // pack order: lane k of lo then lane k of hi are 8 consecutive outputs
        let w16 = _mm512_packs_epi32(rq16(lo, &r), rq16(hi, &r));
        let v = _mm512_cvtsepi16_epi8(w16);
        let v = _mm256_min_epi8(
            _mm256_max_epi8(v, _mm256_set1_epi8(a.clamp.lo)),
            _mm256_set1_epi8(a.clamp.hi),
        );
        let mut b = [0i8; 32];
        // SAFETY: `b` holds 32 bytes.
        unsafe { _mm256_storeu_si256(b.as_mut_ptr().cast(), v) };
        b
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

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
        let ms = [
            1 << 30,
            (1 << 30) + 1,
            1_518_500_250,
            i32::MAX - 1,
            i32::MAX,
        ];
        (0..=31)
            .flat_map(|s| ms.iter().map(move |&m| Requant::new(m, s).unwrap()))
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
