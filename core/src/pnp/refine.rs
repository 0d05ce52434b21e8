//! Levenberg-Marquardt refinement of the reprojection error (the scoring passes that rank the
//! hypotheses are in [`super::score`]).
//!
//! The cost is the MSAC (truncated quadratic) cost Σ min(rᵢ², τ²) in px², with points behind the
//! camera counted as τ². LM minimises exactly this cost: each step is a Gauss-Newton step on the
//! points currently under the threshold (iteratively re-weighted with 0/1 weights), accepted only
//! if the truncated cost goes down. The rotation is updated as R ← exp([ω]ₓ)·R with the
//! translation apart, so the small angle turns the object about its own origin (the object
//! centre, in camera axes), which decouples it well from the translation; the Jacobian's rotation
//! rows are then plain cross products with R·p.

use super::linalg;
use super::score::{MIN_DEPTH_MM, for_each_residual};
use super::{CameraIntrinsics, Pose};

pub(super) mod normal_eq;

/// LM stops when a step is smaller than this, squared (rad², and relative for the translation).
const STEP_TOL2: f64 = 1e-12;
/// LM stops when an accepted step lowers the cost by no more than this fraction.
const REL_DECREASE_TOL: f64 = 1e-7;

/// Largest point subset an LM can be run on (points; 40 bytes each, on the stack).
pub(crate) const SUBSET_CAP: usize = 256;

/// Indices of an even spread of the points that pass a test, collected during a scoring pass
/// whose count is not known beforehand: the qualifying points with ordinal (0, 1, 2, ... in
/// input order) a multiple of `stride` are kept; when [`SUBSET_CAP`] are kept, every other one
/// is dropped and the stride doubles. So at most [`SUBSET_CAP`] indices, every qualifying point
/// while there are at most that many, else between half and all of [`SUBSET_CAP`] of them,
/// evenly spaced. (This replaced a separate gathering pass over all points after the count was
/// known: two fewer passes per call when the best pose is found at once.)
#[derive(Clone)]
pub(crate) struct Candidates {
    idx: [u32; SUBSET_CAP],
    len: usize,
    stride: usize,
    seen: usize,
}

impl Candidates {
    /// None collected.
    pub(crate) const fn new() -> Self {
        Self {
            idx: [0; SUBSET_CAP],
            len: 0,
            stride: 1,
            seen: 0,
        }
    }

    /// Forgets what was collected.
    #[inline]
    pub(crate) fn clear(&mut self) {
        self.len = 0;
        self.stride = 1;
        self.seen = 0;
    }

    /// The next qualifying point (index `i` < 2³², ensured by the callers).
    #[inline(always)]
    pub(super) fn offer(&mut self, i: usize) {
        if self.seen & (self.stride - 1) == 0 {
            if self.len == SUBSET_CAP {
                // Keep the ordinals that are multiples of twice the stride (even positions).
                for p in 0..SUBSET_CAP / 2 {
                    self.idx[p] = self.idx[2 * p];
                }
                self.len = SUBSET_CAP / 2;
                self.stride *= 2;
            }
            if self.seen & (self.stride - 1) == 0 {
                self.idx[self.len] = i as u32;
                self.len += 1;
            }
        }
        self.seen += 1;
    }

    /// [`Candidates::offer`] for the tests.
    #[cfg(test)]
    pub(crate) fn offer_for_tests(&mut self, i: usize) {
        self.offer(i);
    }

    /// The collected indices, in input order.
    pub(crate) fn indices(&self) -> &[u32] {
        &self.idx[..self.len]
    }

    /// Copies what `other` collected.
    pub(crate) fn copy_from(&mut self, other: &Candidates) {
        self.idx[..other.len].copy_from_slice(&other.idx[..other.len]);
        self.len = other.len;
        self.stride = other.stride;
        self.seen = other.seen;
    }
}

/// A subset of the points that a pose explains, spread evenly over the input order: the local
/// optimisation and the final refinement run their LM steps on it, so that a step visits at most
/// [`SUBSET_CAP`] points instead of every point, outliers included (at N = 1000 with 100
/// inliers that had been 1000 points per step).
pub(crate) struct PointSubset {
    model: [[f64; 3]; SUBSET_CAP],
    image: [[f64; 2]; SUBSET_CAP],
    len: usize,
}

impl PointSubset {
    /// An empty subset (the buffer is zeroed once; refill it with [`PointSubset::fill`]).
    pub(crate) fn new() -> Self {
        Self {
            model: [[0.0; 3]; SUBSET_CAP],
            image: [[0.0; 2]; SUBSET_CAP],
            len: 0,
        }
    }

