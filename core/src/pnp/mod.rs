//! Pose from 2D-3D correspondences (SPEC 8): RANSAC over minimal solutions (Lambda Twist P3P or
//! EPnP), MSAC scoring, local optimisation, an optional EPnP refit on the inliers and a final
//! Levenberg-Marquardt refinement of the reprojection error (on a gathered point subset of
//! bounded size, then one Gauss-Newton step on all points).
//!
//! Units and conventions: image points in px (continuous coordinates, in the caller's pixel
//! convention; SPEC puts pixel centres at +0.5), model points in mm, pinhole K without
//! distortion, and poses `x_cam = R x_model + t` with `R` row-major and `t` in mm (BOP).
//!
//! Everything is f64, allocation-free (no buffer grows with N: EPnP accumulates MᵀM in one pass,
//! inlier sets are re-derived from a pose instead of being stored, LM subsets live in a fixed
//! stack buffer of at most 256 points, about 14 KB of stack in all with the index lists the
//! scoring passes collect them into) and deterministic: the PRNG is
//! splitmix64 seeded from [`RansacParams::seed`], the maths is plain f64 with `libm`, and all
//! loops run in a fixed order, so the same input gives the same bits on every machine. The
//! scoring and normal-equations passes run on SSE2 / NEON (two points at a time), or on AVX2
//! (four) where an x86_64 CPU has it ([`cpu`]); all of them give the plain code's bits.
//!
//! Entry points: [`solve_pnp_ransac`] (robust, the one the pipeline calls), [`solve_epnp`]
//! (all points, no outliers), [`solve_p3p`] (three points, up to four poses) and
//! [`refine_pose`] (LM from a given pose).

// NaN-safe negated comparisons (`!(x > 0.0)` is true for NaN) are deliberate throughout, and
// index loops mirror the matrix formulas they implement.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod cpu;
mod epnp;
mod linalg;
mod p3p;
mod ransac;
mod refine;
mod rng;
mod score;

pub use ransac::solve_pnp_ransac;
pub use rng::SplitMix64;

use core::fmt;

/// Pinhole intrinsics in px: `u = fx·X/Z + cx`, `v = fy·Y/Z + cy`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CameraIntrinsics {
    /// Focal length along x (px, > 0).
    pub fx: f64,
    /// Focal length along y (px, > 0).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
}

impl CameraIntrinsics {
    /// Intrinsics from the four numbers (px).
    pub const fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self { fx, fy, cx, cy }
    }

    /// Projection of a camera-frame point (mm) to px; `None` when it is not in front of the
    /// camera (Z <= 0).
    pub fn project(&self, x_cam: [f64; 3]) -> Option<[f64; 2]> {
        if x_cam[2] > score::MIN_DEPTH_MM {
            let iz = 1.0 / x_cam[2];
            Some([
                self.fx * x_cam[0] * iz + self.cx,
                self.fy * x_cam[1] * iz + self.cy,
            ])
        } else {
            None
        }
    }

    fn is_valid(&self) -> bool {
        self.fx.is_finite()
            && self.fy.is_finite()
            && self.cx.is_finite()
            && self.cy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0
    }
}

/// A rigid pose, model -> camera: `x_cam = rotation · x_model + translation_mm`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Pose {
    /// Rotation, row-major, model -> camera (orthonormal, det +1).
    pub rotation: [[f64; 3]; 3],
    /// Translation (mm).
    pub translation_mm: [f64; 3],
}

impl Pose {
    /// The identity pose.
    pub const IDENTITY: Pose = Pose {
        rotation: linalg::IDENTITY3,
        translation_mm: [0.0; 3],
    };

    /// Camera-frame position (mm) of a model point (mm).
    pub fn transform(&self, x_model: [f64; 3]) -> [f64; 3] {
        linalg::add(
            linalg::mat_vec(&self.rotation, x_model),
            self.translation_mm,
        )
    }
}

