//! JPEG artefact model: what a baseline JPEG encoder and decoder do to an RGB image, without
//! the (lossless) entropy coding.
//!
//! The steps follow the IJG (libjpeg) code path with 4:2:0 chroma subsampling:
//!
//! 1. RGB -> YCbCr (JFIF, the IJG 16-bit fixed-point formulas, 8-bit samples);
//! 2. Cb and Cr downsampled 2 x 2 (rounded mean; the last column / row replicated for odd sizes);
//! 3. each plane padded to whole 8 x 8 blocks by edge replication, level shift by -128;
//! 4. 8 x 8 forward DCT-II (orthonormal, f32, separable: rows then columns);
//! 5. quantisation with the Annex K luminance / chrominance tables scaled by the quality the IJG
//!    way (`q < 50`: 5000 / q, else 200 - 2 q; entries clamped to 1..=255), rounding to the
//!    nearest integer (ties to even), dequantisation;
//! 6. inverse DCT, level shift by +128, rounding and clamping to 8 bits;
//! 7. chroma upsampled with the IJG "fancy" (triangle) h2v2 filter (integer);
//! 8. YCbCr -> RGB (IJG fixed point), clamped to 0..=255.
//!
//! Everything is integer arithmetic except the DCTs and the quantisation, which are plain f32
//! operations in a fixed order (no `mul_add`, no run-time CPU dispatch; Rust neither fuses nor
//! reorders float operations and autovectorisation computes each lane with the same IEEE
//! operation), so the output is the same bytes on every machine. The cosine table comes from
//! `libm` (pure Rust).

/// Annex K.1 luminance quantisation table (natural order, row = vertical frequency).
const LUMA_Q: [u16; 64] = [
    16, 11, 10, 16, 24, 40, 51, 61, //
    12, 12, 14, 19, 26, 58, 60, 55, //
    14, 13, 16, 24, 40, 57, 69, 56, //
    14, 17, 22, 29, 51, 87, 80, 62, //
    18, 22, 37, 56, 68, 109, 103, 77, //
    24, 35, 55, 64, 81, 104, 113, 92, //
    49, 64, 78, 87, 103, 121, 120, 101, //
    72, 92, 95, 98, 112, 100, 103, 99,
];

/// Annex K.2 chrominance quantisation table (natural order).
const CHROMA_Q: [u16; 64] = [
    17, 18, 24, 47, 99, 99, 99, 99, //
    18, 21, 26, 66, 99, 99, 99, 99, //
    24, 26, 56, 99, 99, 99, 99, 99, //
    47, 66, 99, 99, 99, 99, 99, 99, //
    99, 99, 99, 99, 99, 99, 99, 99, //
    99, 99, 99, 99, 99, 99, 99, 99, //
    99, 99, 99, 99, 99, 99, 99, 99, //
    99, 99, 99, 99, 99, 99, 99, 99,
];

/// A base table scaled by the quality (1..=100, clamped) as IJG's `jpeg_quality_scaling` and
/// `jpeg_add_quant_table` with `force_baseline` do.
#[inline(always)]
pub fn quant_table(base: &[u16; 64], quality: u8) -> [u16; 64] {
    let q = u32::from(quality.clamp(1, 100));
    let scale = if q < 50 { 5000 / q } else { 200 - 2 * q };
    base.map(|b| ((u32::from(b) * scale + 50) / 100).clamp(1, 255) as u16)
}

/// IJG's `FIX(x)`: x in 16-bit fixed point, rounded.
const fn fix(x: f64) -> i32 {
    (x * 65536.0 + 0.5) as i32
}

const ONE_HALF: i32 = 1 << 15;

/// The orthonormal 8-point DCT-II matrix: `A[u][x] = c(u) / 2 * cos((2x + 1) u pi / 16)` with
/// c(0) = 1 / sqrt(2), c(u > 0) = 1, so that F = A f A^T is the JPEG FDCT (the reference the
/// fast transforms below are tested against).
#[cfg(test)]
fn dct_matrix() -> [[f32; 8]; 8] {
    let mut a = [[0.0f32; 8]; 8];
    for (u, row) in a.iter_mut().enumerate() {
        let c = if u == 0 {
            core::f64::consts::FRAC_1_SQRT_2
        } else {
            1.0
        };
        for (x, v) in row.iter_mut().enumerate() {
            let ang = (2 * x + 1) as f64 * u as f64 * core::f64::consts::PI / 16.0;
            *v = (0.5 * c * libm::cos(ang)) as f32;
        }
    }
    a
}

