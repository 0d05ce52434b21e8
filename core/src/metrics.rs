//! Pose accuracy metrics (SPEC 9), one to one with bop_toolkit's `pose_error.py`.
//!
//! - [`add_mm`]: ADD, the mean over model points of ‖(R̂x + t̂) − (Rx + t)‖ (bop `add`).
//! - [`adds_mm`]: ADD-S / ADI, for each ground-truth-transformed point the distance to the
//!   nearest estimate-transformed point, then the mean (bop `adi`; brute force, O(n²)).
//! - [`adds_prime_mm`]: the SCCN paper's ADD-S', the minimum of the direct ADD and the ADD of the
//!   *reflected* pose. The reflected pose is the estimate composed with the object's mirror
//!   ([`ModelMirror`], x ↦ S·x + o in the model frame): x ↦ R̂(S·x + o) + t̂. SPEC 9 takes the
//!   minimum of the two means (what the paper's text says); the paper's equation puts the
//!   minimum inside the sum, per point, which [`adds_prime_per_point_mm`] computes for reference.
//! - [`rotation_error_deg`] / [`translation_error_mm`]: bop `re` / `te`.
//! - [`check_pose`]: the "correct" test, error < 0.1 × diameter (bop `correct_th` 0.1).
//!
//! Units: model points and translations in mm, angles in degrees. The model points are whatever
//! the caller passes (BOP evaluates on the model's vertices).

use core::fmt;

pub use crate::pnp::Pose;

/// Fraction of the object diameter under which a pose counts as correct (BOP, the paper).
pub const DEFAULT_CORRECT_FRACTION: f64 = 0.1;

/// Why a metric could not be computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum MetricError {
    /// No model points given.
    NoPoints,
    /// A point, pose or parameter is NaN or infinite.
    NonFinite,
    /// The diameter or fraction is not positive.
    InvalidThreshold,
    /// The mirror axis index is not 0, 1 or 2.
    InvalidAxis,
}

impl fmt::Display for MetricError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MetricError::NoPoints => write!(f, "no model points given"),
            MetricError::NonFinite => write!(f, "a point, pose or parameter is not finite"),
            MetricError::InvalidThreshold => write!(f, "diameter and fraction must be > 0"),
            MetricError::InvalidAxis => write!(f, "mirror axis must be 0 (x), 1 (y) or 2 (z)"),
        }
    }
}

impl core::error::Error for MetricError {}

/// A mirror (reflection) of the model frame: `x ↦ linear · x + offset_mm`, with `linear` an
/// orthogonal matrix of determinant −1 (row-major).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ModelMirror {
    /// Linear part S (row-major, det −1 for a true mirror).
    pub linear: [[f64; 3]; 3],
    /// Offset o (mm).
    pub offset_mm: [f64; 3],
}

impl ModelMirror {
    /// The mirror of SPEC 6: in the symmetry frame p = R_sym·x, coordinate `axis` (0 = x,
    /// 1 = y, 2 = z) is reflected about the plane p_axis = `mid_mm`:
    /// x' = R_symᵀ·(D·R_sym·x + 2·mid·e_axis), D = diag with −1 at `axis`.
    pub fn from_symmetry_frame(
        r_sym: &[[f64; 3]; 3],
        axis: usize,
        mid_mm: f64,
    ) -> Result<Self, MetricError> {
        if axis > 2 {
            return Err(MetricError::InvalidAxis);
        }
        if !(mid_mm.is_finite() && r_sym.iter().flatten().all(|v| v.is_finite())) {
            return Err(MetricError::NonFinite);
        }
        let mut linear = [[0.0; 3]; 3];
        for (i, row) in linear.iter_mut().enumerate() {
            for (j, sij) in row.iter_mut().enumerate() {
                // (R_symᵀ D R_sym)_ij = Σ_k R_ki d_k R_kj
                let mut s = 0.0;
                for (k, rk) in r_sym.iter().enumerate() {
                    let d = if k == axis { -1.0 } else { 1.0 };
                    s += rk[i] * d * rk[j];
                }
                *sij = s;
            }
        }
        let two_mid = 2.0 * mid_mm;
        let offset_mm = [
            r_sym[axis][0] * two_mid,
            r_sym[axis][1] * two_mid,
            r_sym[axis][2] * two_mid,
        ];
        Ok(Self { linear, offset_mm })
    }

    /// Mirror image of a model point (mm).
    pub fn apply(&self, x: [f64; 3]) -> [f64; 3] {
        let s = &self.linear;
        [
            s[0][0] * x[0] + s[0][1] * x[1] + s[0][2] * x[2] + self.offset_mm[0],
            s[1][0] * x[0] + s[1][1] * x[1] + s[1][2] * x[2] + self.offset_mm[1],
            s[2][0] * x[0] + s[2][1] * x[1] + s[2][2] * x[2] + self.offset_mm[2],
        ]
    }
}