/// Result of a pose solve.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PoseEstimate {
    /// Rotation, row-major, model -> camera.
    pub rotation: [[f64; 3]; 3],
    /// Translation (mm).
    pub translation_mm: [f64; 3],
    /// Number of correspondences with reprojection error under the threshold (all of them for
    /// [`solve_epnp`]).
    pub inliers: usize,
    /// RMS reprojection error over the inliers (px).
    pub rms_px: f64,
    /// RANSAC iterations run (0 for the non-robust solvers).
    pub iterations: u32,
}

impl PoseEstimate {
    /// The pose alone.
    pub fn pose(&self) -> Pose {
        Pose {
            rotation: self.rotation,
            translation_mm: self.translation_mm,
        }
    }
}

/// Minimal solver used for the RANSAC hypotheses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum MinimalSolver {
    /// EPnP on [`RansacParams::epnp_sample_size`] points (OpenCV's `solvePnPRansac` kernel).
    Epnp,
    /// Lambda Twist P3P on 3 points (up to 4 hypotheses per sample; PoseLib's choice).
    P3p,
}

/// RANSAC settings.
///
/// [`Default`] is the robust setting measured in `benches/README.md`: P3P samples, 3 LM steps
/// of local optimisation per new best (and per sample that explains 2 more points within the
/// stop band than the best pose), 3 px, ≤ 1000 iterations, confidence 0.99, adaptive stop
/// counting inliers within 2 × the threshold, at least 5 inliers, final Cauchy-weighted LM
/// (≤ 5 steps) on the points within 3 × the threshold; every LM on at most 80 gathered points, then one
/// Gauss-Newton step on all; no EPnP refit (after the local optimisation it never changed an ADD outcome on the reference
/// cases and cost 40-60% of the time at small N). [`RansacParams::opencv_parity`]
/// mirrors what the SCCN paper's code gets from OpenCV's `solvePnPRansac` defaults. The shipped
/// product takes `threshold_px`, `max_iterations`, `confidence` and `seed` from the model
/// package's manifest.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct RansacParams {
    /// Inlier threshold on the reprojection error (px, > 0).
    pub threshold_px: f64,
    /// Confidence of the adaptive stop, in (0, 1).
    pub confidence: f64,
    /// Hard cap on iterations (>= 1); bounds the worst-case time.
    pub max_iterations: u32,
    /// Iterations run even when the adaptive stop says fewer suffice (a planar model gets at
    /// least 3: planar PnP has two minima, and one sample can start in the wrong one).
    pub min_iterations: u32,
    /// PRNG seed: the same seed gives the same bits.
    pub seed: u64,
    /// Minimal solver of the hypotheses.
    pub solver: MinimalSolver,
    /// Sample size with [`MinimalSolver::Epnp`], 4..=8 (OpenCV uses 5).
    pub epnp_sample_size: usize,
    /// LM steps of the local optimisation run whenever a new best hypothesis is found (0: off).
    pub local_optimization_iterations: u32,
    /// Whether the final inliers are re-fitted with EPnP before the last refinement (the refit is
    /// kept only if it lowers the MSAC cost).
    pub epnp_refit: bool,
    /// LM steps of the final refinement (0: off).
    pub refine_iterations: u32,
    /// The final refinement uses the points with error under `refine_cutoff_factor ×
    /// threshold_px` (> 0).
    pub refine_cutoff_factor: f64,
    /// Cauchy scale of the final refinement as a multiple of `threshold_px` (ρ(r²) =
    /// c²·ln(1 + r²/c²)); 0 gives plain least squares on the points under the cutoff.
    pub refine_cauchy_factor: f64,
    /// The adaptive stop estimates the inlier ratio of the best (locally optimised) pose from
    /// the points within `stop_band_factor × threshold_px` (>= 1; 1 is the textbook rule).
    /// With noise of the order of the threshold, the textbook count treats a third of the true
    /// inliers as outliers and runs 3-7x the iterations for no gain in accuracy: that was the
    /// whole p99 tail (benches/LOG.md, PnP).
    pub stop_band_factor: f64,
    /// Upper bound on the points each LM step of the local optimisation and of the final
    /// refinement looks at (0: all; at most 256, larger values count as 256). With more points
    /// than this, an even spread of at most this many of the points within the refinement
    /// cutoff of the pose (deterministic; the final refinement's within twice that) is
    /// collected during a scoring pass, and LM runs on them; the final
    /// refinement then takes one Gauss-Newton step over all points. The hypotheses are still
    /// scored, and the final inliers counted, over all points. Pose precision grows only as √N
    /// while LM time grows as N (benches/LOG.md, PnP: the trade measured on the cases).
    pub refine_max_points: usize,
    /// Fewest inliers (error under `threshold_px`) a returned pose explains; fewer give
    /// [`PnpError::NoConsensus`] (values under the minimal solver's 4 points count as 4; with
    /// fewer points than this, all of them must be explained). It also caps the search: it
    /// ends once the adaptive stop says that a pose explaining this many points would have been
    /// sampled (at `confidence`; with 16 points, 5 caps it at 149 samples). Why 5: on the
    /// reference cases the poses with 4 or 5 inliers were wrong, and the searches that ended on
    /// 4 of 16 ran the longest (benches/LOG.md, PnP, "`min_inliers`").
    pub min_inliers: usize,
    /// Whether a sample whose pose does not beat the best cost is optimised anyway (with
    /// `local_optimization_iterations` > 0) when it explains more points in the stop band
    /// (`stop_band_factor × threshold_px`) than the best pose, by at least 2, counted over the
    /// points its scoring pass looked at before it stopped. Why: with noise of the order of the
    /// threshold, a minimal pose of the right basin often costs more than an optimised wrong
    /// pose, so without it the search stays in the wrong basin and the adaptive stop, fed by the
    /// wrong pose's few inliers, runs on (benches/LOG.md, PnP, "`support_lo`").
    pub support_lo: bool,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self {
            threshold_px: 3.0,
            confidence: 0.99,
            max_iterations: 1000,
            min_iterations: 0,
            seed: 0,
            solver: MinimalSolver::P3p,
            epnp_sample_size: 5,
            local_optimization_iterations: 3,
            epnp_refit: false,
            refine_iterations: 5,
            refine_cutoff_factor: 3.0,
            refine_cauchy_factor: 1.0,
            stop_band_factor: 2.0,
            refine_max_points: 80,
            min_inliers: 5,
            support_lo: true,
        }
    }
}