/// Rounds to the nearest integer, ties to even, exactly, for |x| < 2^22: adding and removing
/// 1.5 * 2^23 leaves no fraction bits (IEEE round-to-nearest-even does the rounding). Two
/// additions, so it vectorises.
#[inline(always)]
fn round_even(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0;
    (x + MAGIC) - MAGIC
}

/// `v.clamp(0.0, 255.0) as u8` for an integral `v` (what `round_even` returns), without the
/// saturating float-to-int conversion (which does not vectorise): after the clamp (`max` maps
/// NaN to 0, as the cast does) adding 2^23 puts the integer into the low mantissa bits.
#[inline(always)]
// Not `clamp`: that keeps NaN, which must become 0.
#[allow(clippy::manual_clamp)]
fn level_u8(v: f32) -> u8 {
    const TWO_23: f32 = 8_388_608.0;
    let c = v.max(0.0).min(255.0);
    ((c + TWO_23).to_bits() & 0xFF) as u8
}

type Row = [f32; 8];
type Block = [Row; 8];

/// What the 1-D transforms compute on: one f32 (a row, sample by sample) or 8 lanes (the 8
/// columns of a block at once, vectorised).
trait Lanes: Copy {
    fn add(self, b: Self) -> Self;
    fn sub(self, b: Self) -> Self;
    fn scale(self, s: f32) -> Self;
}

impl Lanes for f32 {
    #[inline(always)]
    fn add(self, b: Self) -> Self {
        self + b
    }
    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        self - b
    }
    #[inline(always)]
    fn scale(self, s: f32) -> Self {
        self * s
    }
}

impl Lanes for Row {
    #[inline(always)]
    fn add(self, b: Self) -> Self {
        let mut r = [0.0; 8];
        for i in 0..8 {
            r[i] = self[i] + b[i];
        }
        r
    }
    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        let mut r = [0.0; 8];
        for i in 0..8 {
            r[i] = self[i] - b[i];
        }
        r
    }
    #[inline(always)]
    fn scale(self, s: f32) -> Self {
        let mut r = [0.0; 8];
        for i in 0..8 {
            r[i] = self[i] * s;
        }
        r
    }
}

/// The AAN butterfly constants of IJG's `jfdctflt.c` / `jidctflt.c` (the 9-digit values IJG
/// writes, rounded to f32): cos(4 pi / 16), and combinations of cos(2 pi / 16), cos(6 pi / 16).
const C4: f32 = core::f32::consts::FRAC_1_SQRT_2; // 0.707106781
const C6: f32 = 0.382_683_433_f64 as f32; // cos(6 pi / 16)
const C2_MINUS_C6: f32 = 0.541_196_100_f64 as f32;
const C2_PLUS_C6: f32 = 1.306_562_965_f64 as f32;
const TWO_C4: f32 = core::f32::consts::SQRT_2; // 1.414213562
const TWO_C2: f32 = 1.847_759_065_f64 as f32;
const TWO_C2_MINUS_C6: f32 = 1.082_392_200_f64 as f32;
const TWO_C2_PLUS_C6: f32 = 2.613_125_930_f64 as f32;

/// The AAN forward DCT (IJG `jfdctflt.c`) of 8 samples. Output k is the DCT-II coefficient k
/// times `8 aan(k)` (see [`aan_scale`]).
#[inline(always)]
fn fdct_1d<T: Lanes>(d: [T; 8]) -> [T; 8] {
    let tmp0 = d[0].add(d[7]);
    let tmp7 = d[0].sub(d[7]);
    let tmp1 = d[1].add(d[6]);
    let tmp6 = d[1].sub(d[6]);
    let tmp2 = d[2].add(d[5]);
    let tmp5 = d[2].sub(d[5]);
    let tmp3 = d[3].add(d[4]);
    let tmp4 = d[3].sub(d[4]);
    // Even part.
    let tmp10 = tmp0.add(tmp3);
    let tmp13 = tmp0.sub(tmp3);
    let tmp11 = tmp1.add(tmp2);
    let tmp12 = tmp1.sub(tmp2);
    let o0 = tmp10.add(tmp11);
    let o4 = tmp10.sub(tmp11);
    let z1 = tmp12.add(tmp13).scale(C4);
    let o2 = tmp13.add(z1);
    let o6 = tmp13.sub(z1);
    // Odd part.
    let tmp10 = tmp4.add(tmp5);
    let tmp11 = tmp5.add(tmp6);
    let tmp12 = tmp6.add(tmp7);
    let z5 = tmp10.sub(tmp12).scale(C6);
    let z2 = tmp10.scale(C2_MINUS_C6).add(z5);
    let z4 = tmp12.scale(C2_PLUS_C6).add(z5);
    let z3 = tmp11.scale(C4);
    let z11 = tmp7.add(z3);
    let z13 = tmp7.sub(z3);
    let o5 = z13.add(z2);
    let o3 = z13.sub(z2);
    let o1 = z11.add(z4);
    let o7 = z11.sub(z4);
    [o0, o1, o2, o3, o4, o5, o6, o7]
}

