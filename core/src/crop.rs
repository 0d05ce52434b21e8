//! Crop (SPEC 4): cut the object's box out of the image, scale it so that its longer side is `S`
//! crop px, paste it centred in an `S x S` canvas of zeros, and keep the exact affine map back to
//! image px.
//!
//! Geometry (pixel centres at +0.5, SPEC conventions). For a box `[x0, x1) x [y0, y1)` of
//! `w x h` image px:
//! - scale `s = S / max(w, h)` (crop px per image px, f64);
//! - pasted size `pw = round(w s)`, `ph = round(h s)` (clamped to 1..=S; the longer side is `S`);
//! - integer offsets `off_x = (S - pw) / 2`, `off_y = (S - ph) / 2` (integer division, floor:
//!   an odd margin puts the extra pixel on the right / bottom);
//! - crop point `q` (continuous crop px) maps to image point `(q - off) / s + (x0, y0)`, and back
//!   by `(p - (x0, y0)) s + off` ([`CropTransform`]); crop pixel `(i, j)` is the point
//!   `(i + 0.5, j + 0.5)`;
//! - crop pixels with `off_x <= i < off_x + pw` and `off_y <= j < off_y + ph` are sampled, all
//!   others are 0 (every channel of the tensor, the contour crop, and the RGB picture crop).
//!
//! Sampling at image point `p`:
//! - bilinear (RGB and probabilities): at pixel index `p - 0.5` (so a pixel centre reads that
//!   pixel exactly), neighbours clamped to the image (or the probability plane), in f64 with a
//!   fixed operation order, rounded to f32 once at the end;
//! - nearest (contour): the pixel that contains `p`, `floor(p)`, clamped to the image.
//! - Probability planes at the segmentation resolution (downscale `d`) are sampled at `p / d`.
//!
//! How this differs from the paper code: it resizes with torch `F.interpolate(...,
//! mode="bilinear", align_corners=True)`, which maps the first and last pixel centres of the
//! crop onto the first and last pixel centres of the box, i.e. a scale of `(w - 1) / (pw - 1)`
//! per axis. That scale differs between x and y (the crop is no longer a similarity of the image)
//! and is off by half a pixel at the ends against the pixel-centre convention, so the inverse map
//! needed for PnP would be a different, anisotropic affine map. Here the crop is an exact
//! similarity (one `s`, one offset) and points map back with [`CropTransform::crop_to_image`]. The
//! training code must crop the same way (e.g. `grid_sample` with these formulas) so that the net
//! sees the same geometry at both ends.

use core::fmt;

use crate::image::{GrayView, GrayViewMut, ImageError, PlanarF32View, PlanarF32ViewMut, Rgb8View};
use crate::mask::ObjectBox;

/// Default crop side `S` in crop px (SPEC 4, stored with the model).
pub const DEFAULT_CROP_SIZE: usize = 128;

/// Channels of the colour-code net input before the per-object probabilities: R, G, B, contour,
/// target probability.
pub const CROP_BASE_CHANNELS: usize = 5;

/// Why a crop could not be made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum CropError {
    /// The crop size `S` is 0.
    ZeroCropSize,
    /// The box holds no pixel.
    EmptyBox(ObjectBox),
    /// The box reaches outside the image.
    BoxOutsideImage {
        /// The box.
        bbox: ObjectBox,
        /// Image (width, height) in px.
        image: (usize, usize),
    },
    /// The probability downscale is 0.
    ZeroDownscale,
    /// The output tensor has the wrong channel count (`5 + objects`).
    ChannelCount {
        /// Channels needed.
        expected: usize,
        /// Channels given.
        actual: usize,
    },
    /// A probability channel index is not a plane of the probabilities.
    ChannelOutOfRange {
        /// Channel asked for.
        channel: usize,
        /// Planes present.
        channels: usize,
    },
    /// The RGB picture output is shorter than `S x S x 3` bytes.
    OutputTooSmall {
        /// Bytes given.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// Mismatched image or plane sizes.
    Image(ImageError),
}

