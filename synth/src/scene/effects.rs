//! Camera effects: white balance and contrast, Gaussian blur, pixel noise by table,
//! quantisation to bytes, and lateral chromatic aberration.

use crate::rng::Rng;

/// White balance and contrast of the camera effects: per channel c, (x g_c - 127.5) contrast +
/// 127.5 + brightness.
#[derive(Clone, Copy, Debug)]
pub(super) struct WhiteBalance {
    pub(super) gains: [f32; 3],
    pub(super) contrast: f32,
    pub(super) brightness: f32,
}

impl WhiteBalance {
    #[inline(always)]
    fn apply(&self, x: f32, ch: usize) -> f32 {
        (x * self.gains[ch] - 127.5) * self.contrast + 127.5 + self.brightness
    }
}

crate::cpu::avx2_or_baseline! {
/// Separable Gaussian blur of an RGB f32 image (edges replicated), with the white balance `wb`
/// applied to the samples first (as they are read into the row pass: one pass over the image
/// less than balancing it beforehand, same values). Each output sample is `sum_j k_j x_j`
/// accumulated from 0 in tap order j = 0..=2r, rows first, then columns.
#[inline(never)]
pub(super) fn gaussian_blur(img: &mut [f32], w: usize, h: usize, sigma: f32, wb: &WhiteBalance) {
    let radius = libm::ceilf(2.5 * sigma).max(1.0) as usize;
    let mut k: Vec<f32> = (0..=2 * radius)
        .map(|i| {
            let d = i as f32 - radius as f32;
            libm::expf(-d * d / (2.0 * sigma * sigma))
        })
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|x| *x /= s);
    // Filled row by row (not cleared first); the first tap's `0 + k x` keeps the bits of
    // accumulating from 0.
    let mut tmp: Vec<f32> = Vec::with_capacity(img.len());
    let row_len = 3 * w;
    // Rows: the row padded by `radius` replicated pixels on both sides, then one shifted
    // multiply-add pass per tap over the whole row (vectorisable, same order per sample).
    let mut pad = vec![0.0f32; 3 * (w + 2 * radius)];
    let gain_pattern: [f32; 1536] = core::array::from_fn(|i| wb.gains[i % 3]);
    for src in img.chunks_exact(row_len) {
        let start = tmp.len();
        let (Some(first), Some(last)) = (src.get(..3), src.get(row_len.saturating_sub(3)..)) else {
            tmp.resize(start + row_len, 0.0);
            continue;
        };
        let (first, last) = (
            [wb.apply(first[0], 0), wb.apply(first[1], 1), wb.apply(first[2], 2)],
            [wb.apply(last[0], 0), wb.apply(last[1], 1), wb.apply(last[2], 2)],
        );
        let (left, rest) = pad.split_at_mut(3 * radius);
        let (mid, right) = rest.split_at_mut(row_len);
        left.chunks_exact_mut(3).for_each(|p| p.copy_from_slice(&first));
        right.chunks_exact_mut(3).for_each(|p| p.copy_from_slice(&last));
        // one plain loop over the samples and the gain pattern (it vectorises; chunks hold
        // whole pixels, so the pattern starts at red in each)
        for (d, s) in mid.chunks_mut(gain_pattern.len()).zip(src.chunks(gain_pattern.len())) {
            for ((d, &x), &g) in d.iter_mut().zip(s).zip(&gain_pattern) {
                *d = (x * g - 127.5) * wb.contrast + 127.5 + wb.brightness;
            }
        }
        let k0 = k[0];
        tmp.extend(pad[..row_len].iter().map(|&x| 0.0 + k0 * x));
        let dst = &mut tmp[start..];
        for (j, &kj) in k.iter().enumerate().skip(1) {
            for (d, &x) in dst.iter_mut().zip(&pad[3 * j..3 * j + row_len]) {
                *d += kj * x;
            }
        }
    }
    // Columns: output row v accumulates the clamped rows v - r ..= v + r in tap order.
    let r = radius as isize;
    for (v, dst) in img.chunks_exact_mut(row_len).enumerate() {
        for (j, &kj) in k.iter().enumerate() {
            let vv = (v as isize + j as isize - r).clamp(0, h as isize - 1) as usize;
            let src = &tmp[vv * row_len..(vv + 1) * row_len];
            if j == 0 {
                // `0 + k x`: what accumulating from a zeroed row gives, without the zeroing pass
                for (d, &x) in dst.iter_mut().zip(src) {
                    *d = 0.0 + kj * x;
                }
            } else {
                for (d, &x) in dst.iter_mut().zip(src) {
                    *d += kj * x;
                }
            }
        }
    }
}}