/// The AAN inverse DCT (IJG `jidctflt.c`) of 8 coefficients, each already multiplied by
/// `aan(k)` (the dequantisation table carries that factor).
#[inline(always)]
fn idct_1d<T: Lanes>(d: [T; 8]) -> [T; 8] {
    // Even part.
    let tmp10 = d[0].add(d[4]);
    let tmp11 = d[0].sub(d[4]);
    let tmp13 = d[2].add(d[6]);
    let tmp12 = d[2].sub(d[6]).scale(TWO_C4).sub(tmp13);
    let tmp0 = tmp10.add(tmp13);
    let tmp3 = tmp10.sub(tmp13);
    let tmp1 = tmp11.add(tmp12);
    let tmp2 = tmp11.sub(tmp12);
    // Odd part.
    let z13 = d[5].add(d[3]);
    let z10 = d[5].sub(d[3]);
    let z11 = d[1].add(d[7]);
    let z12 = d[1].sub(d[7]);
    let tmp7 = z11.add(z13);
    let tmp11 = z11.sub(z13).scale(TWO_C4);
    let z5 = z10.add(z12).scale(TWO_C2);
    let tmp10 = z12.scale(TWO_C2_MINUS_C6).sub(z5);
    let tmp12 = z10.scale(-TWO_C2_PLUS_C6).add(z5);
    let tmp6 = tmp12.sub(tmp7);
    let tmp5 = tmp11.sub(tmp6);
    let tmp4 = tmp10.add(tmp5);
    [
        tmp0.add(tmp7),
        tmp1.add(tmp6),
        tmp2.add(tmp5),
        tmp3.sub(tmp4),
        tmp3.add(tmp4),
        tmp2.sub(tmp5),
        tmp1.sub(tmp6),
        tmp0.sub(tmp7),
    ]
}

/// 2-D forward DCT of `f[y][x]` as IJG does it: rows (one at a time), then columns (all 8 at
/// once). Result `[v][u]`, scaled by `64 aan(v) aan(u)`.
#[inline(always)]
fn fdct_2d(f: &Block) -> Block {
    let mut t = *f;
    for r in t.iter_mut() {
        *r = fdct_1d(*r);
    }
    fdct_1d(t)
}

/// 2-D inverse DCT of `[v][u]` coefficients (pre-multiplied by `aan(v) aan(u) / 8`) as IJG does
/// it: columns (all 8 at once), then rows. Result `f[y][x]`.
#[inline(always)]
fn idct_2d(c: &Block) -> Block {
    let mut t = idct_1d(*c);
    for r in t.iter_mut() {
        *r = idct_1d(*r);
    }
    t
}

/// The AAN scale factors: aan(0) = 1, aan(k) = sqrt(2) cos(k pi / 16).
fn aan_scale() -> [f64; 8] {
    core::array::from_fn(|k| {
        if k == 0 {
            1.0
        } else {
            core::f64::consts::SQRT_2 * libm::cos(k as f64 * core::f64::consts::PI / 16.0)
        }
    })
}

/// Quantisation multipliers `1 / (8 Q aan(v) aan(u))` and dequantisation multipliers
/// `Q aan(v) aan(u) / 8` of a table (natural order), in f32.
#[inline(always)]
fn aan_tables(q: &[u16; 64]) -> ([f32; 64], [f32; 64]) {
    let aan = aan_scale();
    let fwd = core::array::from_fn(|k| {
        let s = f64::from(q[k]) * aan[k / 8] * aan[k % 8] * 8.0;
        (1.0 / s) as f32
    });
    let inv = core::array::from_fn(|k| (f64::from(q[k]) * aan[k / 8] * aan[k % 8] / 8.0) as f32);
    (fwd, inv)
}

