//! Down-scaling of background photos on load: a separable triangle (tent) filter.
//!
//! Why not `image::imageops::resize`: it was a third of `sccn-synth`'s start-up (0.55 s of CPU
//! for the 20 bundled photos, 12 of them 1280-2560 px wide), walking the image column-wise and
//! rounding through a libm call per sample. This filter has the same kernel (tent of radius one
//! output pixel in source pixels), precomputes the weights once per output column and row, and
//! runs both passes over whole rows. Plain f32 arithmetic in a fixed order: the same bytes on
//! every machine.

/// Per output pixel: the first source index and the normalised tent weights.
struct Taps {
    start: Vec<usize>,
    len: usize,
    weights: Vec<f32>,
}

/// Tent weights mapping `src` samples onto `dst` samples (`dst <= src`, both >= 1).
fn taps(src: usize, dst: usize) -> Taps {
    let scale = src as f64 / dst as f64;
    let radius = scale.max(1.0);
    let len = (2.0 * radius).ceil() as usize + 1;
    let mut start = Vec::with_capacity(dst);
    let mut weights = vec![0.0f32; dst * len];
    for (i, w) in weights.chunks_exact_mut(len).enumerate() {
        let centre = (i as f64 + 0.5) * scale;
        let first = ((centre - radius).floor().max(0.0) as usize).min(src.saturating_sub(len));
        let mut sum = 0.0f64;
        let mut raw = [0.0f64; 64];
        for (t, r) in raw.iter_mut().enumerate().take(len) {
            let x = (first + t) as f64 + 0.5;
            *r = (1.0 - (x - centre).abs() / radius).max(0.0);
            sum += *r;
        }
        for (o, r) in w.iter_mut().zip(raw.iter()) {
            *o = if sum > 0.0 { (r / sum) as f32 } else { 0.0 };
        }
        start.push(first);
    }
    Taps {
        start,
        len,
        weights,
    }
}

/// Resizes packed RGB8 `w x h` px to `nw x nh` px (a down-scale: `nw <= w`, `nh <= h`, both
/// >= 1; up-scales and bad sizes return `None`). Tent filter, rounded half up.
pub fn downscale_rgb8(src: &[u8], w: usize, h: usize, nw: usize, nh: usize) -> Option<Vec<u8>> {
    if nw == 0 || nh == 0 || nw > w || nh > h || src.len() != 3 * w * h {
        return None;
    }
    let (tx, ty) = (taps(w, nw), taps(h, nh));
    // The tap count is bounded by the scale: a photo of over 30x the target is refused rather
    // than overflowing the fixed weight scratch.
    if tx.len > 64 || ty.len > 64 {
        return None;
    }
    // Horizontal pass: h rows of nw pixels (f32, 3 channels).
    let mut mid = vec![0.0f32; 3 * nw * h];
    // Each source row is converted to f32 once (each sample would otherwise be converted once
    // per tap that reads it); the values and the sums are the same.
    let mut row = vec![0.0f32; 3 * w];
    for (src_row, out) in src.chunks_exact(3 * w).zip(mid.chunks_exact_mut(3 * nw)) {
        for (r, &x) in row.iter_mut().zip(src_row) {
            *r = f32::from(x);
        }
        for ((px, &s), wts) in out
            .chunks_exact_mut(3)
            .zip(&tx.start)
            .zip(tx.weights.chunks_exact(tx.len))
        {
            // `taps` keeps every window inside the row.
            let window = row.get(3 * s..3 * (s + tx.len))?;
            let mut acc = [0.0f32; 3];
            for (x, &wt) in window.chunks_exact(3).zip(wts) {
                acc[0] += wt * x[0];
                acc[1] += wt * x[1];
                acc[2] += wt * x[2];
            }
            px.copy_from_slice(&acc);
        }
    }
    // Vertical pass over whole rows.
    let mut out = vec![0u8; 3 * nw * nh];
    let mut acc = vec![0.0f32; 3 * nw];
    for ((dst, &s), wts) in out
        .chunks_exact_mut(3 * nw)
        .zip(&ty.start)
        .zip(ty.weights.chunks_exact(ty.len))
    {
        acc.fill(0.0);
        for (k, &wt) in wts.iter().enumerate() {
            let r = &mid[3 * nw * (s + k)..3 * nw * (s + k + 1)];
            for (a, &x) in acc.iter_mut().zip(r) {
                *a += wt * x;
            }
        }
        for (d, &a) in dst.iter_mut().zip(&acc) {
            // Weights are >= 0 and sum to 1, so a is in [0, 255] up to rounding.
            *d = (a + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_images_stay_constant_and_sizes_are_checked() {
        let src = vec![77u8; 3 * 50 * 31];
        let out = downscale_rgb8(&src, 50, 31, 17, 9).expect("resize");
        assert_eq!(out.len(), 3 * 17 * 9);
        assert!(out.iter().all(|&x| x == 77));
        assert!(downscale_rgb8(&src, 50, 31, 51, 9).is_none());
        assert!(downscale_rgb8(&src, 50, 31, 0, 9).is_none());
        assert!(downscale_rgb8(&src[1..], 50, 31, 17, 9).is_none());
        // Same size is the identity.
        assert_eq!(
            downscale_rgb8(&src, 50, 31, 50, 31).as_deref(),
            Some(&src[..])
        );
    }

    #[test]
    fn agrees_with_the_image_crate_tent_filter() {
        // A smooth pattern plus a hard edge, 2.5x down as for the bundled 2560 px photos.
        let (w, h, nw, nh) = (400usize, 250usize, 160usize, 100usize);
        let mut src = vec![0u8; 3 * w * h];
        for v in 0..h {
            for u in 0..w {
                let o = 3 * (v * w + u);
                src[o] = (u * 255 / w) as u8;
                src[o + 1] = (v * 255 / h) as u8;
                src[o + 2] = if u > 150 && v > 100 { 255 } else { 0 };
            }
        }
        let ours = downscale_rgb8(&src, w, h, nw, nh).expect("resize");
        let img = image::RgbImage::from_raw(w as u32, h as u32, src).expect("image");
        let theirs = image::imageops::resize(
            &img,
            nw as u32,
            nh as u32,
            image::imageops::FilterType::Triangle,
        )
        .into_raw();
        let worst = ours
            .iter()
            .zip(&theirs)
            .map(|(&a, &b)| (i32::from(a) - i32::from(b)).abs())
            .max();
        assert!(worst.is_some_and(|d| d <= 2), "max difference {worst:?}");
    }
}
