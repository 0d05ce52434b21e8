//! MSAC scoring and Levenberg-Marquardt refinement of the reprojection error.
//!
//! The cost is the MSAC (truncated quadratic) cost Σ min(rᵢ², τ²) in px², with points behind the
//! camera counted as τ². LM minimises exactly this cost: each step is a Gauss-Newton step on the
//! points currently under the threshold (iteratively re-weighted with 0/1 weights), accepted only
//! if the truncated cost goes down. The rotation is updated on the right, R ← R·exp([ω]ₓ), so the
//! small angle turns about the model origin (the object centre), which decouples it well from
//! the translation.

use super::linalg;
use super::{CameraIntrinsics, Pose};

/// Depth below which a camera-frame point counts as behind the camera (mm).
pub(crate) const MIN_DEPTH_MM: f64 = 1e-9;

/// LM stops when a step is smaller than this, squared (rad², and relative for the translation).
const STEP_TOL2: f64 = 1e-12;
/// LM stops when an accepted step lowers the cost by no more than this fraction.
const REL_DECREASE_TOL: f64 = 1e-7;

/// Squared reprojection error (px²) of model point `p` seen at `u`, `f64::INFINITY` behind the
/// camera: the scoring passes' arithmetic (one order, so every pass gives the same bits).
#[inline(always)]
fn scoring_residual_sq(pose: &Pose, k: &CameraIntrinsics, p: &[f64; 3], u: &[f64; 2]) -> f64 {
    let r = &pose.rotation;
    let t = &pose.translation_mm;
    let x = r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0];
    let y = r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1];
    let z = r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2];
    if z > MIN_DEPTH_MM {
        let iz = 1.0 / z;
        let du = k.fx * x * iz + k.cx - u[0];
        let dv = k.fy * y * iz + k.cy - u[1];
        du * du + dv * dv
    } else {
        f64::INFINITY
    }
}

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
    let mut cost = 0.0;
    let mut inl = 0usize;
    for (p, u) in model.iter().zip(image.iter()) {
        let e = scoring_residual_sq(pose, k, p, u);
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

/// MSAC cost (px²) and inlier count of `pose` as [`msac_cost`] (no early exit), and the count of
/// points with r² under `band2` (the adaptive stop's band), in the same pass.
pub(crate) fn msac_cost_band(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    thr2: f64,
    band2: f64,
) -> (f64, usize, usize) {
    let mut cost = 0.0;
    let mut inl = 0usize;
    let mut band = 0usize;
    for (p, u) in model.iter().zip(image.iter()) {
        let e = scoring_residual_sq(pose, k, p, u);
        if e < thr2 {
            cost += e;
            inl += 1;
        } else {
            cost += thr2;
        }
        if e < band2 {
            band += 1;
        }
    }
    (cost, inl, band)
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

/// Factors of (1 + r²/c²) multiplied before one logarithm is taken: each is at most
/// 1 + cutoff²/c² (10 with the defaults), so 16 of them stay far inside f64's range, and the
/// Cauchy cost costs one `log` per 16 points instead of one `log1p` per point (that was 15% of a
/// RANSAC call at N = 1000).
const LOG_CHUNK: u32 = 16;

/// Σ ρ(rᵢ²) over a stream of squared residuals, and the count under the cutoff.
struct CostSum {
    cutoff2: f64,
    /// 1 / c² of the Cauchy loss; `None`: truncated quadratic.
    inv_c2: Option<f64>,
    quad: f64,
    logs: f64,
    prod: f64,
    in_chunk: u32,
    inliers: usize,
    outside: usize,
}

impl CostSum {
    #[inline]
    fn new(loss: &Loss) -> Self {
        Self {
            cutoff2: loss.cutoff2,
            inv_c2: loss.cauchy_c2.map(|c2| 1.0 / c2),
            quad: 0.0,
            logs: 0.0,
            prod: 1.0,
            in_chunk: 0,
            inliers: 0,
            outside: 0,
        }
    }

    /// Adds one squared residual (px²; `f64::INFINITY` for a point behind the camera).
    #[inline]
    fn add(&mut self, e: f64) {
        if e < self.cutoff2 {
            self.inliers += 1;
            match self.inv_c2 {
                None => self.quad += e,
                Some(ic2) => {
                    self.prod *= 1.0 + e * ic2;
                    self.in_chunk += 1;
                    if self.in_chunk == LOG_CHUNK {
                        self.logs += libm::log(self.prod);
                        self.prod = 1.0;
                        self.in_chunk = 0;
                    }
                }
            }
        } else {
            self.outside += 1;
        }
    }

    /// The cost (px²): points at or beyond the cutoff count ρ(cutoff²) each.
    #[inline]
    fn total(&self, loss: &Loss) -> f64 {
        let out = self.outside as f64 * loss.rho(loss.cutoff2);
        match loss.cauchy_c2 {
            None => self.quad + out,
            Some(c2) => c2 * (self.logs + libm::log(self.prod)) + out,
        }
    }
}

/// Result of a refinement.
pub(crate) struct Refined {
    pub pose: Pose,
    pub cost: f64,
    pub inliers: usize,
}

/// The cost of a pose and, with `JAC`, its Gauss-Newton normal equations.
struct Evaluation {
    /// JᵀWJ over the points under the cutoff (upper triangle and lower, filled).
    h: [[f64; 6]; 6],
    /// JᵀWr.
    g: [f64; 6],
    /// Points in the normal equations.
    used: usize,
    /// Σ ρ(rᵢ²) (px²).
    cost: f64,
    /// Points under the cutoff.
    inliers: usize,
}

/// One pass over every `stride`-th point: the robust cost and, with `JAC`, the normal equations
/// (IRLS weights of the loss) of the points with r² under the cutoff. One pass, so that an
/// accepted LM step has its next normal equations already (the cost used to be a pass of its own).
fn evaluate<const JAC: bool>(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    loss: &Loss,
    stride: usize,
) -> Evaluation {
    let r = &pose.rotation;
    let t = &pose.translation_mm;
    let mut acc = CostSum::new(loss);
    // Upper triangle of JᵀWJ: rotation block (6), rotation x translation (9), translation (5:
    // d(u)/dty = d(v)/dtx = 0, so the (tx, ty) entry is 0).
    let (mut r00, mut r01, mut r02, mut r11, mut r12, mut r22) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let mut rt = [[0.0f64; 3]; 3];
    let (mut t00, mut t02, mut t11, mut t12, mut t22) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let mut g = [0.0f64; 6];
    let mut used = 0usize;
    let n = model.len().min(image.len());
    let mut i = 0;
    while i < n {
        let (p, u) = (&model[i], &image[i]);
        i += stride;
        let x = r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0];
        let y = r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1];
        let z = r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2];
        if !(z > MIN_DEPTH_MM) {
            acc.add(f64::INFINITY);
            continue;
        }
        let iz = 1.0 / z;
        let xn = x * iz;
        let yn = y * iz;
        let ru = k.fx * xn + k.cx - u[0];
        let rv = k.fy * yn + k.cy - u[1];
        let e = ru * ru + rv * rv;
        acc.add(e);
        if !JAC || !(e < loss.cutoff2) {
            continue;
        }
        used += 1;
        let w = loss.weight(e);
        // d(u)/d(x, y, z) = (a, 0, c), d(v)/d(x, y, z) = (0, b, d) in the camera frame.
        let a = k.fx * iz;
        let b = k.fy * iz;
        let c = -a * xn;
        let d = -b * yn;
        // Rotation part (R ← R·exp([ω]ₓ)): p × (Rᵀ ∇), with Rᵀ(a, 0, c) = a·R₀ + c·R₂ (rows).
        let gu = [
            a * r[0][0] + c * r[2][0],
            a * r[0][1] + c * r[2][1],
            a * r[0][2] + c * r[2][2],
        ];
        let gv = [
            b * r[1][0] + d * r[2][0],
            b * r[1][1] + d * r[2][1],
            b * r[1][2] + d * r[2][2],
        ];
        let wu = linalg::cross(*p, gu);
        let wv = linalg::cross(*p, gv);
        let (wru, wrv) = (w * ru, w * rv);
        let (wa, wb, wc, wd) = (w * a, w * b, w * c, w * d);
        let wwu = [w * wu[0], w * wu[1], w * wu[2]];
        let wwv = [w * wv[0], w * wv[1], w * wv[2]];
        r00 += wwu[0] * wu[0] + wwv[0] * wv[0];
        r01 += wwu[0] * wu[1] + wwv[0] * wv[1];
        r02 += wwu[0] * wu[2] + wwv[0] * wv[2];
        r11 += wwu[1] * wu[1] + wwv[1] * wv[1];
        r12 += wwu[1] * wu[2] + wwv[1] * wv[2];
        r22 += wwu[2] * wu[2] + wwv[2] * wv[2];
        for i in 0..3 {
            rt[i][0] += wwu[i] * a;
            rt[i][1] += wwv[i] * b;
            rt[i][2] += wwu[i] * c + wwv[i] * d;
            g[i] += wu[i] * wru + wv[i] * wrv;
        }
        t00 += wa * a;
        t02 += wa * c;
        t11 += wb * b;
        t12 += wb * d;
        t22 += wc * c + wd * d;
        g[3] += a * wru;
        g[4] += b * wrv;
        g[5] += c * wru + d * wrv;
    }
    let h = [
        [r00, r01, r02, rt[0][0], rt[0][1], rt[0][2]],
        [r01, r11, r12, rt[1][0], rt[1][1], rt[1][2]],
        [r02, r12, r22, rt[2][0], rt[2][1], rt[2][2]],
        [rt[0][0], rt[1][0], rt[2][0], t00, 0.0, t02],
        [rt[0][1], rt[1][1], rt[2][1], 0.0, t11, t12],
        [rt[0][2], rt[1][2], rt[2][2], t02, t12, t22],
    ];
    Evaluation {
        h,
        g,
        used,
        cost: acc.total(loss),
        inliers: acc.inliers,
    }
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
///
/// A candidate step is evaluated together with its normal equations (one pass), which the next
/// step needs once it is accepted; the last step's candidate gets the cost alone.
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
    if max_iterations == 0 {
        let ev = evaluate::<false>(model, image, k, &pose, loss, stride);
        return Refined {
            pose,
            cost: ev.cost,
            inliers: ev.inliers,
        };
    }
    let mut cur = evaluate::<true>(model, image, k, &pose, loss, stride);
    let mut lambda = 1e-4;
    for it in 0..max_iterations {
        if cur.used < 3 {
            break;
        }
        let last = it + 1 == max_iterations;
        let mut next: Option<Evaluation> = None;
        let mut converged = false;
        for _try in 0..8 {
            let mut ha = cur.h;
            for d in 0..6 {
                ha[d][d] += lambda * cur.h[d][d] + 1e-12;
            }
            let Some(step) = linalg::cholesky_solve6(&ha, &cur.g) else {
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
                break;
            }
            let cand = apply(&pose, &neg);
            let ev = if last {
                evaluate::<false>(model, image, k, &cand, loss, stride)
            } else {
                evaluate::<true>(model, image, k, &cand, loss, stride)
            };
            if ev.cost < cur.cost {
                converged = cur.cost - ev.cost <= REL_DECREASE_TOL * cur.cost;
                pose = cand;
                lambda = (lambda * 0.1).max(1e-10);
                next = Some(ev);
                break;
            }
            lambda *= 10.0;
        }
        match next {
            Some(ev) => cur = ev,
            None => break,
        }
        if converged {
            break;
        }
    }
    Refined {
        pose,
        cost: cur.cost,
        inliers: cur.inliers,
    }
}