/// One 8 x 8 block of level-shifted samples (`f[y][x]`) through FDCT, quantisation (round to
/// nearest, ties to even), dequantisation and IDCT; returns the reconstructed samples (not
/// rounded).
#[inline(always)]
fn code_block(f: &Block, fwd: &[f32; 64], inv: &[f32; 64]) -> Block {
    let mut c = fdct_2d(f);
    for (v, cr) in c.iter_mut().enumerate() {
        let (fr, ir) = (&fwd[8 * v..8 * v + 8], &inv[8 * v..8 * v + 8]);
        for u in 0..8 {
            cr[u] = round_even(cr[u] * fr[u]) * ir[u];
        }
    }
    idct_2d(&c)
}

/// One plane (8-bit samples) through FDCT, quantisation and IDCT, in place. The plane is
/// `pw x ph` with `pw`, `ph` multiples of 8 (already padded).
#[inline(always)]
fn code_plane(plane: &mut [u8], pw: usize, ph: usize, q: &[u16; 64]) {
    let (fwd, inv) = aan_tables(q);
    for by in (0..ph).step_by(8) {
        let rows = &mut plane[by * pw..(by + 8) * pw];
        for bx in (0..pw).step_by(8) {
            let mut f: Block = [[0.0; 8]; 8];
            for (y, fr) in f.iter_mut().enumerate() {
                let src = &rows[y * pw + bx..y * pw + bx + 8];
                for x in 0..8 {
                    fr[x] = f32::from(src[x]) - 128.0;
                }
            }
            let g = code_block(&f, &fwd, &inv);
            for (y, gr) in g.iter().enumerate() {
                let dst = &mut rows[y * pw + bx..y * pw + bx + 8];
                for x in 0..8 {
                    dst[x] = level_u8(round_even(gr[x] + 128.0));
                }
            }
        }
    }
}

/// Fills the padding of a plane (`w x h` samples written at the top left of a `pw x ph`
/// plane) by replicating the last column and then the last row.
#[inline(always)]
fn pad_plane(plane: &mut [u8], w: usize, h: usize, pw: usize) {
    for row in plane.chunks_exact_mut(pw).take(h) {
        let last = row[w - 1];
        row[w..].fill(last);
    }
    let (top, bottom) = plane.split_at_mut(h * pw);
    let last = &top[(h - 1) * pw..];
    for row in bottom.chunks_exact_mut(pw) {
        row.copy_from_slice(last);
    }
}

/// IJG's RGB -> YCbCr (jccolor.c) of one row: Y into `y`, Cb, Cr into `cb`, `cr`.
#[inline(always)]
fn rgb_row_to_ycc(rgb: &[u8], y: &mut [u8], cb: &mut [u8], cr: &mut [u8]) {
    const FY: [i32; 3] = [fix(0.29900), fix(0.58700), fix(0.11400)];
    const FCB: [i32; 3] = [fix(0.16874), fix(0.33126), fix(0.5)];
    const FCR: [i32; 3] = [fix(0.5), fix(0.41869), fix(0.08131)];
    const OFFSET: i32 = (128 << 16) + ONE_HALF - 1;
    for (((px, yo), cbo), cro) in rgb
        .chunks_exact(3)
        .zip(y.iter_mut())
        .zip(cb.iter_mut())
        .zip(cr.iter_mut())
    {
        let (r, g, b) = (i32::from(px[0]), i32::from(px[1]), i32::from(px[2]));
        *yo = ((FY[0] * r + FY[1] * g + FY[2] * b + ONE_HALF) >> 16) as u8;
        *cbo = ((-FCB[0] * r - FCB[1] * g + FCB[2] * b + OFFSET) >> 16) as u8;
        *cro = ((FCR[0] * r - FCR[1] * g - FCR[2] * b + OFFSET) >> 16) as u8;
    }
}

/// Rounded 2 x 2 means of two full-resolution chroma rows into one subsampled row (the last
/// column pairs with itself for odd widths).
#[inline(always)]
fn downsample_rows(r0: &[u8], r1: &[u8], out: &mut [u8]) {
    let w = r0.len();
    for (i, o) in out.iter_mut().enumerate() {
        let (x0, x1) = (2 * i, (2 * i + 1).min(w - 1));
        let s = u32::from(r0[x0]) + u32::from(r0[x1]) + u32::from(r1[x0]) + u32::from(r1[x1]);
        *o = ((s + 2) >> 2) as u8;
    }
}