/// ADD-S' with its two parts (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct AddsPrime {
    /// ADD of the estimate as given.
    pub direct_mm: f64,
    /// ADD of the estimate composed with the mirror.
    pub reflected_mm: f64,
    /// min(direct, reflected): the ADD-S' error.
    pub error_mm: f64,
}

/// Outcome of the correctness test.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PoseCheck {
    /// The error tested (mm).
    pub error_mm: f64,
    /// fraction × diameter (mm).
    pub threshold_mm: f64,
    /// error < threshold (strict, as bop_toolkit).
    pub correct: bool,
}

fn pose_finite(p: &Pose) -> bool {
    p.rotation
        .iter()
        .flatten()
        .chain(p.translation_mm.iter())
        .all(|v| v.is_finite())
}

fn check_inputs(estimate: &Pose, truth: &Pose, points: &[[f64; 3]]) -> Result<(), MetricError> {
    if points.is_empty() {
        return Err(MetricError::NoPoints);
    }
    if !(pose_finite(estimate) && pose_finite(truth)) {
        return Err(MetricError::NonFinite);
    }
    if !points.iter().flatten().all(|v| v.is_finite()) {
        return Err(MetricError::NonFinite);
    }
    Ok(())
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    libm::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
}

fn dist_sq(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

/// ADD (mm): mean over `points_mm` of the distance between the point under `estimate` and under
/// `truth`.
pub fn add_mm(estimate: &Pose, truth: &Pose, points_mm: &[[f64; 3]]) -> Result<f64, MetricError> {
    check_inputs(estimate, truth, points_mm)?;
    let mut s = 0.0;
    for x in points_mm {
        s += dist(estimate.transform(*x), truth.transform(*x));
    }
    Ok(s / points_mm.len() as f64)
}

/// ADD-S / ADI (mm): for each point under `truth`, the distance to the nearest point of the set
/// under `estimate`; the mean of those. Brute force, O(n²) distance evaluations.
pub fn adds_mm(estimate: &Pose, truth: &Pose, points_mm: &[[f64; 3]]) -> Result<f64, MetricError> {
    check_inputs(estimate, truth, points_mm)?;
    let mut s = 0.0;
    for x in points_mm {
        let g = truth.transform(*x);
        let mut best = f64::INFINITY;
        for y in points_mm {
            let d = dist_sq(g, estimate.transform(*y));
            if d < best {
                best = d;
            }
        }
        s += libm::sqrt(best);
    }
    Ok(s / points_mm.len() as f64)
}

/// ADD-S' (mm) per SPEC 9: min(ADD(estimate), ADD(estimate ∘ mirror)), with both parts.
pub fn adds_prime_mm(
    estimate: &Pose,
    truth: &Pose,
    points_mm: &[[f64; 3]],
    mirror: &ModelMirror,
) -> Result<AddsPrime, MetricError> {
    check_inputs(estimate, truth, points_mm)?;
    if !(mirror
        .linear
        .iter()
        .flatten()
        .chain(mirror.offset_mm.iter())
        .all(|v| v.is_finite()))
    {
        return Err(MetricError::NonFinite);
    }
    let mut direct = 0.0;
    let mut reflected = 0.0;
    for x in points_mm {
        let g = truth.transform(*x);
        direct += dist(estimate.transform(*x), g);
        reflected += dist(estimate.transform(mirror.apply(*x)), g);
    }
    let n = points_mm.len() as f64;
    let (direct_mm, reflected_mm) = (direct / n, reflected / n);
    Ok(AddsPrime {
        direct_mm,
        reflected_mm,
        error_mm: if reflected_mm < direct_mm {
            reflected_mm
        } else {
            direct_mm
        },
    })
}

/// The paper's equation (5) read literally: the minimum of the direct and reflected distance
/// taken per point, then the mean (mm). Never larger than [`adds_prime_mm`]'s error.
pub fn adds_prime_per_point_mm(
    estimate: &Pose,
    truth: &Pose,
    points_mm: &[[f64; 3]],
    mirror: &ModelMirror,
) -> Result<f64, MetricError> {
    check_inputs(estimate, truth, points_mm)?;
    let mut s = 0.0;
    for x in points_mm {
        let g = truth.transform(*x);
        let a = dist(estimate.transform(*x), g);
        let b = dist(estimate.transform(mirror.apply(*x)), g);
        s += if b < a { b } else { a };
    }
    Ok(s / points_mm.len() as f64)
}

/// Rotation error (degrees, [0, 180]): acos((tr(R̂ Rᵀ) − 1) / 2), argument clamped to [−1, 1]
/// (bop `re`).
pub fn rotation_error_deg(estimate: &[[f64; 3]; 3], truth: &[[f64; 3]; 3]) -> f64 {
    let mut tr = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            tr += estimate[i][j] * truth[i][j];
        }
    }
    let c = ((tr - 1.0) * 0.5).clamp(-1.0, 1.0);
    libm::acos(c) * (180.0 / core::f64::consts::PI)
}

