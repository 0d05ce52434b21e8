//! The pose stage of one detection: which crop pixels become correspondences (SPEC 7), their
//! colour codes decoded with each sign convention of the symmetric axes (SPEC 6), and
//! RANSAC-PnP on each decoding, the best kept (SPEC 8; the decode is
//! [`crate::colorcode::best_pose`]).
//!
//! [`PoseStageParams::default`] is SPEC's (and the paper's) behaviour: the contour pixels on the
//! object, each pixel's own code, the package's RANSAC threshold in image px. The other settings
//! go beyond SPEC, for codes that are not exact (a net's): noise, a bias towards the crop's mean
//! code, errors at the silhouette where a pixel mixes object and background.
//! - [`PointSelection::Foreground`]: every on-object pixel is a candidate (thinned by SPEC 7's
//!   lattices to the point budget), not the contour pixels only.
//! - `interior_margin`: only pixels whose neighbours up to this many crop px away (a square) are
//!   all on the object, i.e. away from the silhouette, where codes are least reliable.
//! - `code_window_radius`: each point whose square window of this radius lies on the object
//!   takes the (trimmed, [`WINDOW_TRIM`]) mean code of the window, taken on the unfolded codes (sign times code on the
//!   symmetric axes), which is the mean of their decoded model points: independent per-pixel
//!   errors shrink by the window's pixel count while a code that varies linearly across the
//!   window keeps its value. Points nearer the silhouette keep their own code (a one-sided
//!   window would pull their codes inwards).
//! - `threshold_crop_px`: the RANSAC inlier threshold in crop px (scaled to image px by the
//!   crop's scale) instead of a fixed number of image px, so a large object seen close gets
//!   the same tolerance in code units as a small one far away.
//! - A [`SurfaceTable`] (built by the caller from the model's mesh) moves each decoded point onto
//!   the model surface (nearest surface point of a grid cell, then onto its tangent plane): a
//!   point that a shrunken or noisy code puts inside or outside the object comes back to the
//!   surface.
//! - `rescale_codes` (with a [`SurfaceTable`]): before decoding, the points' codes are scaled
//!   about their mean code by the factor that puts the decoded points closest to the surface
//!   (a grid search over [`RESCALE_RANGE`], then a golden-section refinement, on at most
//!   [`RESCALE_POINTS`] of the points, distances truncated at 5% of the box's largest side):
//!   undoes a net's shrinkage towards the crop's mean code, which no PnP setting can see (a
//!   scaled point set is a pose at another depth).
//!
//! Allocation-free: the points live in the caller's [`PointBuffers`], the table is borrowed.

use core::fmt;

use crate::colorcode::{ColorCodeSpec, best_pose_with};
use crate::crop::CropTransform;
use crate::estimator::PointBuffers;
use crate::image::{GrayView, PlanarF32View};
use crate::pnp::{CameraIntrinsics, PnpError, PoseEstimate, RansacParams};
use crate::sampling::{
    CC_SYMMETRY_FIRST_CHANNEL, ON_OBJECT_SYMMETRY_THRESHOLD, SamplingError, is_on_object,
    sample_sparse_where,
};

/// Largest `interior_margin` and `code_window_radius` (a 17 x 17 window bounds the time per
/// point).
pub const MAX_WINDOW_RADIUS: usize = 8;

/// Pixels of the largest window.
const WINDOW_CAPACITY: usize = (2 * MAX_WINDOW_RADIUS + 1) * (2 * MAX_WINDOW_RADIUS + 1);

/// A window's code is the mean of its unfolded codes within this distance (code units) of their
/// mean, per channel: a few wild codes (a net's outliers) pull it less.
pub const WINDOW_TRIM: f32 = 0.25;

/// Which crop pixels are candidates for the correspondences.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PointSelection {
    /// SPEC 7: contour pixels on the object.
    Contour,
    /// Every on-object pixel.
    Foreground,
    /// The contour pixels on the object and the interior pixels (those that pass
    /// `interior_margin`, which must then be > 0): the silhouette for the scale, the inside for
    /// averaged codes.
    ContourAndInterior,
}

