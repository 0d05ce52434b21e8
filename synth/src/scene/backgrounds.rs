//! Backgrounds (f32 RGB in [0, 255]): random photo crops and procedural patterns, also the
//! source of the table layout's textures.

use super::Photo;
use crate::rng::Rng;

pub(super) fn random_color(rng: &mut Rng) -> [f32; 3] {
    [
        rng.range_f32(0.0, 255.0),
        rng.range_f32(0.0, 255.0),
        rng.range_f32(0.0, 255.0),
    ]
}

crate::cpu::avx2_or_baseline! {
/// A random crop of a photo (random scale and flip), bilinearly resized to the image and
/// appended to `out` (row by row: the image is written once, never cleared first).
#[inline(never)]
pub(crate) fn photo_background(rng: &mut Rng, photo: &Photo, w: usize, h: usize, out: &mut Vec<f32>) {
    let (iw, ih) = (photo.width as f64, photo.height as f64);
    let full = iw.min(ih * w as f64 / h as f64);
    let cw = full * rng.range(0.35, 1.0);
    let ch = cw * h as f64 / w as f64;
    let x0 = rng.range(0.0, (iw - cw).max(0.0));
    let y0 = rng.range(0.0, (ih - ch).max(0.0));
    let flip = rng.chance(0.5);
    let sx = (cw / w as f64) as f32;
    let sy = (ch / h as f64) as f32;
    let (x0, y0) = (x0 as f32, y0 as f32);
    let maxx = (photo.width - 1) as f32;
    let maxy = (photo.height - 1) as f32;
    // Per output column: the two source columns (pixels) and the weight.
    let cols: Vec<(usize, usize, f32)> = (0..w)
        .map(|u| {
            let uu = if flip { w - 1 - u } else { u };
            let fx = (x0 + (uu as f32 + 0.5) * sx - 0.5).clamp(0.0, maxx);
            let xi = fx as usize;
            let ax = fx - xi as f32;
            let xj = (xi + 1).min(photo.width - 1);
            (xi, xj, ax)
        })
        .collect();
    let stride = 3 * photo.width;
    // Source row y interpolated horizontally at every output column: a + (b - a) * ax. Output
    // rows mostly share source rows with their neighbours, so the last two are kept.
    let horizontal = |y: usize, out: &mut [f32]| {
        let Some(r) = photo.data.get(y * stride..(y + 1) * stride) else {
            return;
        };
        // the row as pixels: one bounds check per source pixel instead of per slice
        let (px, _) = r.as_chunks::<3>();
        for (o, &(xi, xj, ax)) in out.chunks_exact_mut(3).zip(&cols) {
            let (Some(p), Some(q)) = (px.get(xi), px.get(xj)) else {
                continue;
            };
            for c in 0..3 {
                let (a, b) = (f32::from(p[c]), f32::from(q[c]));
                o[c] = a + (b - a) * ax;
            }
        }
    };
    let mut cache: [(usize, Vec<f32>); 2] = [
        (usize::MAX, vec![0.0; 3 * w]),
        (usize::MAX, vec![0.0; 3 * w]),
    ];
    for v in 0..h {
        let fy = (y0 + (v as f32 + 0.5) * sy - 0.5).clamp(0.0, maxy);
        let yi = fy as usize;
        let ay = fy - yi as f32;
        let yj = (yi + 1).min(photo.height - 1);
        let slot = |cache: &[(usize, Vec<f32>); 2], y: usize| cache.iter().position(|c| c.0 == y);
        let ki = slot(&cache, yi).unwrap_or_else(|| {
            let k = usize::from(cache[0].0 == yj);
            horizontal(yi, &mut cache[k].1);
            cache[k].0 = yi;
            k
        });
        let kj = slot(&cache, yj).unwrap_or_else(|| {
            let k = 1 - ki;
            horizontal(yj, &mut cache[k].1);
            cache[k].0 = yj;
            k
        });
        let (top, bot) = (&cache[ki].1, &cache[kj].1);
        out.extend(top.iter().zip(bot).map(|(&t, &b)| t + (b - t) * ay));
    }
}}