/// Translation error ‖t̂ − t‖ (mm) (bop `te`).
pub fn translation_error_mm(estimate: &[f64; 3], truth: &[f64; 3]) -> f64 {
    dist(*estimate, *truth)
}

/// Whether `error_mm < fraction × diameter_mm` (BOP: fraction 0.1, see
/// [`DEFAULT_CORRECT_FRACTION`]). An infinite or NaN error (a failed estimate) is incorrect.
pub fn check_pose(
    error_mm: f64,
    diameter_mm: f64,
    fraction: f64,
) -> Result<PoseCheck, MetricError> {
    if !(diameter_mm > 0.0 && diameter_mm.is_finite() && fraction > 0.0 && fraction.is_finite()) {
        return Err(MetricError::InvalidThreshold);
    }
    let threshold_mm = fraction * diameter_mm;
    Ok(PoseCheck {
        error_mm,
        threshold_mm,
        correct: error_mm < threshold_mm,
    })
}

/// Largest distance between two of the points (mm), brute force (bop `calc_pts_diameter`).
pub fn diameter_mm(points_mm: &[[f64; 3]]) -> Result<f64, MetricError> {
    if points_mm.is_empty() {
        return Err(MetricError::NoPoints);
    }
    if !points_mm.iter().flatten().all(|v| v.is_finite()) {
        return Err(MetricError::NonFinite);
    }
    let mut best = 0.0;
    for (i, a) in points_mm.iter().enumerate() {
        for b in &points_mm[i + 1..] {
            let d = dist_sq(*a, *b);
            if d > best {
                best = d;
            }
        }
    }
    Ok(libm::sqrt(best))
}

/// Running success rate, for per-object and mean recall tables.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Recall {
    /// Correct poses counted.
    pub correct: u32,
    /// Poses counted (failed estimates included).
    pub total: u32,
}

impl Recall {
    /// Counts one pose.
    pub fn record(&mut self, correct: bool) {
        self.total += 1;
        if correct {
            self.correct += 1;
        }
    }

