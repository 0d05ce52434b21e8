//! MSAC scoring and Levenberg-Marquardt refinement of the reprojection error.
//!
//! The cost is the MSAC (truncated quadratic) cost Σ min(rᵢ², τ²) in px², with points behind the
//! camera counted as τ². LM minimises exactly this cost: each step is a Gauss-Newton step on the
//! points currently under the threshold (iteratively re-weighted with 0/1 weights), accepted only
//! if the truncated cost goes down. The rotation is updated on the right, R ← R·exp([ω]ₓ), so the
//! small angle turns about the model origin (the object centre), which decouples it well from
//! the translation.

use super::linalg::{self, Vec3};
use super::{CameraIntrinsics, Pose};

/// Depth below which a camera-frame point counts as behind the camera (mm).
pub(crate) const MIN_DEPTH_MM: f64 = 1e-9;

/// LM stops when a step is smaller than this, squared (rad², and relative for the translation).
const STEP_TOL2: f64 = 1e-12;
/// LM stops when an accepted step lowers the cost by no more than this fraction.
const REL_DECREASE_TOL: f64 = 1e-7;

/// MSAC cost (px²) and inlier count of `pose`. Stops early, returning a cost above `bail`, as
/// soon as the partial cost exceeds `bail`.
#[inline]
pub(crate) fn msac_cost(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    thr2: f64,
    bail: f64,
) -> (f64, usize) {
    let r = &pose.rotation;
    let t = &pose.translation_mm;
    let mut cost = 0.0;
    let mut inl = 0usize;
    for (p, u) in model.iter().zip(image.iter()) {
        let x = r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0];
        let y = r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1];
        let z = r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2];
        let e = if z > MIN_DEPTH_MM {
            let iz = 1.0 / z;
            let du = k.fx * x * iz + k.cx - u[0];
            let dv = k.fy * y * iz + k.cy - u[1];
            du * du + dv * dv
        } else {
            thr2
        };
        if e < thr2 {
            cost += e;
            inl += 1;
        } else {
            cost += thr2;
        }
        if cost > bail {
            return (cost, inl);
        }
    }
    (cost, inl)
}

/// Robust loss of the refinement, on squared residuals r² (px²).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Loss {
    /// Residuals at or beyond this (and points behind the camera) contribute a constant.
    pub cutoff2: f64,
    /// Cauchy scale c² (px²): ρ(r²) = c²·ln(1 + r²/c²) under the cutoff. `None`: plain r²
    /// (the truncated quadratic of MSAC).
    pub cauchy_c2: Option<f64>,
}

impl Loss {
    /// The MSAC loss min(r², τ²).
    pub(crate) fn truncated(thr2: f64) -> Self {
        Self {
            cutoff2: thr2,
            cauchy_c2: None,
        }
    }

    #[inline]
    fn rho(&self, e: f64) -> f64 {
        let e = if e < self.cutoff2 { e } else { self.cutoff2 };
        match self.cauchy_c2 {
            None => e,
            Some(c2) => c2 * libm::log1p(e / c2),
        }
    }

    #[inline]
    fn weight(&self, e: f64) -> f64 {
        match self.cauchy_c2 {
            None => 1.0,
            Some(c2) => 1.0 / (1.0 + e / c2),
        }
    }
}

/// Robust cost Σ ρ(rᵢ²) and the number of points under the cutoff.
fn robust_cost(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    loss: &Loss,
    stride: usize,
) -> (f64, usize) {
    if loss.cauchy_c2.is_none() && stride == 1 {
        return msac_cost(model, image, k, pose, loss.cutoff2, f64::INFINITY);
    }
    let mut cost = 0.0;
    let mut inl = 0;
    for (x, u) in model.iter().zip(image.iter()).step_by(stride) {
        let e = super::reprojection_sq(pose, k, *x, *u).unwrap_or(f64::INFINITY);
        if e < loss.cutoff2 {
            inl += 1;
        }
        cost += loss.rho(e);
    }
    (cost, inl)
}

/// Result of a refinement.
pub(crate) struct Refined {
    pub pose: Pose,
    pub cost: f64,
    pub inliers: usize,
}