impl fmt::Display for CropError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ZeroCropSize => write!(f, "crop size is 0"),
            Self::EmptyBox(b) => {
                write!(f, "box ({}, {})..({}, {}) is empty", b.x0, b.y0, b.x1, b.y1)
            }
            Self::BoxOutsideImage { bbox: b, image } => write!(
                f,
                "box ({}, {})..({}, {}) reaches outside the {}x{} image",
                b.x0, b.y0, b.x1, b.y1, image.0, image.1
            ),
            Self::ZeroDownscale => write!(f, "probability downscale is 0"),
            Self::ChannelCount { expected, actual } => {
                write!(f, "crop tensor has {actual} channels, expected {expected}")
            }
            Self::ChannelOutOfRange { channel, channels } => {
                write!(f, "probability channel {channel} is not one of {channels}")
            }
            Self::OutputTooSmall { len, needed } => {
                write!(f, "RGB crop output holds {len} bytes, needs {needed}")
            }
            Self::Image(e) => write!(f, "{e}"),
        }
    }
}

impl core::error::Error for CropError {}

impl From<ImageError> for CropError {
    fn from(e: ImageError) -> Self {
        Self::Image(e)
    }
}

/// Parameters of the crop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CropParams {
    /// Side `S` of the square crop in crop px (>= 1). Default [`DEFAULT_CROP_SIZE`] (128).
    pub size: usize,
}

impl Default for CropParams {
    fn default() -> Self {
        Self {
            size: DEFAULT_CROP_SIZE,
        }
    }
}

/// The similarity between crop px and image px (continuous coordinates, pixel centres at +0.5).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CropTransform {
    /// Box origin in image px.
    pub origin: [f64; 2],
    /// Crop px per image px (`S / max(w, h)`).
    pub scale: f64,
    /// Offset of the pasted area in the canvas, crop px (whole numbers).
    pub offset: [f64; 2],
    /// Crop side `S` in crop px.
    pub size: usize,
    /// Pasted area (width, height) in crop px; pixels `offset..offset + pasted` are sampled.
    pub pasted: [usize; 2],
}

impl CropTransform {
    /// The transform of `bbox` (image px, inside a `image_width x image_height` image) into an
    /// `size x size` crop.
    pub fn new(
        bbox: &ObjectBox,
        size: usize,
        image_width: usize,
        image_height: usize,
    ) -> Result<Self, CropError> {
        if size == 0 {
            return Err(CropError::ZeroCropSize);
        }
        if bbox.is_empty() {
            return Err(CropError::EmptyBox(*bbox));
        }
        if bbox.x1 as usize > image_width || bbox.y1 as usize > image_height {
            return Err(CropError::BoxOutsideImage {
                bbox: *bbox,
                image: (image_width, image_height),
            });
        }
        let (w, h) = (f64::from(bbox.width()), f64::from(bbox.height()));
        let s = size as f64 / if w > h { w } else { h };
        let side = |v: f64| (libm::round(v * s) as usize).clamp(1, size);
        let (pw, ph) = (side(w), side(h));
        Ok(Self {
            origin: [f64::from(bbox.x0), f64::from(bbox.y0)],
            scale: s,
            offset: [((size - pw) / 2) as f64, ((size - ph) / 2) as f64],
            size,
            pasted: [pw, ph],
        })
    }

    /// Crop point (crop px) to image point (image px).
    pub fn crop_to_image(&self, q: [f64; 2]) -> [f64; 2] {
        [
            (q[0] - self.offset[0]) / self.scale + self.origin[0],
            (q[1] - self.offset[1]) / self.scale + self.origin[1],
        ]
    }

    /// Image point (image px) to crop point (crop px); the inverse of [`Self::crop_to_image`].
    pub fn image_to_crop(&self, p: [f64; 2]) -> [f64; 2] {
        [
            (p[0] - self.origin[0]) * self.scale + self.offset[0],
            (p[1] - self.origin[1]) * self.scale + self.offset[1],
        ]
    }

    /// Image point of the centre of crop pixel `(i, j)`.
    pub fn pixel_centre_to_image(&self, i: usize, j: usize) -> [f64; 2] {
        self.crop_to_image([i as f64 + 0.5, j as f64 + 0.5])
    }

    /// True when crop pixel `(i, j)` lies in the pasted area (is sampled, not padding).
    pub fn is_pasted(&self, i: usize, j: usize) -> bool {
        let (ox, oy) = (self.offset[0] as usize, self.offset[1] as usize);
        i >= ox && i < ox + self.pasted[0] && j >= oy && j < oy + self.pasted[1]
    }
}

