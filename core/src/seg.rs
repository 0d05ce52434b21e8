//! The segmentation stage's two ends (SPEC 2): the net's input tensor from the image and its
//! contour map ([`segmentation_input`]), and the softmax of the net's logits
//! ([`softmax_probabilities`]) that the mask (SPEC 3) and crop (SPEC 4) stages read.

use core::fmt;

use crate::image::{GrayView, ImageError, PlanarF32View, PlanarF32ViewMut, Rgb8View};
use crate::mask::MaskError;

/// Why the segmentation input could not be made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum SegInputError {
    /// The downscale is 0 or does not divide the image size.
    Downscale(usize),
    /// The contour map is not the image's size, or the output is too short.
    Image(ImageError),
}

impl From<ImageError> for SegInputError {
    fn from(e: ImageError) -> Self {
        Self::Image(e)
    }
}

impl fmt::Display for SegInputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Downscale(d) => write!(f, "downscale {d} does not divide the image size"),
            Self::Image(e) => write!(f, "{e}"),
        }
    }
}

/// The segmentation net's input (SPEC 2): planes R, G, B as `x / 127.5 - 1` averaged over
/// `d x d` blocks, then the contour map max-pooled over the same blocks; `out` holds
/// `4 x (h / d) x (w / d)` floats.
pub fn segmentation_input(
    rgb: &Rgb8View<'_>,
    contour: &GrayView<'_>,
    d: usize,
    out: &mut [f32],
) -> Result<(), SegInputError> {
    let (w, h) = rgb.size();
    crate::image::ensure_same_size((w, h), contour.size())?;
    if d == 0 || w % d != 0 || h % d != 0 {
        return Err(SegInputError::Downscale(d));
    }
    let (sw, sh) = (w / d, h / d);
    let mut view = PlanarF32ViewMut::packed(out, 4, sw, sh)?;
    // Sum of d x d bytes is exact in u32; one division per value keeps it deterministic.
    let norm = 1.0 / (127.5 * (d * d) as f32);
    for y in 0..sh {
        for x in 0..sw {
            let mut sum = [0u32; 3];
            let mut edge = 0u8;
            for yy in y * d..(y + 1) * d {
                let row = rgb.row(yy);
                let crow = contour.row(yy);
                for xx in x * d..(x + 1) * d {
                    sum[0] += u32::from(row[3 * xx]);
                    sum[1] += u32::from(row[3 * xx + 1]);
                    sum[2] += u32::from(row[3 * xx + 2]);
                    edge = edge.max(crow[xx]);
                }
            }
            for (c, s) in sum.iter().enumerate() {
                view.plane_row_mut(c, y)[x] = *s as f32 * norm - 1.0;
            }
            view.plane_row_mut(3, y)[x] = f32::from(u8::from(edge != 0));
        }
    }
    Ok(())
}

/// Softmax probabilities of K + 1 >= 1 logit planes into `out` (same size and channels), per
/// pixel with the maximum subtracted first (stable; `exp_nonpositive`, channel order fixed), for the
/// crop stage, which samples probabilities. NaN logits give NaN probabilities at that pixel.
pub fn softmax_probabilities(
    logits: &PlanarF32View<'_>,
    out: &mut PlanarF32ViewMut<'_>,
) -> Result<(), MaskError> {
    crate::image::ensure_same_size(logits.size(), out.size())?;
    if logits.channels() != out.channels() {
        return Err(MaskError::ClassOutOfRange {
            class: out.channels(),
            channels: logits.channels(),
        });
    }
    let k = logits.channels();
    let w = logits.width();
    // Row by row in chunks of 64 px (stack buffers for the per-pixel max and sum), so that
    // every plane row is read as a slice.
    const CHUNK: usize = 64;
    for y in 0..logits.height() {
        let mut x0 = 0;
        while x0 < w {
            let x1 = (x0 + CHUNK).min(w);
            let mut m = [f32::NEG_INFINITY; CHUNK];
            let mut sum = [0f32; CHUNK];
            for c in 0..k {
                for (mi, &l) in m.iter_mut().zip(&logits.plane_row(c, y)[x0..x1]) {
                    *mi = mi.max(l);
                }
            }
            // One exp per channel: store it, then divide by the sum.
            for c in 0..k {
                let lr = &logits.plane_row(c, y)[x0..x1];
                let or = &mut out.plane_row_mut(c, y)[x0..x1];
                for (i, (o, &l)) in or.iter_mut().zip(lr).enumerate() {
                    let e = exp_nonpositive(l - m[i]);
                    *o = e;
                    sum[i] += e;
                }
            }
            for c in 0..k {
                for (o, &s) in out.plane_row_mut(c, y)[x0..x1].iter_mut().zip(&sum) {
                    *o /= s;
                }
            }
            x0 = x1;
        }
    }
    Ok(())
}