/// Settings of the pose stage beyond SPEC (see the module doc); [`Default`] is SPEC's.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PoseStageParams {
    /// Candidate pixels.
    pub points: PointSelection,
    /// Candidates need every pixel within this Chebyshev distance (crop px) on the object
    /// (0: no condition; at most [`MAX_WINDOW_RADIUS`]).
    pub interior_margin: usize,
    /// Radius (crop px) of the square whose codes are averaged into the code of each point whose
    /// window is all on the object (0: every pixel's own code; at most [`MAX_WINDOW_RADIUS`]).
    pub code_window_radius: usize,
    /// RANSAC inlier threshold in crop px (> 0), converted to image px per crop; 0 keeps
    /// [`RansacParams::threshold_px`].
    pub threshold_crop_px: f64,
    /// Scale the codes about their mean to fit the surface (needs a [`SurfaceTable`], so
    /// `surface_grid` > 0).
    pub rescale_codes: bool,
    /// Cells per axis of the object's [`SurfaceTable`] that the caller provides (each decoded
    /// own-code point is moved onto the surface); 0: no table, SPEC. At most
    /// [`MAX_SURFACE_GRID`].
    pub surface_grid: usize,
}

/// Largest `surface_grid` (128^3 cells, 24 bytes each: 50 MB per object).
pub const MAX_SURFACE_GRID: usize = 128;

/// Range of the code scale factor that `rescale_codes` searches.
pub const RESCALE_RANGE: (f64, f64) = (0.8, 1.25);

/// The code scale is applied only when it lowers the surface-distance cost at factor 1 by at
/// least this fraction.
pub const RESCALE_MIN_GAIN: f64 = 0.5;

/// Most points the code scale search looks at (evenly strided).
pub const RESCALE_POINTS: usize = 128;

impl Default for PoseStageParams {
    fn default() -> Self {
        Self::spec()
    }
}

impl PoseStageParams {
    /// SPEC 7 and 8 as the paper does them.
    pub const fn spec() -> Self {
        Self {
            points: PointSelection::Contour,
            interior_margin: 0,
            code_window_radius: 0,
            threshold_crop_px: 0.0,
            rescale_codes: false,
            surface_grid: 0,
        }
    }

    /// Checks the ranges; `Err` names the first bad field.
    pub fn validate(&self) -> Result<(), PoseStageError> {
        if self.interior_margin > MAX_WINDOW_RADIUS {
            return Err(PoseStageError::InteriorMargin(self.interior_margin));
        }
        if self.code_window_radius > MAX_WINDOW_RADIUS {
            return Err(PoseStageError::CodeWindow(self.code_window_radius));
        }
        if !(self.threshold_crop_px.is_finite() && self.threshold_crop_px >= 0.0) {
            return Err(PoseStageError::Threshold);
        }
        if self.points == PointSelection::ContourAndInterior && self.interior_margin == 0 {
            return Err(PoseStageError::InteriorMargin(0));
        }
        if self.surface_grid > MAX_SURFACE_GRID {
            return Err(PoseStageError::SurfaceGrid(self.surface_grid));
        }
        if self.rescale_codes && self.surface_grid == 0 {
            return Err(PoseStageError::RescaleWithoutSurface);
        }
        Ok(())
    }

    /// The RANSAC settings for a crop: `ransac` with the threshold of `threshold_crop_px` in
    /// image px when that is set.
    pub fn ransac_for_crop(
        &self,
        ransac: &RansacParams,
        transform: &CropTransform,
    ) -> RansacParams {
        let mut r = *ransac;
        if self.threshold_crop_px > 0.0 && transform.scale > 0.0 {
            r.threshold_px = self.threshold_crop_px / transform.scale;
        }
        r
    }
}

/// Why pose-stage settings or a surface table are invalid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PoseStageError {
    /// `interior_margin` above [`MAX_WINDOW_RADIUS`], or 0 with
    /// [`PointSelection::ContourAndInterior`].
    InteriorMargin(usize),
    /// `code_window_radius` above [`MAX_WINDOW_RADIUS`].
    CodeWindow(usize),
    /// `threshold_crop_px` negative or not finite.
    Threshold,
    /// A surface table's side is 0, its slices are not `side^3` long, or its box is not finite
    /// and positive.
    SurfaceTable,
    /// `surface_grid` above [`MAX_SURFACE_GRID`].
    SurfaceGrid(usize),
    /// `rescale_codes` without a surface table (`surface_grid` 0).
    RescaleWithoutSurface,
}