/// What the crop reads: the full-resolution image and contours, and the probability planes.
#[derive(Debug, Clone, Copy)]
pub struct CropSources<'a> {
    /// Camera image, full resolution.
    pub rgb: Rgb8View<'a>,
    /// Contour map, same size as `rgb`; nonzero = contour.
    pub contour: GrayView<'a>,
    /// Probability planes (e.g. from [`crate::seg::softmax_probabilities`]), at
    /// `ceil(image / prob_downscale)`.
    pub probabilities: PlanarF32View<'a>,
    /// Image px per probability px (1 or the segmentation net's downscale, >= 1).
    pub prob_downscale: usize,
    /// Plane of the target object's probability (tensor channel 4).
    pub target: usize,
    /// Planes appended as tensor channels 5.. (every object's probability in the multi-object
    /// layout; empty for one object).
    pub objects: &'a [usize],
}

/// Clamped bilinear sample position along one axis: indices and the weight of the second.
#[derive(Clone, Copy)]
struct Tap {
    i0: usize,
    i1: usize,
    a: f64,
}

fn tap(u: f64, len: usize) -> Tap {
    // u is a pixel index (pixel centre at integer u); clamp neighbours into 0..len.
    let f = libm::floor(u);
    let a = u - f;
    let last = (len - 1) as f64;
    let clamp = |v: f64| {
        if v <= 0.0 {
            0
        } else if v >= last {
            len - 1
        } else {
            v as usize
        }
    };
    Tap {
        i0: clamp(f),
        i1: clamp(f + 1.0),
        a,
    }
}

fn nearest(p: f64, len: usize) -> usize {
    let f = libm::floor(p);
    if f <= 0.0 {
        0
    } else if f >= (len - 1) as f64 {
        len - 1
    } else {
        f as usize
    }
}

#[inline]
fn lerp2(p00: f64, p10: f64, p01: f64, p11: f64, tx: Tap, ty: Tap) -> f64 {
    let top = p00 * (1.0 - tx.a) + p10 * tx.a;
    let bot = p01 * (1.0 - tx.a) + p11 * tx.a;
    top * (1.0 - ty.a) + bot * ty.a
}