/// Smooth value noise: random colours on a coarse grid, bilinearly upsampled, added to `out`
/// with weight `amp` (centred on 0 when `centred`).
#[inline(never)]
fn value_noise(
    rng: &mut Rng,
    cells: usize,
    amp: f32,
    centred: bool,
    w: usize,
    h: usize,
    out: &mut [f32],
) {
    let gw = cells + 2;
    let gh = cells * h / w + 3;
    let grid: Vec<[f32; 3]> = (0..gw * gh).map(|_| random_color(rng)).collect();
    let scale = cells as f32 / w as f32;
    let off = if centred { 127.5 } else { 0.0 };
    // Per column: grid cell and weight (the same for every row).
    let cols: Vec<(usize, f32)> = (0..w)
        .map(|u| {
            let gx = u as f32 * scale;
            let xi = (gx as usize).min(gw - 2);
            (xi, gx - xi as f32)
        })
        .collect();
    // Grid row y interpolated horizontally at every column: a + (b - a) * ax (kept while the
    // output rows stay in one grid cell).
    let horizontal = |y: usize, out: &mut [f32]| {
        let Some(g) = grid.get(y * gw..(y + 1) * gw) else {
            return;
        };
        for (o, &(xi, ax)) in out.chunks_exact_mut(3).zip(&cols) {
            let (a3, b3) = (g[xi], g[xi + 1]);
            for c in 0..3 {
                o[c] = a3[c] + (b3[c] - a3[c]) * ax;
            }
        }
    };
    let (mut top, mut bot) = (vec![0.0f32; 3 * w], vec![0.0f32; 3 * w]);
    let mut cached = usize::MAX;
    for (v, orow) in out.chunks_exact_mut(3 * w).enumerate().take(h) {
        let gy = v as f32 * scale;
        let yi = (gy as usize).min(gh - 2);
        let ay = gy - yi as f32;
        if yi != cached {
            horizontal(yi, &mut top);
            horizontal(yi + 1, &mut bot);
            cached = yi;
        }
        for ((o, &t), &b) in orow.iter_mut().zip(&top).zip(&bot) {
            *o += amp * (t + (b - t) * ay - off);
        }
    }
}

/// `libm::floorf(x) as i64` for every f32 (NaN gives 0, out-of-range values saturate like the
/// cast): the truncating cast, one less for negative non-integers; no call into the software
/// `floorf`.
#[inline]
pub(super) fn floor_i64(x: f32) -> i64 {
    let t = x as i64;
    if (t as f32) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// A procedural background (value noise, gradient, stripes, checkers or flat colour with noise)
/// over `out`, which must arrive all zero (3 floats per pixel).
#[inline(never)]
pub(crate) fn procedural_background(rng: &mut Rng, w: usize, h: usize, out: &mut [f32]) {
    let kind = rng.below(5);
    let c0 = random_color(rng);
    let c1 = random_color(rng);
    match kind {
        0 => {
            // `out` arrives zeroed (render_image); the two layers are added to it.
            let cells = 2 + rng.below(40);
            value_noise(rng, cells, 0.75, false, w, h, out);
            let fine = (cells * 4).min(w / 2);
            value_noise(rng, fine, 0.25, false, w, h, out);
        }
        1..=3 => {
            let ang = rng.range_f32(0.0, core::f32::consts::TAU);
            let (ca, sa) = (libm::cosf(ang), libm::sinf(ang));
            let period = rng.range_f32(6.0, 90.0);
            let span = (w as f32) * ca.abs() + (h as f32) * sa.abs();
            for v in 0..h {
                for u in 0..w {
                    let p = u as f32 * ca + v as f32 * sa;
                    let q = -(u as f32) * sa + v as f32 * ca;
                    let t = match kind {
                        1 => (p / span + 0.5).clamp(0.0, 1.0),
                        2 => floor_i64(p / period).rem_euclid(2) as f32,
                        _ => ((floor_i64(p / period) + floor_i64(q / period)).rem_euclid(2)) as f32,
                    };
                    let o = 3 * (v * w + u);
                    for c in 0..3 {
                        out[o + c] = c0[c] + (c1[c] - c0[c]) * t;
                    }
                }
            }
            if rng.chance(0.5) {
                let cells = 8 + rng.below(32);
                value_noise(rng, cells, 0.3, true, w, h, out);
            }
        }
        _ => {
            for px in out.chunks_exact_mut(3) {
                px.copy_from_slice(&c0);
            }
            let cells = 2 + rng.below(8);
            value_noise(rng, cells, 0.2, true, w, h, out);
        }
    }
}