impl fmt::Display for PoseStageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InteriorMargin(v) => {
                write!(
                    f,
                    "interior margin {v} is above {MAX_WINDOW_RADIUS} px, or 0 with contour-and-interior points"
                )
            }
            Self::CodeWindow(v) => {
                write!(f, "code window radius {v} is above {MAX_WINDOW_RADIUS} px")
            }
            Self::Threshold => write!(f, "crop-px threshold is negative or not finite"),
            Self::SurfaceTable => write!(f, "surface table: bad side, length or box"),
            Self::SurfaceGrid(g) => {
                write!(
                    f,
                    "surface grid {g} is above {MAX_SURFACE_GRID} cells per axis"
                )
            }
            Self::RescaleWithoutSurface => {
                write!(
                    f,
                    "the code rescale needs a surface table (surface grid > 0)"
                )
            }
        }
    }
}

impl core::error::Error for PoseStageError {}

/// A lookup of the model surface near any point of the model's box: a grid of `side^3` cells
/// over the box (model frame, mm), each holding the surface point nearest to its centre and the
/// unit surface normal there (index `(z * side + y) * side + x`).
#[derive(Debug, Clone, Copy)]
pub struct SurfaceTable<'a> {
    box_min: [f64; 3],
    cell: [f64; 3],
    side: usize,
    points: &'a [[f32; 3]],
    normals: &'a [[f32; 3]],
}

impl<'a> SurfaceTable<'a> {
    /// A table over the box `box_min + [0, box_size]` (mm, each size > 0) with `side` cells per
    /// axis; `points` and `normals` hold `side^3` entries.
    pub fn new(
        box_min: [f32; 3],
        box_size: [f32; 3],
        side: usize,
        points: &'a [[f32; 3]],
        normals: &'a [[f32; 3]],
    ) -> Result<Self, PoseStageError> {
        let cells = side.checked_mul(side).and_then(|v| v.checked_mul(side));
        let ok_box = box_min.iter().all(|v| v.is_finite())
            && box_size.iter().all(|v| v.is_finite() && *v > 0.0);
        if side == 0 || cells != Some(points.len()) || normals.len() != points.len() || !ok_box {
            return Err(PoseStageError::SurfaceTable);
        }
        Ok(Self {
            box_min: box_min.map(f64::from),
            cell: box_size.map(|s| f64::from(s) / side as f64),
            side,
            points,
            normals,
        })
    }

    /// Cells per axis.
    pub fn side(&self) -> usize {
        self.side
    }

    /// The centre (mm) of cell `(x, y, z)`.
    pub fn cell_centre(&self, cell: [usize; 3]) -> [f64; 3] {
        [0, 1, 2].map(|i| self.box_min[i] + (cell[i] as f64 + 0.5) * self.cell[i])
    }

    /// `p` (model frame, mm) moved onto the surface: onto the tangent plane of the nearest
    /// surface point of its cell (points outside the box use the nearest cell), at most one
    /// cell diagonal away from that surface point along the plane.
    pub fn snap(&self, p: [f64; 3]) -> [f64; 3] {
        let g = self.side;
        let idx = [0, 1, 2].map(|i| {
            let u = (p[i] - self.box_min[i]) / self.cell[i];
            if u.is_nan() || u <= 0.0 {
                0
            } else if u >= (g - 1) as f64 {
                g - 1
            } else {
                u as usize
            }
        });
        let k = (idx[2] * g + idx[1]) * g + idx[0];
        let (Some(q), Some(n)) = (self.points.get(k), self.normals.get(k)) else {
            return p;
        };
        let q = q.map(f64::from);
        let n = n.map(f64::from);
        let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
        let dn = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
        let mut r = [d[0] - dn * n[0], d[1] - dn * n[1], d[2] - dn * n[2]];
        let len = libm::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
        let diag = libm::sqrt(self.cell.iter().map(|c| c * c).sum::<f64>());
        if len > diag && len > 0.0 {
            r = r.map(|v| v * diag / len);
        }
        [q[0] + r[0], q[1] + r[1], q[2] + r[2]]
    }
}

/// On-object test of crop pixel `(x, y)` (signed coordinates; outside the crop is off).
fn on_object(cc: &PlanarF32View<'_>, x: isize, y: isize) -> bool {
    if x < 0 || y < 0 {
        return false;
    }
    let (x, y) = (x as usize, y as usize);
    let c0 = CC_SYMMETRY_FIRST_CHANNEL;
    match (cc.get(c0, x, y), cc.get(c0 + 1, x, y), cc.get(c0 + 2, x, y)) {
        (Some(a), Some(b), Some(c)) => is_on_object([a, b, c], ON_OBJECT_SYMMETRY_THRESHOLD),
        _ => false,
    }
}