/// Crops `bbox` for the colour-code net (SPEC 4, 5): writes the net's input `tensor`
/// (`S x S`, `5 + objects.len()` channels: R, G, B as `x / 127.5 - 1`, contour 0/1, target
/// probability, then each `objects` probability), optionally the contour crop (`S x S`, 0/1,
/// nearest) for the sampler and an RGB8 crop (`S x S x 3` bytes, packed, rounded) for pictures.
/// Padding is 0 everywhere (mid grey in the tensor's RGB, black in the RGB8 crop).
/// Returns the crop-to-image transform.
pub fn crop_for_colorcode(
    src: &CropSources<'_>,
    bbox: &ObjectBox,
    params: &CropParams,
    tensor: &mut PlanarF32ViewMut<'_>,
    mut contour_out: Option<&mut GrayViewMut<'_>>,
    mut rgb_out: Option<&mut [u8]>,
) -> Result<CropTransform, CropError> {
    let (iw, ih) = src.rgb.size();
    crate::image::ensure_same_size((iw, ih), src.contour.size())?;
    if src.prob_downscale == 0 {
        return Err(CropError::ZeroDownscale);
    }
    let d = src.prob_downscale;
    crate::image::ensure_same_size((iw.div_ceil(d), ih.div_ceil(d)), src.probabilities.size())?;
    let planes = src.probabilities.channels();
    for &c in core::iter::once(&src.target).chain(src.objects) {
        if c >= planes {
            return Err(CropError::ChannelOutOfRange {
                channel: c,
                channels: planes,
            });
        }
    }
    let t = CropTransform::new(bbox, params.size, iw, ih)?;
    let size = params.size;
    crate::image::ensure_same_size((size, size), tensor.size())?;
    let expected = CROP_BASE_CHANNELS + src.objects.len();
    if tensor.channels() != expected {
        return Err(CropError::ChannelCount {
            expected,
            actual: tensor.channels(),
        });
    }
    if let Some(c) = contour_out.as_deref() {
        crate::image::ensure_same_size((size, size), c.size())?;
    }
    if let Some(r) = rgb_out.as_deref() {
        let needed = size * size * 3;
        if r.len() < needed {
            return Err(CropError::OutputTooSmall {
                len: r.len(),
                needed,
            });
        }
    }

    tensor.fill(0.0);
    if let Some(c) = contour_out.as_deref_mut() {
        c.fill(0);
    }
    if let Some(r) = rgb_out.as_deref_mut() {
        r[..size * size * 3].fill(0);
    }
    let (pw, ph) = (src.probabilities.width(), src.probabilities.height());
    let (ox, oy) = (t.offset[0] as usize, t.offset[1] as usize);
    let df = d as f64;
    for j in oy..oy + t.pasted[1] {
        let y = t.crop_to_image([0.0, j as f64 + 0.5])[1];
        let ty = tap(y - 0.5, ih);
        let tpy = tap(y / df - 0.5, ph);
        let ny = nearest(y, ih);
        let (r0, r1) = (src.rgb.row(ty.i0), src.rgb.row(ty.i1));
        let crow = src.contour.row(ny);
        for i in ox..ox + t.pasted[0] {
            let x = t.crop_to_image([i as f64 + 0.5, 0.0])[0];
            let tx = tap(x - 0.5, iw);
            let tpx = tap(x / df - 0.5, pw);
            for c in 0..3 {
                let v = lerp2(
                    f64::from(r0[3 * tx.i0 + c]),
                    f64::from(r0[3 * tx.i1 + c]),
                    f64::from(r1[3 * tx.i0 + c]),
                    f64::from(r1[3 * tx.i1 + c]),
                    tx,
                    ty,
                );
                tensor.plane_row_mut(c, j)[i] = (v / 127.5 - 1.0) as f32;
                if let Some(r) = rgb_out.as_deref_mut() {
                    r[(j * size + i) * 3 + c] = libm::round(v) as u8;
                }
            }
            let edge = u8::from(crow[nearest(x, iw)] != 0);
            tensor.plane_row_mut(3, j)[i] = f32::from(edge);
            if let Some(c) = contour_out.as_deref_mut() {
                c.row_mut(j)[i] = edge;
            }
            for (k, &ch) in core::iter::once(&src.target).chain(src.objects).enumerate() {
                let p0 = src.probabilities.plane_row(ch, tpy.i0);
                let p1 = src.probabilities.plane_row(ch, tpy.i1);
                let v = lerp2(
                    f64::from(p0[tpx.i0]),
                    f64::from(p0[tpx.i1]),
                    f64::from(p1[tpx.i0]),
                    f64::from(p1[tpx.i1]),
                    tpx,
                    tpy,
                );
                tensor.plane_row_mut(4 + k, j)[i] = v as f32;
            }
        }
    }
    Ok(t)
}

#[cfg(test)]
// Tests may panic on setup failures: that is how a test fails.
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    // The crop of an image (known features, bad inputs, goldens against a slow reference) is
    // tested in tests/tests/golden_crop.rs, beside its test scene.
    use super::*;

    #[test]
    fn transform_is_an_exact_inverse_pair() {
        let t = CropTransform::new(
            &ObjectBox {
                x0: 123,
                y0: 45,
                x1: 311,
                y1: 170,
            },
            128,
            640,
            480,
        )
        .expect("t");
        assert_eq!(t.pasted, [128, 85]);
        assert_eq!(t.offset, [0.0, 21.0]);
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..1000 {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let p = [
                (seed % 64_000) as f64 / 100.0,
                ((seed >> 20) % 48_000) as f64 / 100.0,
            ];
            let q = t.image_to_crop(p);
            let back = t.crop_to_image(q);
            assert!((back[0] - p[0]).abs() < 1e-9 && (back[1] - p[1]).abs() < 1e-9);
            let fwd = t.image_to_crop(t.crop_to_image(p));
            assert!((fwd[0] - p[0]).abs() < 1e-9 && (fwd[1] - p[1]).abs() < 1e-9);
        }
        // Box corners map to the pasted area's corners.
        let c = t.image_to_crop([123.0, 45.0]);
        assert!((c[0] - 0.0).abs() < 1e-12 && (c[1] - 21.0).abs() < 1e-12);
        let c = t.image_to_crop([311.0, 170.0]);
        assert!(
            (c[0] - 128.0).abs() < 1e-9 && (c[1] - (21.0 + 125.0 * 128.0 / 188.0)).abs() < 1e-9
        );
    }
}