    /// Refills the subset with `min(c, max)` of the `c` collected points of `from` (`max` is
    /// clamped to 1..=[`SUBSET_CAP`]): collected point j is taken when ⌊(j + 1)·max / c⌋ steps
    /// past ⌊j·max / c⌋ (every one when c <= max), an even spread with no randomness.
    pub(crate) fn fill(
        &mut self,
        model: &[[f64; 3]],
        image: &[[f64; 2]],
        from: &Candidates,
        max: usize,
    ) -> &Self {
        let max = max.clamp(1, SUBSET_CAP);
        let s = self;
        s.len = 0;
        let count = from.len.max(max);
        // (j·max) mod count for the j-th collected point: it is taken when adding max wraps
        let mut acc = 0usize;
        for &i in from.indices() {
            acc += max;
            if acc >= count {
                acc -= count;
                if let (Some(m), Some(u)) = (model.get(i as usize), image.get(i as usize))
                    && s.len < max
                {
                    s.model[s.len] = *m;
                    s.image[s.len] = *u;
                    s.len += 1;
                }
            }
        }
        s
    }

    /// The model points (mm).
    pub(crate) fn model(&self) -> &[[f64; 3]] {
        &self.model[..self.len]
    }

    /// The image points (px).
    pub(crate) fn image(&self) -> &[[f64; 2]] {
        &self.image[..self.len]
    }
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
}

/// The Cauchy cost Σ c²·ln(1 + rᵢ²/c²) is taken as c²·ln Π(1 + rᵢ²/c²): the factors are
/// multiplied and the product's binary exponent is moved into an integer whenever it passes
/// 2^RENORM_EXP (an exact scaling by a power of two), so a pass takes one `log` at the end instead
/// of one `log1p` per point or one `log` per 16 points, which were a measurable share of a RANSAC
/// call at N = 1000 (benches/LOG.md, PnP). A factor is at most 1 + cutoff²/c²; where that could
/// pass 2^MAX_FACTOR_EXP (c far below the cutoff) each point takes its own `log1p`.
const RENORM_EXP: i64 = 512;
/// Largest binary exponent of one factor for the product form (see [`RENORM_EXP`]): a product
/// under 2^RENORM_EXP times such a factor stays finite.
const MAX_FACTOR_EXP: f64 = 400.0;

/// Splits a finite x >= 1 into m·2^e with m in [1, 2) (exact).
#[inline]
fn split_exponent(x: f64) -> (f64, i64) {
    const EXP_MASK: u64 = 0x7ff << 52;
    let bits = x.to_bits();
    let e = ((bits & EXP_MASK) >> 52) as i64 - 1023;
    (f64::from_bits((bits & !EXP_MASK) | (1023 << 52)), e)
}

/// Σ ρ(rᵢ²) over a stream of squared residuals, and the count under the cutoff.
struct CostSum {
    cutoff2: f64,
    /// 1 / c² of the Cauchy loss; `None`: truncated quadratic.
    inv_c2: Option<f64>,
    /// Factors may pass 2^MAX_FACTOR_EXP: a `log1p` per point into `logs`.
    per_point_log: bool,
    quad: f64,
    logs: f64,
    /// Π(1 + rᵢ²/c²) = prod · 2^exp2.
    prod: f64,
    exp2: i64,
    inliers: usize,
    outside: usize,
}

/// 2^RENORM_EXP.
const RENORM_AT: f64 = f64::from_bits(((1023 + RENORM_EXP) as u64) << 52);