/// True when every pixel within Chebyshev distance `m` of `(x, y)` is on the object.
fn interior(cc: &PlanarF32View<'_>, x: usize, y: usize, m: usize) -> bool {
    let (x, y, m) = (x as isize, y as isize, m as isize);
    (-m..=m).all(|dy| (-m..=m).all(|dx| on_object(cc, x + dx, y + dy)))
}

/// The code and symmetry sign at `(x, y)`: the pixel's own (`r = 0`, or a window of radius `r`
/// that leaves the object), else the mean of the window's unfolded codes, folded again
/// (sign +-1); and whether it is a window mean.
fn window_code(
    cc: &PlanarF32View<'_>,
    spec: &ColorCodeSpec,
    x: usize,
    y: usize,
    r: usize,
) -> ([f32; 3], [f32; 3], bool) {
    let own = |c: usize| cc.get(c, x, y).unwrap_or(f32::NAN);
    if r == 0 || !interior(cc, x, y, r) {
        return ([0, 1, 2].map(own), [3, 4, 5].map(own), false);
    }
    let sym = spec.effective_sym_axes();
    let mut vals = [[0f32; WINDOW_CAPACITY]; 3];
    let mut count = 0usize;
    let (xi, yi, ri) = (x as isize, y as isize, r as isize);
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            // Inside the crop: the window is on the object.
            let (u, v) = ((xi + dx) as usize, (yi + dy) as usize);
            let get = |c: usize| cc.get(c, u, v).unwrap_or(f32::NAN);
            let code = [0, 1, 2].map(get);
            if code.iter().any(|c| c.is_nan()) || count >= WINDOW_CAPACITY {
                continue;
            }
            for i in 0..3 {
                let c = code[i].clamp(0.0, 1.0);
                vals[i][count] = if sym[i] && get(3 + i) < 0.0 { -c } else { c };
            }
            count += 1;
        }
    }
    if count == 0 {
        return ([f32::NAN; 3], [1.0; 3], true);
    }
    // Trimmed mean: the mean of the values within WINDOW_TRIM of the window's mean.
    let mean = [0, 1, 2].map(|i| {
        let v = &vals[i][..count];
        let m = v.iter().map(|&c| f64::from(c)).sum::<f64>() / count as f64;
        let (mut sum, mut k) = (0f64, 0u32);
        for &c in v {
            if libm::fabs(f64::from(c) - m) <= f64::from(WINDOW_TRIM) {
                sum += f64::from(c);
                k += 1;
            }
        }
        if k == 0 { m } else { sum / f64::from(k) }
    });
    let code = mean.map(|v| libm::fabs(v) as f32);
    let sign = mean.map(|v| if v < 0.0 { -1.0 } else { 1.0 });
    (code, sign, true)
}

/// Stage 7: samples the crop's candidates (`params.points`, `params.interior_margin`; budget N,
/// SPEC 7's thinning) and writes each point's crop and image position and its code and
/// symmetry sign (`params.code_window_radius`) into `pts`. Returns the number of points.
pub fn sample_codes<const N: usize>(
    cc_out: &PlanarF32View<'_>,
    crop_contour: &GrayView<'_>,
    transform: &CropTransform,
    spec: &ColorCodeSpec,
    params: &PoseStageParams,
    pts: &mut PointBuffers<N>,
) -> Result<usize, SamplingError> {
    let size = crop_contour.size();
    if cc_out.size() != size {
        return Err(SamplingError::SizeMismatch {
            expected: size,
            actual: cc_out.size(),
        });
    }
    let needed = CC_SYMMETRY_FIRST_CHANNEL + 3;
    if cc_out.channels() < needed {
        return Err(SamplingError::MissingChannels {
            channels: cc_out.channels(),
            needed,
        });
    }
    let m = params.interior_margin.min(MAX_WINDOW_RADIUS);
    let samples = sample_sparse_where::<N>(size, |x, y| {
        let edge = || crop_contour.get(x, y).is_some_and(|c| c != 0);
        let inside = || m == 0 || interior(cc_out, x, y, m);
        on_object(cc_out, x as isize, y as isize)
            && match params.points {
                PointSelection::Contour => edge() && inside(),
                PointSelection::Foreground => inside(),
                PointSelection::ContourAndInterior => edge() || (m > 0 && inside()),
            }
    })?;
    let r = params.code_window_radius.min(MAX_WINDOW_RADIUS);
    let mut n = 0usize;
    for px in samples.pixels() {
        let (x, y) = (usize::from(px.x), usize::from(px.y));
        let q = px.centre();
        let (code, sym, averaged) = window_code(cc_out, spec, x, y, r);
        pts.averaged[n] = averaged;
        pts.crop_px[n] = q;
        pts.image_px[n] = transform.crop_to_image(q);
        pts.code[n] = code;
        pts.sym[n] = sym;
        n += 1;
    }
    pts.len = n;
    Ok(n)
}