impl RansacParams {
    /// OpenCV `solvePnPRansac` parity preset, as used by the SCCN paper's code: EPnP on 5-point
    /// samples, 5 px, 100 iterations, confidence 0.99, no local optimisation, EPnP refit on the
    /// inliers and an LM refinement (OpenCV's default `SOLVEPNP_ITERATIVE` refit).
    pub fn opencv_parity() -> Self {
        Self {
            threshold_px: 5.0,
            confidence: 0.99,
            max_iterations: 100,
            min_iterations: 0,
            seed: 0,
            solver: MinimalSolver::Epnp,
            epnp_sample_size: 5,
            local_optimization_iterations: 0,
            epnp_refit: true,
            refine_iterations: 25,
            refine_cutoff_factor: 1.0,
            refine_cauchy_factor: 0.0,
            stop_band_factor: 1.0,
            refine_max_points: 0,
            min_inliers: 0,
            support_lo: false,
        }
    }

    /// The robust default (same as [`Default`]).
    pub fn robust() -> Self {
        Self::default()
    }

    /// Sample size of the minimal solver.
    pub fn sample_size(&self) -> usize {
        match self.solver {
            MinimalSolver::P3p => 3,
            MinimalSolver::Epnp => self.epnp_sample_size,
        }
    }
}