/// `x.clamp(0.0, 255.0) as u8` (truncation; NaN gives 0), exactly, without the saturating
/// float-to-int conversion (which does not vectorise): after the clamp (`max` maps NaN to 0),
/// adding 2^23 puts round(c) into the low mantissa bits; one less where that rounded up is
/// trunc(c).
#[inline(always)]
pub(super) fn quantize(x: f32) -> u8 {
    const TWO_23: f32 = 8_388_608.0;
    // Not `clamp`: that keeps NaN, and NaN must become 0.
    #[allow(clippy::manual_clamp)]
    let c = x.max(0.0).min(255.0);
    let y = c + TWO_23;
    let rounded_up = u32::from(y - TWO_23 > c);
    ((y.to_bits() & 0x1FF) - rounded_up) as u8
}

/// Unit normal noise by table: the 256 quantiles of N(0, 1) at (k + 0.5) / 256, scaled to unit
/// variance. One 64-bit draw gives eight samples (one byte each), so the sequential generator is
/// no longer the cost of noise: at sigma <= 7 grey levels the table's steps (<= 0.2 levels near
/// 0) vanish in the 8-bit rounding, and the tails stop at +-2.9 sigma. (Also the training
/// sampler's photometric noise.)
pub fn normal_quantiles() -> &'static [f32; 256] {
    static TABLE: std::sync::LazyLock<[f32; 256]> = std::sync::LazyLock::new(|| {
        let mut z = [0.0f64; 256];
        for (k, zk) in z.iter_mut().enumerate() {
            let p = (k as f64 + 0.5) / 256.0;
            // Bisection on Phi(x) = erfc(-x / sqrt 2) / 2 (libm: the same bits everywhere).
            let (mut lo, mut hi) = (-6.0f64, 6.0f64);
            for _ in 0..64 {
                let mid = 0.5 * (lo + hi);
                if 0.5 * libm::erfc(-mid * core::f64::consts::FRAC_1_SQRT_2) < p {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            *zk = 0.5 * (lo + hi);
        }
        let var = z.iter().map(|x| x * x).sum::<f64>() / 256.0;
        let s = 1.0 / var.sqrt();
        z.map(|x| (x * s) as f32)
    });
    &TABLE
}

/// The noise table scaled by `sigma` (the products [`fill_normal`] looks up: one multiply per
/// entry per image instead of one per sample, the same values).
pub(super) fn scaled_normal_table(sigma: f32) -> [f32; 256] {
    normal_quantiles().map(|t| sigma * t)
}

/// Fills `out` with noise from `table` (a [`scaled_normal_table`]), eight samples per generator
/// draw, in order.
#[inline]
pub(super) fn fill_normal(rng: &mut Rng, table: &[f32; 256], out: &mut [f32]) {
    for block in out.chunks_mut(8) {
        let bytes = rng.next_u64().to_le_bytes();
        for (z, &b) in block.iter_mut().zip(&bytes) {
            *z = table[usize::from(b)];
        }
    }
}

/// Moves the red plane of an interleaved f32 RGB image by (dx, dy) px and the blue plane by
/// (-dx, -dy) (bilinear, edges clamped), as a lens's lateral chromatic aberration does.
pub(super) fn chromatic_shift(img: &mut [f32], w: usize, h: usize, dx: f32, dy: f32) {
    if w < 2 || h < 2 || img.len() != 3 * w * h {
        return;
    }
    let src: Vec<f32> = img.to_vec();
    let sample = |c: usize, x: f32, y: f32| -> f32 {
        let x = x.clamp(0.0, (w - 1) as f32);
        let y = y.clamp(0.0, (h - 1) as f32);
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (ax, ay) = (x - x0 as f32, y - y0 as f32);
        let at = |xx: usize, yy: usize| src[3 * (yy * w + xx) + c];
        let top = at(x0, y0) + (at(x1, y0) - at(x0, y0)) * ax;
        let bot = at(x0, y1) + (at(x1, y1) - at(x0, y1)) * ax;
        top + (bot - top) * ay
    };
    for v in 0..h {
        for u in 0..w {
            let o = 3 * (v * w + u);
            // the plane seen at (u, v) comes from (u - d): the image content moves by +d
            img[o] = sample(0, u as f32 - dx, v as f32 - dy);
            img[o + 2] = sample(2, u as f32 + dx, v as f32 + dy);
        }
    }
}