/// Stage 8 with `params`: [`best_pose_with`] (the sign-convention decode of [`crate::colorcode`])
/// at the RANSAC threshold of [`PoseStageParams::ransac_for_crop`], with `surface` (the object's table, when
/// `params.surface_grid` > 0) and `params.rescale_codes`. What the estimator and `pose-bench`
/// both call.
#[allow(clippy::too_many_arguments)]
pub fn solve_pose<const N: usize>(
    spec: &ColorCodeSpec,
    params: &PoseStageParams,
    pts: &mut PointBuffers<N>,
    n: usize,
    camera: &CameraIntrinsics,
    ransac: &RansacParams,
    transform: &CropTransform,
    surface: Option<&SurfaceTable<'_>>,
) -> (Result<PoseEstimate, PnpError>, u8) {
    let ransac = params.ransac_for_crop(ransac, transform);
    best_pose_with(spec, pts, n, camera, &ransac, surface, params.rescale_codes)
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::colorcode::{ColorCodeMode, IDENTITY};
    use std::boxed::Box;
    use std::vec;
    use std::vec::Vec;

    const S: usize = 32;

    fn spec() -> ColorCodeSpec {
        ColorCodeSpec {
            mode: ColorCodeMode::Anisotropic,
            r_sym: IDENTITY,
            box_min: [-50.0; 3],
            box_size: [100.0; 3],
            sym_axes: [false; 3],
        }
    }

    /// A crop whose object is the disc of radius 12 px about (16, 16); codes linear in x and y,
    /// 0.5 on channel 2; contour = the disc's boundary pixels.
    fn crop() -> (Vec<f32>, Vec<u8>) {
        let n = S * S;
        let mut p = vec![0f32; 6 * n];
        let mut contour = vec![0u8; n];
        let inside = |x: isize, y: isize| {
            let (dx, dy) = (x as f32 + 0.5 - 16.0, y as f32 + 0.5 - 16.0);
            dx * dx + dy * dy <= 144.0
        };
        for y in 0..S {
            for x in 0..S {
                let i = y * S + x;
                if inside(x as isize, y as isize) {
                    p[i] = x as f32 / S as f32;
                    p[n + i] = y as f32 / S as f32;
                    p[2 * n + i] = 0.5;
                    p[3 * n + i] = 1.0;
                    p[4 * n + i] = 1.0;
                    p[5 * n + i] = 1.0;
                    let (xi, yi) = (x as isize, y as isize);
                    let edge = [(-1, 0), (1, 0), (0, -1), (0, 1)]
                        .iter()
                        .any(|(dx, dy)| !inside(xi + dx, yi + dy));
                    contour[i] = u8::from(edge);
                }
            }
        }
        (p, contour)
    }

    fn transform() -> CropTransform {
        let b = crate::mask::ObjectBox {
            x0: 100,
            y0: 50,
            x1: 164,
            y1: 114,
        };
        CropTransform::new(&b, S, 640, 480).unwrap()
    }

    fn sample(params: &PoseStageParams, planes: &[f32], contour: &[u8]) -> Box<PointBuffers<1000>> {
        let cc = PlanarF32View::packed(planes, 6, S, S).unwrap();
        let c = GrayView::packed(contour, S, S).unwrap();
        let mut pts = Box::new(PointBuffers::<1000>::new());
        sample_codes(&cc, &c, &transform(), &spec(), params, &mut pts).unwrap();
        pts
    }

    #[test]
    fn point_selections() {
        let (p, c) = crop();
        let on = |x: usize, y: usize| p[3 * S * S + y * S + x] > 0.7;
        let edges = c.iter().filter(|&&v| v != 0).count();
        let fg = (0..S * S).filter(|&i| on(i % S, i / S)).count();
        let spec_pts = sample(&PoseStageParams::spec(), &p, &c);
        assert_eq!(spec_pts.len, edges);
        let all = PoseStageParams {
            points: PointSelection::Foreground,
            ..PoseStageParams::spec()
        };
        assert_eq!(sample(&all, &p, &c).len, fg);
        let inner = PoseStageParams {
            interior_margin: 2,
            ..all
        };
        let pts = sample(&inner, &p, &c);
        assert!(pts.len > 0 && pts.len < fg - edges);
        for q in &pts.crop_px[..pts.len] {
            let (x, y) = (q[0] as usize, q[1] as usize);
            for v in y - 2..=y + 2 {
                for u in x - 2..=x + 2 {
                    assert!(on(u, v), "({x}, {y}) is within 2 px of the silhouette");
                }
            }
        }
        let both = PoseStageParams {
            points: PointSelection::ContourAndInterior,
            ..inner
        };
        assert_eq!(sample(&both, &p, &c).len, pts.len + edges);
    }

    #[test]
    fn window_mean_keeps_linear_codes_and_averages_noise_and_outliers() {
        let (mut p, c) = crop();
        let params = PoseStageParams {
            points: PointSelection::Foreground,
            interior_margin: 2,
            code_window_radius: 2,
            ..PoseStageParams::spec()
        };
        let exact = sample(&params, &p, &c);
        for i in 0..exact.len {
            let q = exact.crop_px[i];
            let want = [q[0] as f32 - 0.5, q[1] as f32 - 0.5].map(|v| v / S as f32);
            assert!((exact.code[i][0] - want[0]).abs() < 1e-6);
            assert!((exact.code[i][1] - want[1]).abs() < 1e-6);
            assert!(exact.averaged[i]);
        }
        // Alternating +-0.1 on channel 2 and one wild code: the mean is near 0.5 again.
        let n = S * S;
        for i in 0..n {
            if p[3 * n + i] > 0.7 {
                p[2 * n + i] += if (i / S + i % S).is_multiple_of(2) {
                    0.1
                } else {
                    -0.1
                };
            }
        }
        p[2 * n + 16 * S + 16] = 1.0;
        let noisy = sample(&params, &p, &c);
        for i in 0..noisy.len {
            assert!(
                (noisy.code[i][2] - 0.5).abs() < 0.01,
                "{}",
                noisy.code[i][2]
            );
        }
        // Points within the radius of the silhouette keep their own code.
        let all = sample(
            &PoseStageParams {
                interior_margin: 0,
                ..params
            },
            &p,
            &c,
        );
        assert!(all.averaged[..all.len].iter().any(|a| !a));
    }

    #[test]
    fn settings_are_checked_and_the_crop_threshold_scales() {
        let ok = PoseStageParams::spec();
        assert!(ok.validate().is_ok());
        let bad = [
            PoseStageParams {
                interior_margin: MAX_WINDOW_RADIUS + 1,
                ..ok
            },
            PoseStageParams {
                code_window_radius: MAX_WINDOW_RADIUS + 1,
                ..ok
            },
            PoseStageParams {
                threshold_crop_px: f64::NAN,
                ..ok
            },
            PoseStageParams {
                threshold_crop_px: -1.0,
                ..ok
            },
            PoseStageParams {
                points: PointSelection::ContourAndInterior,
                ..ok
            },
            PoseStageParams {
                surface_grid: MAX_SURFACE_GRID + 1,
                ..ok
            },
            PoseStageParams {
                rescale_codes: true,
                ..ok
            },
        ];
        for b in bad {
            assert!(b.validate().is_err(), "{b:?}");
        }
        let surface = PoseStageParams {
            surface_grid: 64,
            rescale_codes: true,
            ..ok
        };
        assert!(surface.validate().is_ok());
        let t = transform(); // 64 image px -> 32 crop px: 2 image px per crop px
        let r = RansacParams::default();
        assert_eq!(ok.ransac_for_crop(&r, &t).threshold_px, r.threshold_px);
        let crop = PoseStageParams {
            threshold_crop_px: 1.5,
            ..ok
        };
        assert!((crop.ransac_for_crop(&r, &t).threshold_px - 3.0).abs() < 1e-12);
    }

    /// A surface table of the sphere of radius 40 mm (analytic nearest points), 16 cells.
    fn sphere_table() -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
        let g = 16;
        let mut pts = Vec::new();
        let mut nrm = Vec::new();
        for z in 0..g {
            for y in 0..g {
                for x in 0..g {
                    let c = [x, y, z].map(|v| -50.0 + (v as f64 + 0.5) * 100.0 / g as f64);
                    let l = libm::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
                    let u = c.map(|v| v / l);
                    pts.push(u.map(|v| (40.0 * v) as f32));
                    nrm.push(u.map(|v| v as f32));
                }
            }
        }
        (pts, nrm)
    }

    #[test]
    fn surface_table_checks_and_snaps() {
        let (p, n) = sphere_table();
        assert!(SurfaceTable::new([-50.0; 3], [100.0; 3], 15, &p, &n).is_err());
        assert!(SurfaceTable::new([-50.0; 3], [0.0, 100.0, 100.0], 16, &p, &n).is_err());
        assert!(SurfaceTable::new([-50.0; 3], [100.0; 3], 16, &p, &n[1..]).is_err());
        let t = SurfaceTable::new([-50.0; 3], [100.0; 3], 16, &p, &n).unwrap();
        for q in [[36.0, 5.0, -3.0], [0.0, -44.0, 2.0], [20.0, 20.0, 25.0]] {
            let s = t.snap(q);
            let r = libm::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
            assert!((r - 40.0).abs() < 1.0, "{q:?} -> {s:?}");
        }
    }

    /// Points of the sphere seen by a camera at 500 mm, with their exact codes.
    fn sphere_points(pts: &mut PointBuffers<1000>, cam: &CameraIntrinsics) {
        let sp = spec();
        let mut k = 0;
        for i in 0..20 {
            for j in 0..20 {
                let th = core::f64::consts::PI * (0.1 + 0.4 * i as f64 / 19.0);
                let ph = core::f64::consts::TAU * j as f64 / 20.0;
                // the hemisphere facing the camera (z < 0 in the model, camera on -z)
                let x = [
                    40.0 * libm::sin(th) * libm::cos(ph),
                    40.0 * libm::sin(th) * libm::sin(ph),
                    -40.0 * libm::cos(th),
                ];
                let c = [x[0], x[1], x[2] + 500.0];
                pts.image_px[k] = cam.project(c).unwrap();
                pts.code[k] = sp.encode(x.map(|v| v as f32)).code;
                pts.sym[k] = [1.0; 3];
                pts.averaged[k] = false;
                k += 1;
            }
        }
        pts.len = k;
    }

    #[test]
    fn rescaled_codes_undo_a_shrinkage_that_plain_pnp_reads_as_depth() {
        let cam = CameraIntrinsics::new(600.0, 600.0, 320.0, 240.0);
        let (p, n) = sphere_table();
        let t = SurfaceTable::new([-50.0; 3], [100.0; 3], 16, &p, &n).unwrap();
        let ransac = RansacParams::default();
        let run = |shrink: f32, table: Option<&SurfaceTable<'_>>, rescale: bool| {
            let mut pts = Box::new(PointBuffers::<1000>::new());
            sphere_points(&mut pts, &cam);
            let m = pts.len;
            let mean: [f32; 3] =
                [0, 1, 2].map(|i| pts.code[..m].iter().map(|c| c[i]).sum::<f32>() / m as f32);
            for c in &mut pts.code[..m] {
                for i in 0..3 {
                    c[i] = mean[i] + (1.0 - shrink) * (c[i] - mean[i]);
                }
            }
            let (pose, _) = best_pose_with(&spec(), &mut pts, m, &cam, &ransac, table, rescale);
            pose.unwrap().translation_mm[2]
        };
        assert!((run(0.0, None, false) - 500.0).abs() < 0.5);
        let plain = run(0.1, None, false);
        assert!(
            plain < 480.0,
            "a 10% shrinkage moves the sphere closer: {plain}"
        );
        let fixed = run(0.1, Some(&t), true);
        assert!((fixed - 500.0).abs() < 5.0, "rescaled: {fixed}");
        // Exact codes are left alone (the best factor gains nothing over 1).
        let exact = run(0.0, Some(&t), true);
        assert!((exact - 500.0).abs() < 2.0, "exact, rescale on: {exact}");
    }
}