/// Why no pose could be computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PnpError {
    /// Fewer correspondences than the solver needs.
    TooFewPoints {
        /// Minimum number of points.
        needed: usize,
        /// Points given (or selected).
        got: usize,
    },
    /// Model and image slices differ in length.
    LengthMismatch {
        /// Model points given.
        model: usize,
        /// Image points given.
        image: usize,
    },
    /// The inlier mask's length differs from the number of points.
    MaskLengthMismatch {
        /// Number of points.
        expected: usize,
        /// Mask length given.
        got: usize,
    },
    /// A point coordinate is NaN or infinite.
    NonFinite,
    /// Intrinsics not finite or a focal length <= 0.
    InvalidIntrinsics,
    /// A parameter is out of range (threshold <= 0, confidence outside (0, 1), zero iterations,
    /// EPnP sample size outside 4..=8, refinement factors negative or not finite), or the start
    /// of [`refine_pose`] is not a rotation.
    InvalidParams,
    /// The model points are collinear (or coincide), or the solve was singular.
    Degenerate,
    /// No hypothesis gathered enough inliers.
    NoConsensus,
}

impl fmt::Display for PnpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PnpError::TooFewPoints { needed, got } => {
                write!(f, "too few correspondences: {got} given, {needed} needed")
            }
            PnpError::LengthMismatch { model, image } => write!(
                f,
                "{model} model points but {image} image points: lengths must match"
            ),
            PnpError::MaskLengthMismatch { expected, got } => {
                write!(f, "inlier mask has length {got}, expected {expected}")
            }
            PnpError::NonFinite => write!(f, "a point coordinate is NaN or infinite"),
            PnpError::InvalidIntrinsics => {
                write!(f, "camera intrinsics not finite or focal length <= 0")
            }
            PnpError::InvalidParams => write!(
                f,
                "parameter out of range (a RANSAC setting, or a refinement start that is not a rotation)"
            ),
            PnpError::Degenerate => write!(f, "degenerate configuration (collinear points)"),
            PnpError::NoConsensus => write!(f, "no pose hypothesis found enough inliers"),
        }
    }
}

impl core::error::Error for PnpError {}

/// Which correspondences a solver uses, without storing a list.
#[derive(Clone, Copy)]
pub(crate) enum Subset<'a> {
    /// Every point.
    All,
    /// The listed indices.
    Indices(&'a [usize]),
    /// The points whose reprojection error under `pose` is below `sqrt(thr2)` px.
    Inliers { pose: &'a Pose, thr2: f64 },
}

impl Subset<'_> {
    /// Calls `f` with each selected index, in increasing order for `All` and `Inliers`.
    #[inline]
    pub(crate) fn visit(
        &self,
        model: &[[f64; 3]],
        image: &[[f64; 2]],
        k: &CameraIntrinsics,
        f: &mut impl FnMut(usize),
    ) {
        match *self {
            Subset::All => (0..model.len()).for_each(f),
            Subset::Indices(idx) => idx.iter().for_each(|&i| f(i)),
            Subset::Inliers { pose, thr2 } => {
                for i in 0..model.len() {
                    if let Some(e) = reprojection_sq(pose, k, model[i], image[i])
                        && e < thr2
                    {
                        f(i);
                    }
                }
            }
        }
    }
}

/// Squared reprojection error (px²), `None` if the point is behind the camera.
#[inline]
pub(crate) fn reprojection_sq(
    pose: &Pose,
    k: &CameraIntrinsics,
    x: [f64; 3],
    u: [f64; 2],
) -> Option<f64> {
    let p = k.project(pose.transform(x))?;
    let du = p[0] - u[0];
    let dv = p[1] - u[1];
    Some(du * du + dv * dv)
}

/// Checks lengths, finiteness and intrinsics.
pub(crate) fn validate(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
) -> Result<(), PnpError> {
    if model.len() != image.len() {
        return Err(PnpError::LengthMismatch {
            model: model.len(),
            image: image.len(),
        });
    }
    if !k.is_valid() {
        return Err(PnpError::InvalidIntrinsics);
    }
    let finite = model.iter().flatten().all(|x| x.is_finite())
        && image.iter().flatten().all(|x| x.is_finite());
    if !finite {
        return Err(PnpError::NonFinite);
    }
    Ok(())
}