/// IJG's "fancy" h2v2 upsampling (jdsample.c) of output row `y` from a subsampled plane
/// (`cw x ch` samples, row stride `pw`): vertical 3:1 column sums of the nearer and the farther
/// chroma row, then horizontal 3:1 with biases 8 (even outputs) and 7 (odd outputs), neighbours
/// clamped at the edges. `colsum` holds `cw + 2` sums (the edge columns repeated).
#[inline(always)]
fn upsample_row(
    plane: &[u8],
    pw: usize,
    (cw, ch): (usize, usize),
    y: usize,
    colsum: &mut [i32],
    out: &mut [u8],
) {
    let near = y / 2;
    let far = if y.is_multiple_of(2) {
        near.saturating_sub(1)
    } else {
        (near + 1).min(ch - 1)
    };
    let (rn, rf) = (
        &plane[near * pw..near * pw + cw],
        &plane[far * pw..far * pw + cw],
    );
    for ((cs, &n), &f) in colsum[1..=cw].iter_mut().zip(rn).zip(rf) {
        *cs = 3 * i32::from(n) + i32::from(f);
    }
    colsum[0] = colsum[1];
    colsum[cw + 1] = colsum[cw];
    let mut pairs = out.chunks_exact_mut(2);
    for (pair, s) in (&mut pairs).zip(colsum.windows(3)) {
        let this = 3 * s[1];
        pair[0] = ((this + s[0] + 8) >> 4) as u8;
        pair[1] = ((this + s[2] + 7) >> 4) as u8;
    }
    if let ([o], Some(s)) = (pairs.into_remainder(), colsum.get(cw - 1..cw + 1)) {
        *o = ((3 * s[1] + s[0] + 8) >> 4) as u8;
    }
}

/// IJG's YCbCr -> RGB (jdcolor.c) of one row.
#[inline(always)]
fn ycc_row_to_rgb(y: &[u8], cb: &[u8], cr: &[u8], rgb: &mut [u8]) {
    const F_CR_R: i32 = fix(1.40200);
    const F_CB_B: i32 = fix(1.77200);
    const F_CR_G: i32 = fix(0.71414);
    const F_CB_G: i32 = fix(0.34414);
    for (((o, &yv), &cb), &cr) in rgb.chunks_exact_mut(3).zip(y).zip(cb).zip(cr) {
        let yv = i32::from(yv);
        let cb = i32::from(cb) - 128;
        let cr = i32::from(cr) - 128;
        let r = yv + ((F_CR_R * cr + ONE_HALF) >> 16);
        let g = yv + ((-F_CB_G * cb + ONE_HALF - F_CR_G * cr) >> 16);
        let b = yv + ((F_CB_B * cb + ONE_HALF) >> 16);
        o[0] = r.clamp(0, 255) as u8;
        o[1] = g.clamp(0, 255) as u8;
        o[2] = b.clamp(0, 255) as u8;
    }
}

crate::cpu::avx2_or_baseline! {
/// The JPEG artefacts of a round trip at `quality` (1..=100, clamped) applied to an 8-bit RGB
/// image (`w x h`, interleaved, row-major). Returns the decoded RGB, same size. Empty images
/// are returned unchanged; a buffer that is not `3 w h` bytes long is returned unchanged too.
pub fn jpeg_artefacts(rgb: &[u8], w: usize, h: usize, quality: u8) -> Vec<u8> {
    if w == 0 || h == 0 || rgb.len() != 3 * w * h {
        return rgb.to_vec();
    }
    let (ypw, yph) = (w.div_ceil(8) * 8, h.div_ceil(8) * 8);
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let (cpw, cph) = (cw.div_ceil(8) * 8, ch.div_ceil(8) * 8);
    let mut yplane = vec![0u8; ypw * yph];
    let mut cbplane = vec![0u8; cpw * cph];
    let mut crplane = vec![0u8; cpw * cph];
    // 1.-2. Colour conversion, two rows at a time, and 4:2:0 subsampling of each row pair (the
    // last row pairs with itself for odd heights).
    let mut cb2 = vec![0u8; 2 * w];
    let mut cr2 = vec![0u8; 2 * w];
    for j in 0..ch {
        let rows = if 2 * j + 1 < h { 2 } else { 1 };
        for k in 0..rows {
            let y = 2 * j + k;
            rgb_row_to_ycc(
                &rgb[3 * w * y..3 * w * (y + 1)],
                &mut yplane[ypw * y..ypw * y + w],
                &mut cb2[k * w..(k + 1) * w],
                &mut cr2[k * w..(k + 1) * w],
            );
        }
        let second = (rows - 1) * w;
        downsample_rows(
            &cb2[..w],
            &cb2[second..second + w],
            &mut cbplane[cpw * j..cpw * j + cw],
        );
        downsample_rows(
            &cr2[..w],
            &cr2[second..second + w],
            &mut crplane[cpw * j..cpw * j + cw],
        );
    }
    // 3.-6. Pad, DCT, quantise, inverse DCT.
    pad_plane(&mut yplane, w, h, ypw);
    pad_plane(&mut cbplane, cw, ch, cpw);
    pad_plane(&mut crplane, cw, ch, cpw);
    code_plane(&mut yplane, ypw, yph, &quant_table(&LUMA_Q, quality));
    let cq = quant_table(&CHROMA_Q, quality);
    code_plane(&mut cbplane, cpw, cph, &cq);
    code_plane(&mut crplane, cpw, cph, &cq);
    // 7.-8. Upsample chroma row by row and convert back.
    let mut out = vec![0u8; 3 * w * h];
    let mut colsum = vec![0i32; cw + 2];
    let (mut cb_row, mut cr_row) = (vec![0u8; w], vec![0u8; w]);
    for (y, orow) in out.chunks_exact_mut(3 * w).enumerate() {
        upsample_row(&cbplane, cpw, (cw, ch), y, &mut colsum, &mut cb_row);
        upsample_row(&crplane, cpw, (cw, ch), y, &mut colsum, &mut cr_row);
        ycc_row_to_rgb(&yplane[ypw * y..ypw * y + w], &cb_row, &cr_row, orow);
    }
    out
}}