impl CostSum {
    #[inline]
    fn new(loss: &Loss) -> Self {
        let inv_c2 = loss.cauchy_c2.map(|c2| 1.0 / c2);
        let per_point_log = match inv_c2 {
            Some(ic2) => !(loss.cutoff2 * ic2 < libm::exp2(MAX_FACTOR_EXP)),
            None => false,
        };
        Self {
            cutoff2: loss.cutoff2,
            inv_c2,
            per_point_log,
            quad: 0.0,
            logs: 0.0,
            prod: 1.0,
            exp2: 0,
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
                Some(ic2) if self.per_point_log => self.logs += libm::log1p(e * ic2),
                Some(ic2) => {
                    self.prod *= 1.0 + e * ic2;
                    if self.prod >= RENORM_AT {
                        let (m, x) = split_exponent(self.prod);
                        self.prod = m;
                        self.exp2 += x;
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
            Some(c2) => {
                let ln = libm::log(self.prod) + self.exp2 as f64 * core::f64::consts::LN_2;
                c2 * (self.logs + ln) + out
            }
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

/// One pass over the points: the robust cost and, with `JAC`, the normal equations (IRLS
/// weights of the loss) of the points with r² under the cutoff. One pass, so that an accepted
/// LM step has its next normal equations already (the cost used to be a pass of its own).
fn evaluate<const JAC: bool>(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    loss: &Loss,
) -> Evaluation {
    if JAC {
        return normal_eq::normal_equations(model, image, k, pose, loss);
    }
    let mut acc = CostSum::new(loss);
    for_each_residual(model, image, k, pose, |_, e| {
        acc.add(e);
        true
    });
    Evaluation {
        h: [[0.0; 6]; 6],
        g: [0.0; 6],
        used: 0,
        cost: acc.total(loss),
        inliers: acc.inliers,
    }
}

/// The LM step (ω, δt) of damping `lambda` from the normal equations of `ev`, `None` when the
/// damped system is not positive definite.
fn damped_step(ev: &Evaluation, lambda: f64) -> Option<[f64; 6]> {
    let mut ha = ev.h;
    for d in 0..6 {
        ha[d][d] += lambda * ev.h[d][d] + 1e-12;
    }
    let step = linalg::cholesky_solve6(&ha, &ev.g)?;
    Some([-step[0], -step[1], -step[2], -step[3], -step[4], -step[5]])
}

/// Initial LM damping (relative to the diagonal of JᵀWJ).
const LAMBDA0: f64 = 1e-4;

/// Applies the update (ω, δt): R ← exp([ω]ₓ)·R, t ← t + δt.
fn apply(pose: &Pose, d: &[f64; 6]) -> Pose {
    let dr = linalg::exp_so3([d[0], d[1], d[2]]);
    Pose {
        rotation: linalg::mat_mul(&dr, &pose.rotation),
        translation_mm: linalg::add(pose.translation_mm, [d[3], d[4], d[5]]),
    }
}

/// Levenberg-Marquardt on the truncated (MSAC) cost, at most `max_iterations` accepted steps.
pub(crate) fn lm_truncated(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    start: &Pose,
    thr2: f64,
    max_iterations: u32,
) -> Refined {
    lm(
        model,
        image,
        k,
        start,
        &Loss::truncated(thr2),
        max_iterations,
    )
}

/// Levenberg-Marquardt (IRLS weights for the Cauchy loss) on the robust cost of `loss`, at
/// most `max_iterations` accepted steps.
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
) -> Refined {
    let mut pose = *start;
    if max_iterations == 0 {
        let ev = evaluate::<false>(model, image, k, &pose, loss);
        return Refined {
            pose,
            cost: ev.cost,
            inliers: ev.inliers,
        };
    }
    let mut cur = evaluate::<true>(model, image, k, &pose, loss);
    let mut lambda = LAMBDA0;
    for it in 0..max_iterations {
        if cur.used < 3 {
            break;
        }
        let last = it + 1 == max_iterations;
        let mut next: Option<Evaluation> = None;
        let mut converged = false;
        for _try in 0..8 {
            let Some(neg) = damped_step(&cur, lambda) else {
                lambda *= 10.0;
                continue;
            };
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
                evaluate::<false>(model, image, k, &cand, loss)
            } else {
                evaluate::<true>(model, image, k, &cand, loss)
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

/// The final scoring of a pose: robust cost (px²) of a loss, and the inliers under the
/// threshold with their summed squared error (px²).
pub(crate) struct FinalScore {
    /// Σ ρ(rᵢ²) of the loss (px²); 0 without a loss.
    pub cost: f64,
    /// Points with r² under the threshold.
    pub inliers: usize,
    /// Σ r² over those points (px²).
    pub sq_sum: f64,
}

/// One pass: the robust cost of `loss` (if any) and the inliers under `thr2`, written to `mask`
/// (length = number of points) when given.
pub(crate) fn final_score(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    loss: Option<&Loss>,
    thr2: f64,
    mut mask: Option<&mut [bool]>,
) -> FinalScore {
    let mut acc = loss.map(CostSum::new);
    let mut inliers = 0usize;
    let mut sq_sum = 0.0;
    for_each_residual(model, image, k, pose, |i, e| {
        if let Some(a) = acc.as_mut() {
            a.add(e);
        }
        let is_in = e < thr2;
        if is_in {
            inliers += 1;
            sq_sum += e;
        }
        if let Some(m) = mask.as_deref_mut()
            && let Some(slot) = m.get_mut(i)
        {
            *slot = is_in;
        }
        true
    });
    FinalScore {
        cost: match (acc, loss) {
            (Some(a), Some(l)) => a.total(l),
            _ => 0.0,
        },
        inliers,
        sq_sum,
    }
}

/// One Gauss-Newton step (LM at the initial damping) of `loss` over all points from `pose`:
/// the candidate pose and the cost at `pose` (px²), to be compared with the candidate's cost
/// from [`final_score`]. `None` when fewer than 3 points are under the cutoff or the system is
/// singular.
pub(crate) fn gauss_newton_step(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    loss: &Loss,
) -> Option<(Pose, f64)> {
    let ev = evaluate::<true>(model, image, k, pose, loss);
    if ev.used < 3 {
        return None;
    }
    let step = damped_step(&ev, LAMBDA0)?;
    Some((apply(pose, &step), ev.cost))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The product form of the Cauchy cost (renormalised by powers of two, one `log` a pass)
    /// equals the sum of one `log1p` per point, over enough points at the largest factor that
    /// the product is renormalised many times, and with a scale so small that every point takes
    /// its own `log1p`; points at or beyond the cutoff count ρ(cutoff²).
    #[test]
    fn cauchy_cost_product_form_matches_per_point_logs() {
        for (cutoff2, c2) in [(81.0, 9.0), (81.0, 0.5), (81.0, 1e-130), (4.0, 4.0)] {
            let loss = Loss {
                cutoff2,
                cauchy_c2: Some(c2),
            };
            let mut acc = CostSum::new(&loss);
            let mut direct = 0.0;
            for i in 0..5000u32 {
                // residuals up to just under the cutoff, every 7th one beyond it
                let e = if i % 7 == 3 {
                    cutoff2 * 1.5
                } else {
                    cutoff2 * (f64::from(i % 100) / 100.0)
                };
                acc.add(e);
                direct += loss.rho(e);
            }
            let total = acc.total(&loss);
            assert!(
                (total - direct).abs() <= 1e-12 * direct.abs(),
                "c² {c2}: product form {total}, per point {direct}"
            );
            assert_eq!(acc.inliers + acc.outside, 5000);
        }
        let (m, e) = split_exponent(3.0 * libm::exp2(600.0));
        assert_eq!((m, e), (1.5, 601));
    }

    /// The normal equations' gradient Jᵀr is half the derivative of the cost Σ r² (central
    /// differences along each of the six update parameters), at a pose off the optimum.
    #[test]
    fn gradient_matches_finite_differences_of_the_cost() {
        let k = CameraIntrinsics::new(572.4114, 573.57043, 325.2611, 242.04899);
        let truth = Pose {
            rotation: linalg::exp_so3([0.3, -0.5, 0.2]),
            translation_mm: [20.0, -10.0, 900.0],
        };
        let mut model = [[0.0; 3]; 50];
        let mut image = [[0.0; 2]; 50];
        for (i, (m, u)) in model.iter_mut().zip(image.iter_mut()).enumerate() {
            *m = [
                ((i * 37) % 100) as f64 - 50.0,
                ((i * 53) % 80) as f64 - 40.0,
                ((i * 29) % 60) as f64 - 30.0,
            ];
            let x = linalg::add(linalg::mat_vec(&truth.rotation, *m), truth.translation_mm);
            *u = [k.fx * x[0] / x[2] + k.cx, k.fy * x[1] / x[2] + k.cy];
        }
        let start = apply(&truth, &[1e-3, -2e-3, 5e-4, 0.5, -0.3, 2.0]);
        for loss in [
            Loss::truncated(1e6),
            Loss {
                cutoff2: 1e6,
                cauchy_c2: Some(81.0),
            },
        ] {
            let ev = evaluate::<true>(&model, &image, &k, &start, &loss);
            for i in 0..6 {
                let h = if i < 3 { 1e-7 } else { 1e-5 };
                let mut d = [0.0; 6];
                d[i] = h;
                let cp = evaluate::<false>(&model, &image, &k, &apply(&start, &d), &loss).cost;
                d[i] = -h;
                let cm = evaluate::<false>(&model, &image, &k, &apply(&start, &d), &loss).cost;
                let fd = (cp - cm) / (2.0 * h);
                assert!(
                    (fd - 2.0 * ev.g[i]).abs() <= 1e-5 * fd.abs().max(1.0),
                    "parameter {i}: finite difference {fd}, 2 g {}",
                    2.0 * ev.g[i]
                );
            }
        }
    }
}