/// e^x for the x <= 0 of a softmax with its maximum subtracted, f32: Cody-Waite range reduction
/// (x = n ln2 + r) and the Cephes degree-6 polynomial for e^r, separate multiplies and adds (no
/// FMA), so the same bits on every target; within 2 ulp of `libm::expf` (tested). 0 below
/// -87.3 (where e^x leaves the normal range), NaN stays NaN. About 4x faster than `libm::expf`
/// and branch-free, so the softmax loop vectorises; the softmax was most of the mask stage.
#[inline]
pub(crate) fn exp_nonpositive(x: f32) -> f32 {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    const LOWEST: f32 = -87.33;
    let xc = if x > LOWEST { x } else { LOWEST }; // NaN compares false: clamped here, restored below
    let xc = if xc < 0.0 { xc } else { 0.0 };
    // round(xc log2 e) for xc <= 0: truncation of t - 0.5 (as-casts truncate toward zero)
    let n = (xc * LOG2E - 0.5) as i32;
    let nf = n as f32;
    let r = (xc - nf * LN2_HI) - nf * LN2_LO;
    let mut p = 1.987_569_2e-4_f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let y = p * (r * r) + r + 1.0;
    // n in [-126, 0]: 2^n is a normal f32
    let scale = f32::from_bits(((n + 127) as u32) << 23);
    let e = y * scale;
    if x.is_nan() {
        x
    } else if x > LOWEST {
        e
    } else {
        0.0
    }
}

#[cfg(test)]
// Tests may panic on setup failures: that is how a test fails.
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn segmentation_input_averages_and_max_pools() {
        // 4 x 2 image, d = 2: two blocks.
        let rgb: [u8; 24] = [
            0, 10, 255, 2, 10, 255, 100, 0, 0, 200, 0, 0, //
            4, 10, 255, 6, 10, 255, 50, 0, 0, 150, 0, 0,
        ];
        let contour = [0u8, 0, 0, 1, 0, 0, 0, 0];
        let rgb = Rgb8View::packed(&rgb, 4, 2).unwrap();
        let contour = crate::image::GrayView::packed(&contour, 4, 2).unwrap();
        let mut out = [0f32; 8];
        segmentation_input(&rgb, &contour, 2, &mut out).expect("valid");
        // Block 0: R mean 3, G 10, B 255; block 1: R mean 125, G 0, B 0, contour 1.
        let f = |m: f32| m / 127.5 - 1.0;
        assert!((out[0] - f(3.0)).abs() < 1e-6);
        assert!((out[1] - f(125.0)).abs() < 1e-6);
        assert!((out[2] - f(10.0)).abs() < 1e-6);
        assert!((out[4] - 1.0).abs() < 1e-6 && (out[5] + 1.0).abs() < 1e-6);
        assert_eq!(&out[6..], &[0.0, 1.0]);
        let mut short = [0f32; 7];
        assert!(segmentation_input(&rgb, &contour, 2, &mut short).is_err());
    }

    #[test]
    fn exp_nonpositive_is_within_two_ulp_of_libm() {
        let mut worst = 0u32;
        let mut x = 0.0f32;
        while x > -87.3 {
            let (a, b) = (exp_nonpositive(x), libm::expf(x));
            let ulp = (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32;
            worst = worst.max(ulp);
            x -= 0.000_37;
        }
        assert!(worst <= 2, "worst {worst} ulp");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert_eq!(exp_nonpositive(-0.0), 1.0);
        assert_eq!(exp_nonpositive(-100.0), 0.0);
        assert_eq!(exp_nonpositive(f32::NEG_INFINITY), 0.0);
        assert!(exp_nonpositive(f32::NAN).is_nan());
    }
}