    /// correct / total in [0, 1]; 0 when nothing was counted.
    pub fn rate(&self) -> f64 {
        if self.total == 0 {
            0.0
        } else {
            self.correct as f64 / self.total as f64
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    const I: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    /// 180° about z.
    const RZ180: [[f64; 3]; 3] = [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]];

    fn pose(r: [[f64; 3]; 3], t: [f64; 3]) -> Pose {
        Pose {
            rotation: r,
            translation_mm: t,
        }
    }

    #[test]
    fn add_of_a_pure_translation_is_its_length() {
        let pts = [[1.0, 2.0, 3.0], [-4.0, 0.0, 7.0], [0.0, 0.0, 0.0]];
        let e = add_mm(&pose(I, [3.0, 4.0, 0.0]), &pose(I, [0.0; 3]), &pts).unwrap();
        assert!((e - 5.0).abs() < 1e-12);
        // ADD-S of a translation, nearest neighbours by hand (estimate points = model + (3,4,0)):
        // gt (1,2,3): est {(4,6,3) d=5, (-1,4,7) d=√24=4.899, (3,4,0) d=√17=4.123} -> √17
        // gt (-4,0,7): est {(4,6,3) √116, (-1,4,7) 5, (3,4,0) √114} -> 5
        // gt (0,0,0): est {(4,6,3) √61, (-1,4,7) √66, (3,4,0) 5} -> 5
        let s = adds_mm(&pose(I, [3.0, 4.0, 0.0]), &pose(I, [0.0; 3]), &pts).unwrap();
        let hand = (17f64.sqrt() + 5.0 + 5.0) / 3.0;
        assert!((s - hand).abs() < 1e-12, "{s} vs {hand}");
    }

    #[test]
    fn adds_is_zero_for_a_symmetry_and_add_is_not() {
        // Square in the xy plane: invariant under 180° about z.
        let pts = [
            [10.0, 10.0, 0.0],
            [-10.0, 10.0, 0.0],
            [-10.0, -10.0, 0.0],
            [10.0, -10.0, 0.0],
        ];
        let t = [5.0, -2.0, 800.0];
        let est = pose(RZ180, t);
        let gt = pose(I, t);
        let add = add_mm(&est, &gt, &pts).unwrap();
        // Each corner moves to the opposite one: distance 2·√200.
        assert!((add - 2.0 * 200f64.sqrt()).abs() < 1e-9);
        assert!(adds_mm(&est, &gt, &pts).unwrap().abs() < 1e-12);
        assert!((rotation_error_deg(&RZ180, &I) - 180.0).abs() < 1e-9);
        assert_eq!(translation_error_mm(&t, &t), 0.0);
    }

    #[test]
    fn adds_prime_by_hand() {
        // Mirror about the plane x = 0; estimate = 180° about z; truth = identity.
        // est∘mirror(x) = Rz180·(-x, y, z) = (x, -y, z).
        let pts = [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let m = ModelMirror::from_symmetry_frame(&I, 0, 0.0).unwrap();
        assert_eq!(m.apply([2.0, 3.0, 4.0]), [-2.0, 3.0, 4.0]);
        let r = adds_prime_mm(&pose(RZ180, [0.0; 3]), &pose(I, [0.0; 3]), &pts, &m).unwrap();
        assert!((r.direct_mm - 2.0).abs() < 1e-12);
        assert!((r.reflected_mm - 2.0 / 3.0).abs() < 1e-12);
        assert!((r.error_mm - 2.0 / 3.0).abs() < 1e-12);
        let pp =
            adds_prime_per_point_mm(&pose(RZ180, [0.0; 3]), &pose(I, [0.0; 3]), &pts, &m).unwrap();
        // per point: min(2, 0), min(2, 0), min(2, 2).
        assert!((pp - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn mirror_from_a_rotated_symmetry_frame() {
        // Symmetry frame: model rotated 90° about z (p = R_sym x), mirror plane p_y = 5.
        let r_sym = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        let m = ModelMirror::from_symmetry_frame(&r_sym, 1, 5.0).unwrap();
        // p_y = x_model.x, so the plane is x_model.x = 5: x ↦ (10 - x, y, z).
        let y = m.apply([2.0, 7.0, -1.0]);
        assert!(
            (y[0] - 8.0).abs() < 1e-12 && (y[1] - 7.0).abs() < 1e-12 && (y[2] + 1.0).abs() < 1e-12
        );
        // Applying it twice is the identity; det of the linear part is −1.
        let z = m.apply(y);
        assert!((z[0] - 2.0).abs() < 1e-12 && (z[1] - 7.0).abs() < 1e-12);
        let s = m.linear;
        let det = s[0][0] * (s[1][1] * s[2][2] - s[1][2] * s[2][1])
            - s[0][1] * (s[1][0] * s[2][2] - s[1][2] * s[2][0])
            + s[0][2] * (s[1][0] * s[2][1] - s[1][1] * s[2][0]);
        assert!((det + 1.0).abs() < 1e-12);
        assert_eq!(
            ModelMirror::from_symmetry_frame(&r_sym, 3, 0.0),
            Err(MetricError::InvalidAxis)
        );
    }

    #[test]
    fn correctness_threshold_is_strict() {
        let c = check_pose(10.0, 100.0, DEFAULT_CORRECT_FRACTION).unwrap();
        assert!(!c.correct);
        assert!((c.threshold_mm - 10.0).abs() < 1e-12);
        assert!(check_pose(9.99, 100.0, 0.1).unwrap().correct);
        assert!(!check_pose(f64::INFINITY, 100.0, 0.1).unwrap().correct);
        assert!(!check_pose(f64::NAN, 100.0, 0.1).unwrap().correct);
        assert_eq!(
            check_pose(1.0, 0.0, 0.1),
            Err(MetricError::InvalidThreshold)
        );
    }

    #[test]
    fn errors_and_diameter() {
        let p = pose(I, [0.0; 3]);
        assert_eq!(add_mm(&p, &p, &[]), Err(MetricError::NoPoints));
        assert_eq!(
            adds_mm(&p, &p, &[[f64::NAN, 0.0, 0.0]]),
            Err(MetricError::NonFinite)
        );
        let d = diameter_mm(&[[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [1.0, 1.0, 1.0]]).unwrap();
        assert!((d - 5.0).abs() < 1e-12);
        let mut r = Recall::default();
        r.record(true);
        r.record(false);
        r.record(true);
        assert_eq!((r.correct, r.total), (2, 3));
        assert!((r.rate() - 2.0 / 3.0).abs() < 1e-12);
    }
}