/// EPnP on all correspondences (no outlier rejection, no refinement).
///
/// `model_mm` and `image_px` are matched by index; at least 4 points, not all collinear (planar
/// sets are fine). `inliers` of the result is the number of points, `rms_px` their RMS
/// reprojection error.
pub fn solve_epnp(
    model_mm: &[[f64; 3]],
    image_px: &[[f64; 2]],
    camera: &CameraIntrinsics,
) -> Result<PoseEstimate, PnpError> {
    validate(model_mm, image_px, camera)?;
    if model_mm.len() < 4 {
        return Err(PnpError::TooFewPoints {
            needed: 4,
            got: model_mm.len(),
        });
    }
    let sol = epnp::epnp(model_mm, image_px, camera, Subset::All)?;
    Ok(PoseEstimate {
        rotation: sol.pose.rotation,
        translation_mm: sol.pose.translation_mm,
        inliers: sol.used,
        rms_px: libm::sqrt(sol.sq_error_px2 / sol.used as f64),
        iterations: 0,
    })
}

/// Lambda Twist P3P: every pose (at most 4) that maps the three model points (mm) onto the three
/// image points (px) with positive depths.
///
/// Errors: non-finite input, invalid intrinsics, or collinear model points (`Degenerate`). An
/// empty list means no real solution.
pub fn solve_p3p(
    model_mm: &[[f64; 3]; 3],
    image_px: &[[f64; 2]; 3],
    camera: &CameraIntrinsics,
) -> Result<heapless::Vec<Pose, 4>, PnpError> {
    validate(model_mm, image_px, camera)?;
    let a = linalg::sub(model_mm[1], model_mm[0]);
    let b = linalg::sub(model_mm[2], model_mm[0]);
    if !(linalg::norm_sq(linalg::cross(a, b)) > 1e-12 * linalg::norm_sq(a) * linalg::norm_sq(b)) {
        return Err(PnpError::Degenerate);
    }
    let y = [
        bearing(camera, image_px[0]),
        bearing(camera, image_px[1]),
        bearing(camera, image_px[2]),
    ];
    let mut out = heapless::Vec::new();
    p3p::lambda_twist(model_mm, &y, &mut out);
    Ok(out)
}

/// Unit bearing vector of an image point.
#[inline]
pub(crate) fn bearing(k: &CameraIntrinsics, u: [f64; 2]) -> [f64; 3] {
    let v = [(u[0] - k.cx) / k.fx, (u[1] - k.cy) / k.fy, 1.0];
    linalg::scale(v, 1.0 / linalg::norm(v))
}

/// Levenberg-Marquardt refinement of `start` on the truncated reprojection cost
/// Σ min(r², threshold_px²) over all points (so points beyond the threshold do not pull), at most
/// `max_iterations` steps. The result reports the inliers (error < `threshold_px`) and their RMS
/// error (px); `iterations` is 0. A start whose rotation is not one (to 1e-7 in RᵀR, det > 0)
/// is `InvalidParams`: the steps keep what the start's matrix is, so the result would not be a
/// rotation either.
pub fn refine_pose(
    model_mm: &[[f64; 3]],
    image_px: &[[f64; 2]],
    camera: &CameraIntrinsics,
    start: &Pose,
    threshold_px: f64,
    max_iterations: u32,
) -> Result<PoseEstimate, PnpError> {
    validate(model_mm, image_px, camera)?;
    if !(threshold_px > 0.0 && threshold_px.is_finite()) {
        return Err(PnpError::InvalidParams);
    }
    let start_ok = start
        .rotation
        .iter()
        .flatten()
        .chain(start.translation_mm.iter())
        .all(|x| x.is_finite());
    if !start_ok {
        return Err(PnpError::NonFinite);
    }
    if !linalg::is_rotation(&start.rotation) {
        return Err(PnpError::InvalidParams);
    }
    let thr2 = threshold_px * threshold_px;
    let r = refine::lm_truncated(model_mm, image_px, camera, start, thr2, max_iterations);
    Ok(ransac::finish(
        model_mm, image_px, camera, &r.pose, thr2, 0, None,
    ))
}

#[cfg(test)]
mod tests;