/// Gauss-Newton normal equations (JᵀJ, Jᵀr) over every `stride`-th point with r² < thr2.
fn normal_equations(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    loss: &Loss,
    stride: usize,
) -> ([[f64; 6]; 6], [f64; 6], usize) {
    let r = &pose.rotation;
    let t = &pose.translation_mm;
    let mut h = [[0.0; 6]; 6];
    let mut g = [0.0; 6];
    let mut used = 0usize;
    for (p, u) in model.iter().zip(image.iter()).step_by(stride) {
        let p = *p;
        let x = linalg::add(linalg::mat_vec(r, p), *t);
        if !(x[2] > MIN_DEPTH_MM) {
            continue;
        }
        let iz = 1.0 / x[2];
        let xn = x[0] * iz;
        let yn = x[1] * iz;
        let ru = k.fx * xn + k.cx - u[0];
        let rv = k.fy * yn + k.cy - u[1];
        let e = ru * ru + rv * rv;
        if !(e < loss.cutoff2) {
            continue;
        }
        used += 1;
        let w = loss.weight(e);
        // d(u)/dX and d(v)/dX.
        let gu: Vec3 = [k.fx * iz, 0.0, -k.fx * xn * iz];
        let gv: Vec3 = [0.0, k.fy * iz, -k.fy * yn * iz];
        // Rotation part: p x (Rᵀ g).
        let rtu = [
            r[0][0] * gu[0] + r[1][0] * gu[1] + r[2][0] * gu[2],
            r[0][1] * gu[0] + r[1][1] * gu[1] + r[2][1] * gu[2],
            r[0][2] * gu[0] + r[1][2] * gu[1] + r[2][2] * gu[2],
        ];
        let rtv = [
            r[0][0] * gv[0] + r[1][0] * gv[1] + r[2][0] * gv[2],
            r[0][1] * gv[0] + r[1][1] * gv[1] + r[2][1] * gv[2],
            r[0][2] * gv[0] + r[1][2] * gv[1] + r[2][2] * gv[2],
        ];
        let wu = linalg::cross(p, rtu);
        let wv = linalg::cross(p, rtv);
        let ju = [wu[0], wu[1], wu[2], gu[0], gu[1], gu[2]];
        let jv = [wv[0], wv[1], wv[2], gv[0], gv[1], gv[2]];
        let (ru, rv) = (w * ru, w * rv);
        let wju = [
            w * ju[0],
            w * ju[1],
            w * ju[2],
            w * ju[3],
            w * ju[4],
            w * ju[5],
        ];
        let wjv = [
            w * jv[0],
            w * jv[1],
            w * jv[2],
            w * jv[3],
            w * jv[4],
            w * jv[5],
        ];
        for a in 0..6 {
            g[a] += ju[a] * ru + jv[a] * rv;
            for b in a..6 {
                h[a][b] += wju[a] * ju[b] + wjv[a] * jv[b];
            }
        }
    }
    for a in 0..6 {
        for b in 0..a {
            h[a][b] = h[b][a];
        }
    }
    (h, g, used)
}

/// Applies the update (ω, δt): R ← R·exp([ω]ₓ), t ← t + δt.
fn apply(pose: &Pose, d: &[f64; 6]) -> Pose {
    let dr = linalg::exp_so3([d[0], d[1], d[2]]);
    Pose {
        rotation: linalg::mat_mul(&pose.rotation, &dr),
        translation_mm: linalg::add(pose.translation_mm, [d[3], d[4], d[5]]),
    }
}

/// Levenberg-Marquardt on the truncated (MSAC) cost, at most `max_iterations` accepted steps,
/// over every `stride`-th point (the returned cost and inliers are those of that subset).
pub(crate) fn lm_truncated(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    start: &Pose,
    thr2: f64,
    max_iterations: u32,
    stride: usize,
) -> Refined {
    lm(
        model,
        image,
        k,
        start,
        &Loss::truncated(thr2),
        max_iterations,
        stride,
    )
}

/// Levenberg-Marquardt (IRLS weights for the Cauchy loss) on the robust cost of `loss`, at
/// most `max_iterations` accepted steps, over every `stride`-th point (>= 1; the returned cost
/// and inliers are those of that subset).
pub(crate) fn lm(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    start: &Pose,
    loss: &Loss,
    max_iterations: u32,
    stride: usize,
) -> Refined {
    let stride = stride.max(1);
    let mut pose = *start;
    let (mut cost, mut inliers) = robust_cost(model, image, k, &pose, loss, stride);
    let mut lambda = 1e-4;
    for _ in 0..max_iterations {
        let (h, g, used) = normal_equations(model, image, k, &pose, loss, stride);
        if used < 3 {
            break;
        }
        let mut accepted = false;
        let mut converged = false;
        for _try in 0..8 {
            let mut ha = h;
            for d in 0..6 {
                ha[d][d] += lambda * h[d][d] + 1e-12;
            }
            let Some(step) = linalg::cholesky_solve6(&ha, &g) else {
                lambda *= 10.0;
                continue;
            };
            let neg = [-step[0], -step[1], -step[2], -step[3], -step[4], -step[5]];
            // A step below 1e-6 rad / 1e-6 relative translation (1 um at 1 m) is far below any
            // pixel noise: stop without the evaluations a failing step would cost (up to 8).
            let rot2 = neg[0] * neg[0] + neg[1] * neg[1] + neg[2] * neg[2];
            let tr2 = neg[3] * neg[3] + neg[4] * neg[4] + neg[5] * neg[5];
            if rot2 < STEP_TOL2 && tr2 < STEP_TOL2 * (linalg::norm_sq(pose.translation_mm) + 1.0) {
                converged = true;
                accepted = true;
                break;
            }
            let cand = apply(&pose, &neg);
            let (c, n) = robust_cost(model, image, k, &cand, loss, stride);
            if c < cost {
                converged = cost - c <= REL_DECREASE_TOL * cost;
                pose = cand;
                cost = c;
                inliers = n;
                lambda = (lambda * 0.1).max(1e-10);
                accepted = true;
                break;
            }
            lambda *= 10.0;
        }
        if !accepted || converged {
            break;
        }
    }
    Refined {
        pose,
        cost,
        inliers,
    }
}