#[cfg(test)]
mod tests {
    use super::*;

    /// `level_u8` is the clamp and cast it replaces, on every integral level from far below 0
    /// to far above 255, on the halves `round_even` never returns, and on NaN and infinities.
    #[test]
    fn level_u8_is_the_clamped_cast_on_integral_levels() {
        for i in -2000..2000 {
            let v = i as f32;
            assert_eq!(level_u8(v), v.clamp(0.0, 255.0) as u8, "{v}");
            let r = round_even(v * 0.37 + 0.5);
            assert_eq!(level_u8(r), r.clamp(0.0, 255.0) as u8, "{r}");
        }
        for v in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1e30, -1e30] {
            assert_eq!(level_u8(v), v.clamp(0.0, 255.0) as u8, "{v}");
        }
    }

    /// FNV-1a, 64 bit.
    fn fnv1a(bytes: &[u8]) -> u64 {
        bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
            (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
        })
    }

    /// A fixed synthetic test image (integer arithmetic only): smooth gradients, a sharp-edged
    /// checkerboard of saturated colours in one quadrant, fine stripes and hashed noise.
    fn test_image(w: usize, h: usize) -> Vec<u8> {
        let mut out = vec![0u8; 3 * w * h];
        for y in 0..h {
            for x in 0..w {
                let o = 3 * (y * w + x);
                let mut hsh =
                    (x as u32).wrapping_mul(0x9E37_79B1) ^ (y as u32).wrapping_mul(0x85EB_CA77);
                hsh ^= hsh >> 15;
                hsh = hsh.wrapping_mul(0x2C1B_3C6D);
                hsh ^= hsh >> 12;
                let noise = (hsh & 31) as i32 - 16;
                let base = if x < w / 2 && y < h / 2 {
                    // Saturated checkerboard, 13 px cells (not aligned to the 8x8 grid).
                    if ((x / 13) + (y / 13)) % 2 == 0 {
                        [230, 30, 40]
                    } else {
                        [20, 60, 220]
                    }
                } else if x >= w / 2 && y < h / 2 {
                    // Fine stripes (period 5 px) over a gradient.
                    let s = if (x + 2 * y) % 5 < 2 { 60 } else { 0 };
                    [
                        (x * 255 / w) as i32 + s,
                        128 + s,
                        255 - (y * 255 / h) as i32 - s,
                    ]
                } else {
                    // Smooth colour gradients.
                    [
                        (x * 255 / w) as i32,
                        (y * 255 / h) as i32,
                        ((x + y) * 127 / (w + h)) as i32 + 64,
                    ]
                };
                for c in 0..3 {
                    let n = if y >= h / 2 { noise / 4 } else { noise };
                    out[o + c] = (base[c] + n).clamp(0, 255) as u8;
                }
            }
        }
        out
    }

    /// A smooth image (gradients and a slow wave, no noise, no sharp edges).
    fn smooth_image(w: usize, h: usize) -> Vec<u8> {
        let mut out = vec![0u8; 3 * w * h];
        for y in 0..h {
            for x in 0..w {
                let o = 3 * (y * w + x);
                let wave = libm::sin(x as f64 * 0.05) * libm::cos(y as f64 * 0.04) * 40.0;
                out[o] = (40.0 + 170.0 * x as f64 / w as f64 + wave) as u8;
                out[o + 1] = (200.0 - 150.0 * y as f64 / h as f64 + 0.5 * wave) as u8;
                out[o + 2] = (90.0 + 60.0 * (x + y) as f64 / (w + h) as f64 - wave) as u8;
            }
        }
        out
    }

    fn diffs(a: &[u8], b: &[u8]) -> (f64, u8) {
        let mut sum = 0u64;
        let mut max = 0u8;
        for (&x, &y) in a.iter().zip(b) {
            let d = x.abs_diff(y);
            sum += u64::from(d);
            max = max.max(d);
        }
        (sum as f64 / a.len() as f64, max)
    }

    #[test]
    fn fast_dct_matches_the_dct_definition() {
        let a = dct_matrix();
        let one = [1u16; 64];
        let (fwd, inv) = aan_tables(&one);
        let mut seed = 12345u32;
        for _ in 0..50 {
            let f: Block = core::array::from_fn(|_| {
                core::array::from_fn(|_| {
                    seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (seed >> 24) as f32 - 128.0
                })
            });
            // Reference F = A f A^T in f64.
            let mut want = [[0.0f64; 8]; 8];
            for (v, wr) in want.iter_mut().enumerate() {
                for (u, wv) in wr.iter_mut().enumerate() {
                    for y in 0..8 {
                        for x in 0..8 {
                            *wv += f64::from(a[v][y]) * f64::from(f[y][x]) * f64::from(a[u][x]);
                        }
                    }
                }
            }
            let c = fdct_2d(&f);
            for v in 0..8 {
                for u in 0..8 {
                    let got = f64::from(c[v][u] * fwd[8 * v + u]);
                    assert!(
                        (got - want[v][u]).abs() < 1e-3,
                        "F({v}, {u}) {got} vs {}",
                        want[v][u]
                    );
                }
            }
            // The inverse of the exact coefficients gives the samples back.
            let k: Block = core::array::from_fn(|v| {
                core::array::from_fn(|u| want[v][u] as f32 * inv[8 * v + u])
            });
            let g = idct_2d(&k);
            for y in 0..8 {
                for x in 0..8 {
                    assert!((g[y][x] - f[y][x]).abs() < 1e-3, "f({y}, {x})");
                }
            }
        }
    }

    #[test]
    fn quality_scaling_follows_ijg() {
        assert_eq!(quant_table(&LUMA_Q, 50), LUMA_Q);
        assert!(quant_table(&LUMA_Q, 100).iter().all(|&q| q == 1));
        // q = 10: scale 500, so 16 -> 80 and large entries clamp at 255.
        let t = quant_table(&LUMA_Q, 10);
        assert_eq!(t[0], 80);
        assert_eq!(t[63], 255);
        // q = 90: scale 20, 16 -> 3 (3.2 rounded), 11 -> 2.
        let t = quant_table(&LUMA_Q, 90);
        assert_eq!((t[0], t[1]), (3, 2));
        assert_eq!(quant_table(&CHROMA_Q, 0), quant_table(&CHROMA_Q, 1));
    }

    /// The golden hashes pin the model's arithmetic: any change in the colour conversion,
    /// subsampling, DCT, rounding or operation order changes them (and with them the bytes of
    /// every dataset). They were computed by this code and committed; the same bytes come out
    /// on every CPU because nothing here depends on the machine (see the module doc).
    #[test]
    fn golden_hashes() {
        let img = test_image(640, 480);
        let q35 = fnv1a(&jpeg_artefacts(&img, 640, 480, 35));
        let q90 = fnv1a(&jpeg_artefacts(&img, 640, 480, 90));
        assert_eq!(
            (q35, q90),
            (GOLDEN_Q35, GOLDEN_Q90),
            "got {q35:#018x}, {q90:#018x}"
        );
    }
    const GOLDEN_Q35: u64 = 0x1fa0_7ed3_e9bd_9eb2;
    const GOLDEN_Q90: u64 = 0x3216_d230_6d80_1a45;

    #[test]
    fn quality_100_is_close_to_identity_on_a_smooth_image() {
        let (w, h) = (640, 480);
        let img = smooth_image(w, h);
        let out = jpeg_artefacts(&img, w, h, 100);
        let (mean, max) = diffs(&img, &out);
        // Measured: mean 0.52, max 4 (8-bit YCbCr in both directions and the 4:2:0 chroma).
        assert!(max <= 4 && mean < 0.6, "mean {mean}, max {max}");
    }

    #[test]
    fn lower_quality_gives_larger_error() {
        let (w, h) = (640, 480);
        let img = test_image(w, h);
        let errs: Vec<f64> = [100u8, 90, 75, 50, 35, 20, 5]
            .iter()
            .map(|&q| diffs(&img, &jpeg_artefacts(&img, w, h, q)).0)
            .collect();
        for p in errs.windows(2) {
            assert!(p[1] > p[0], "errors not increasing: {errs:?}");
        }
    }

    /// A smooth ramp, different in each channel.
    fn ramp_image(w: usize, h: usize) -> Vec<u8> {
        let mut img = vec![0u8; 3 * w * h];
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    let v = 30.0 + x as f64 * 0.3 + y as f64 * 0.1 + 10.0 * c as f64;
                    img[3 * (y * w + x) + c] = v.clamp(0.0, 255.0) as u8;
                }
            }
        }
        img
    }

    #[test]
    fn blocks_show_at_low_quality() {
        let (w, h) = (640, 480);
        let img = ramp_image(w, h);
        // (mean error on pixels at a block edge, in the block centre; mean growth of the
        // horizontal step |out(x + 1) - out(x)| - |in(x + 1) - in(x)| across a block edge (x = 7
        // mod 8) and inside blocks (x = 2..4 mod 8)), channels summed.
        let measure = |q: u8| {
            let out = jpeg_artefacts(&img, w, h, q);
            let (mut edge, mut ne, mut centre, mut nc) = (0u64, 0u64, 0u64, 0u64);
            let (mut je, mut nje, mut ji, mut nji) = (0i64, 0i64, 0i64, 0i64);
            for y in 0..h {
                for x in 0..w {
                    let o = 3 * (y * w + x);
                    let e: u64 = (0..3)
                        .map(|c| u64::from(img[o + c].abs_diff(out[o + c])))
                        .sum();
                    let (bx, by) = (x % 8, y % 8);
                    if bx == 0 || bx == 7 || by == 0 || by == 7 {
                        edge += e;
                        ne += 1;
                    } else if (3..=4).contains(&bx) && (3..=4).contains(&by) {
                        centre += e;
                        nc += 1;
                    }
                    if x + 1 < w {
                        let step = |p: &[u8], c: usize| {
                            (i64::from(p[o + 3 + c]) - i64::from(p[o + c])).abs()
                        };
                        let d: i64 = (0..3).map(|c| step(&out, c) - step(&img, c)).sum();
                        if bx == 7 {
                            je += d;
                            nje += 1;
                        } else if (2..=4).contains(&bx) {
                            ji += d;
                            nji += 1;
                        }
                    }
                }
            }
            (
                edge as f64 / ne as f64,
                centre as f64 / nc as f64,
                je as f64 / nje as f64,
                ji as f64 / nji as f64,
            )
        };
        // Measured at q = 35: errors 3.20 (edge) vs 2.45 (centre); steps grow by 6.1 across
        // block edges and shrink by 0.9 inside (the ramp turns into a staircase of blocks).
        let (edge, centre, jump_edge, jump_inside) = measure(35);
        assert!(
            edge > 1.15 * centre,
            "block edge error {edge}, centre {centre}"
        );
        assert!(
            jump_edge > 4.0 && jump_inside < 0.5,
            "steps {jump_edge} vs {jump_inside}"
        );
        let (_, _, jump_edge, jump_inside) = measure(10);
        assert!(
            jump_edge > 4.0 && jump_inside < 0.5,
            "steps {jump_edge} vs {jump_inside}"
        );
    }

    #[test]
    fn odd_sizes_work() {
        for (w, h) in [(1, 1), (2, 1), (1, 3), (7, 5), (17, 9), (33, 2), (641, 479)] {
            let img = ramp_image(w, h);
            for q in [5u8, 50, 100] {
                let out = jpeg_artefacts(&img, w, h, q);
                assert_eq!(out.len(), img.len(), "{w} x {h}");
                if q == 100 {
                    let (_, max) = diffs(&img, &out);
                    assert!(max <= 8, "{w} x {h}: max diff {max}");
                }
            }
            // A flat colour stays flat (and nearly exact) at any quality and size.
            let flat: Vec<u8> = (0..w * h).flat_map(|_| [200u8, 120, 40]).collect();
            let out = jpeg_artefacts(&flat, w, h, 20);
            let (_, max) = diffs(&flat, &out);
            // The 8-bit YCbCr round trip alone is off by up to 3 for this colour.
            assert!(max <= 3, "{w} x {h}: flat colour max diff {max}");
        }
        assert!(jpeg_artefacts(&[], 0, 0, 50).is_empty());
    }
}
