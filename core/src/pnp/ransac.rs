//! LO-RANSAC with MSAC scoring (structure of PoseLib's `ransac_impl.h`, scoring of RansacLib).
//!
//! Per iteration: draw a sample (splitmix64, duplicates rejected), reject degenerate samples
//! cheaply, solve (P3P: up to 4 poses; EPnP: 1), score each hypothesis with the MSAC cost
//! (early exit once it exceeds the best pose so far). The sample's best hypothesis, when it beats
//! the best pose so far, is locally optimised (LM on the truncated cost; with more than
//! `refine_max_points` points, on an even spread of at most that many of the points within the
//! refinement cutoff, collected by a scoring pass) and kept if it still beats it; so is a sample
//! whose pose does not beat it but explains more points in the stop band than the best pose
//! (`support_lo`, counted by the same early-stopping pass). The adaptive stop is updated from
//! the best pose's inlier count (counted within `stop_band_factor` × the threshold, and never
//! under `min_inliers`, so the search ends once a pose explaining that many points would have
//! been sampled; a final pose with fewer inliers is no consensus). At the end: optional EPnP
//! refit on the inliers, LM refinement (on a subset that the best pose's scoring pass collected,
//! then one Gauss-Newton step over all points whose cost comes with the final scoring pass). With no outliers that is four passes over all points
//! after the checks: the first sample's score, its optimised pose's score, the Gauss-Newton
//! step and the final score.

use heapless::Vec as HVec;

use super::linalg;
use super::refine::{self, Candidates, PointSubset};
use super::rng::SplitMix64;
use super::score::{self, msac_cost};
use super::{
    CameraIntrinsics, MinimalSolver, PnpError, Pose, PoseEstimate, RansacParams, Subset, epnp, p3p,
};

/// The final refinement's LM subset is gathered from the points within this multiple of its
/// loss cutoff (3x the threshold), as the local optimisation's (loss truncated at the
/// threshold) is gathered from within that cutoff: slack for the points that the refined pose
/// comes to explain. Gathered only under the cutoff, a start pose off by a few px keeps out the
/// points it explains worst and converges to the subset's biased optimum; of 1x, 1.5x and 2x on
/// the reference cases, 2x left no cell below the ADD bound (benches/LOG.md, PnP: the final
/// refinement's subset).
const GATHER_FACTOR: f64 = 2.0;

/// [`RansacParams::support_lo`]: the stop-band count a sample's pose must exceed the best
/// pose's by (so by at least 2 points). Measured at N = 16 with complete counts: 0 (any larger
/// count) optimised so many samples that the 40 % outlier cell's tail grew (p99 3.05x its
/// median); 1 and 2 gave the same tails and ADD, 1 one case more at 60 %.
const SUPPORT_MARGIN: usize = 1;

/// Samples drawn at least for a planar model (see [`solve_pnp_ransac`]).
const PLANAR_MIN_ITERATIONS: u32 = 3;

/// Largest supported sample.
const MAX_SAMPLE: usize = 8;
/// Attempts to draw one sample of distinct indices before giving up on the iteration.
const MAX_DRAW_ATTEMPTS: u32 = 100;

/// Iterations the standard formula asks for: log(1 - p) / log(1 - w^s), capped.
fn needed_iterations(inliers: usize, n: usize, s: usize, confidence: f64, cap: u32) -> u32 {
    let w = inliers as f64 / n as f64;
    if w >= 1.0 {
        return 1;
    }
    let mut ws = 1.0;
    for _ in 0..s {
        ws *= w;
    }
    let denom = libm::log1p(-ws);
    if !(denom < 0.0) {
        return cap;
    }
    let k = libm::ceil(libm::log1p(-confidence) / denom);
    if !(k < cap as f64) {
        cap
    } else if k < 1.0 {
        1
    } else {
        k as u32
    }
}

fn draw_sample(rng: &mut SplitMix64, n: usize, s: usize, idx: &mut [usize; MAX_SAMPLE]) -> bool {
    let mut m = 0;
    let mut attempts = 0;
    while m < s {
        let c = rng.below(n);
        if idx[..m].contains(&c) {
            attempts += 1;
            if attempts > MAX_DRAW_ATTEMPTS {
                return false;
            }
            continue;
        }
        idx[m] = c;
        m += 1;
    }
    true
}

/// Robust pose from 2D-3D correspondences: LO-RANSAC (see the module docs of [`super`]).
///
/// `model_mm[i]` (mm, model frame) is seen at `image_px[i]` (px). With `inlier_mask`
/// (length = number of points) the final inliers are written there (true = error under
/// `params.threshold_px`). Needs at least 4 points (and at least the EPnP sample size with
/// [`MinimalSolver::Epnp`]), not all collinear.
///
/// Deterministic: the same inputs and `params.seed` give the same bits. No heap allocation.
pub fn solve_pnp_ransac(
    model_mm: &[[f64; 3]],
    image_px: &[[f64; 2]],
    camera: &CameraIntrinsics,
    params: &RansacParams,
    mut inlier_mask: Option<&mut [bool]>,
) -> Result<PoseEstimate, PnpError> {
    super::validate(model_mm, image_px, camera)?;
    let n = model_mm.len();
    let p = params;
    let params_ok = p.threshold_px > 0.0
        && p.threshold_px.is_finite()
        && p.confidence > 0.0
        && p.confidence < 1.0
        && p.max_iterations >= 1
        && p.refine_cutoff_factor > 0.0
        && p.refine_cutoff_factor.is_finite()
        && p.refine_cauchy_factor >= 0.0
        && p.refine_cauchy_factor.is_finite()
        && p.stop_band_factor >= 1.0
        && p.stop_band_factor.is_finite()
        && (p.solver == MinimalSolver::P3p || (4..=MAX_SAMPLE).contains(&p.epnp_sample_size));
    if !params_ok {
        return Err(PnpError::InvalidParams);
    }
    if let Some(m) = &inlier_mask
        && m.len() != n
    {
        return Err(PnpError::MaskLengthMismatch {
            expected: n,
            got: m.len(),
        });
    }
    let s = p.sample_size();
    let needed = if s > 4 { s } else { 4 };
    if n < needed {
        return Err(PnpError::TooFewPoints { needed, got: n });
    }
    // with fewer points than `min_inliers`, every point must be explained
    let accept = p.min_inliers.max(needed).min(n);
    let (is_collinear, planar) = collinear_or_planar(model_mm);
    if is_collinear {
        return Err(PnpError::Degenerate);
    }
    // A planar model has two minima of the reprojection error (the plane tilted either way
    // about the line of sight), and on clean data the adaptive stop ends after one sample: when
    // its minimal pose lay in the other basin the result stayed there (exact data: 7 of 3,000
    // random planar cases 2e-5 to 2.8 deg off, at 6e-6 to 0.03 px RMS). A few more samples let
    // one from the right basin beat it; non-planar models are not affected.
    let min_iterations = if planar {
        p.min_iterations.max(PLANAR_MIN_ITERATIONS)
    } else {
        p.min_iterations
    };
    let thr2 = p.threshold_px * p.threshold_px;
    let stop_thr = p.threshold_px * p.stop_band_factor;
    let stop_thr2 = stop_thr * stop_thr;
    let cut = p.threshold_px * p.refine_cutoff_factor;
    let cut2 = cut * cut;
    let gather = cut * GATHER_FACTOR;
    let gather2 = gather * gather;
    let cauchy = p.threshold_px * p.refine_cauchy_factor;
    // LM steps on a gathered subset of at most `refine_max_points` points instead of all points
    // (the candidates' indices are u32)
    let subset_lm = p.refine_max_points > 0
        && n > p.refine_max_points.min(refine::SUBSET_CAP)
        && n <= u32::MAX as usize;
    // made (10 KB zeroed) on first use only, then refilled
    let mut subset: Option<PointSubset> = None;
    // The points within the refinement cutoff, collected by the scoring passes themselves: of
    // the hypothesis being scored and the sample's best so far (which one is which swaps), of
    // the locally optimised pose, and of the best pose (what the final refinement starts from).
    let mut scored = [Candidates::new(), Candidates::new()];
    let mut optimised = Candidates::new();
    let mut best_under_cut = Candidates::new();
    let mut best_collected = false;

    let mut rng = SplitMix64::new(p.seed);
    let mut idx = [0usize; MAX_SAMPLE];
    let mut hyps: HVec<Pose, 4> = HVec::new();
    let mut best: Option<(Pose, f64, usize)> = None;
    let mut budget = needed_iterations(accept, n, s, p.confidence, p.max_iterations);
    let mut best_band = 0usize;
    let mut iterations = 0u32;
    while iterations < p.max_iterations && (iterations < budget || iterations < min_iterations) {
        iterations += 1;
        if !draw_sample(&mut rng, n, s, &mut idx) {
            continue;
        }
        hyps.clear();
        match p.solver {
            MinimalSolver::P3p => {
                let x = [model_mm[idx[0]], model_mm[idx[1]], model_mm[idx[2]]];
                if !triangle_ok(&x) {
                    continue;
                }
                let y = [
                    super::bearing(camera, image_px[idx[0]]),
                    super::bearing(camera, image_px[idx[1]]),
                    super::bearing(camera, image_px[idx[2]]),
                ];
                p3p::lambda_twist(&x, &y, &mut hyps);
            }
            MinimalSolver::Epnp => {
                if has_duplicate(model_mm, &idx[..s]) {
                    continue;
                }
                if let Ok(sol) = epnp::epnp(model_mm, image_px, camera, Subset::Indices(&idx[..s]))
                {
                    let _ = hyps.push(sol.pose);
                }
            }
        }
        // Only the best of the sample's poses (P3P gives up to 4) is locally optimised, and only
        // when its own cost beats the best (locally optimised) pose so far, PoseLib's rule; the
        // scoring passes stop at that cost. Optimising every root that beat the best minimal
        // cost had been most of a call's time (benches/LOG.md, PnP).
        let best_cost = match &best {
            Some((_, c, _)) => *c,
            None => f64::INFINITY,
        };
        // (hypothesis, cost, inliers, which of `scored` holds its points under the cutoff)
        let mut sample_best: Option<(usize, f64, usize, Option<usize>)> = None;
        let mut fill = 0usize;
        // The first sample's best pose is always optimised, so its passes collect the points
        // within the cutoff on the way (with no outliers it is the only one; later ones mostly
        // stop early, and collecting in every pass cost 3-8 % at 40-60 % outliers, N >= 200); later
        // optimised poses collect in a pass of their own.
        let collect = subset_lm && best.is_none();
        // (with no local optimisation such a sample could not beat the best pose)
        let trigger = p.support_lo && p.local_optimization_iterations > 0 && best.is_some();
        let mut support: Option<(usize, usize)> = None;
        for (j, h) in hyps.iter().enumerate() {
            let bail = match sample_best {
                Some((_, c, _, _)) if c < best_cost => c,
                _ => best_cost,
            };
            let (cost, inl) = if collect {
                let buf = &mut scored[fill];
                score::msac_cost_collect(model_mm, image_px, camera, h, thr2, cut2, bail, buf)
            } else if trigger {
                let (c, i, b) =
                    score::msac_cost_band(model_mm, image_px, camera, h, thr2, stop_thr2, bail);
                if !(c < bail)
                    && b > best_band + SUPPORT_MARGIN
                    && support.is_none_or(|(_, sb)| b > sb)
                {
                    support = Some((j, b));
                }
                (c, i)
            } else {
                msac_cost(model_mm, image_px, camera, h, thr2, bail)
            };
            if cost < bail {
                sample_best = Some((j, cost, inl, Some(fill).filter(|_| collect)));
                fill = 1 - fill;
            }
        }
        // A sample whose pose does not beat the best cost but explains more points in the stop
        // band than the best pose does, even over the points scored before the pass stopped, is
        // optimised as well (`RansacParams::support_lo`); its pass stopped early, so it is
        // scored again in full
        let sample_best = match (sample_best, support) {
            (None, Some((j, _))) => {
                let h = &hyps[j];
                if subset_lm {
                    let buf = &mut scored[0];
                    let (c, i) = score::msac_cost_collect(
                        model_mm,
                        image_px,
                        camera,
                        h,
                        thr2,
                        cut2,
                        f64::INFINITY,
                        buf,
                    );
                    Some((j, c, i, Some(0)))
                } else {
                    let (c, i) = msac_cost(model_mm, image_px, camera, h, thr2, f64::INFINITY);
                    Some((j, c, i, None))
                }
            }
            (sb, _) => sb,
        };
        let Some((j, cost, inl, collected)) = sample_best else {
            continue;
        };
        let held = match collected {
            Some(b) => b,
            None if subset_lm => {
                score::collect_under(model_mm, image_px, camera, &hyps[j], cut2, &mut scored[0]);
                0
            }
            None => 0,
        };
        let h = &hyps[j];
        let (cand, cand_cost, cand_inl, cand_counts) = if p.local_optimization_iterations > 0 {
            if subset_lm {
                // LM on an even spread of the points within the final refinement's cutoff
                // (wider than the threshold, so that points the optimised pose comes to explain
                // join the truncated cost as they would over all points: gathering the
                // threshold's inliers alone lost a planar case to its flipped pose); its cost
                // is not comparable with the full costs, so one full pass scores the result
                // (and counts the stop band and collects the cutoff's points on the way)
                let sub = subset.get_or_insert_with(PointSubset::new).fill(
                    model_mm,
                    image_px,
                    &scored[held],
                    p.refine_max_points,
                );
                let r = refine::lm_truncated(
                    sub.model(),
                    sub.image(),
                    camera,
                    h,
                    thr2,
                    p.local_optimization_iterations,
                );
                let (c, i, wide) = score::msac_cost_counts(
                    model_mm,
                    image_px,
                    camera,
                    &r.pose,
                    thr2,
                    stop_thr2,
                    gather2,
                    &mut optimised,
                );
                if c <= cost {
                    (r.pose, c, i, Some(wide))
                } else {
                    // the subset's optimum explains all points worse than the sample's pose did
                    // (the final subset then comes from the sample's points within the cutoff)
                    optimised.copy_from(&scored[held]);
                    (*h, cost, inl, None)
                }
            } else {
                let r = refine::lm_truncated(
                    model_mm,
                    image_px,
                    camera,
                    h,
                    thr2,
                    p.local_optimization_iterations,
                );
                (r.pose, r.cost, r.inliers, None)
            }
        } else {
            if subset_lm {
                optimised.copy_from(&scored[held]);
            }
            (*h, cost, inl, None)
        };
        let better = match &best {
            Some((_, c, _)) => cand_cost < *c,
            None => true,
        };
        if better {
            best = Some((cand, cand_cost, cand_inl));
            if subset_lm {
                best_under_cut.copy_from(&optimised);
                best_collected = true;
            }
            let counted = if p.stop_band_factor > 1.0 {
                let wide = match cand_counts {
                    Some(w) => w,
                    None => {
                        msac_cost(model_mm, image_px, camera, &cand, stop_thr2, f64::INFINITY).1
                    }
                };
                wide.max(cand_inl)
            } else {
                cand_inl
            };
            best_band = counted;
            budget = needed_iterations(counted.max(accept), n, s, p.confidence, p.max_iterations);
        }
    }
    let Some((mut pose, mut cost, _)) = best else {
        return Err(PnpError::NoConsensus);
    };
    if p.epnp_refit
        && let Ok(sol) = epnp::epnp(
            model_mm,
            image_px,
            camera,
            Subset::Inliers { pose: &pose, thr2 },
        )
    {
        let (c, _) = msac_cost(model_mm, image_px, camera, &sol.pose, thr2, cost);
        if c < cost {
            pose = sol.pose;
            cost = c;
            best_collected = false;
        }
    }
    let _ = cost;
    if p.refine_iterations > 0 {
        // A soft loss over a wider band than the threshold: the truncated quadratic keeps only
        // the points the current pose already explains and so is biased toward it when σ is a
        // large fraction of the threshold (benches/LOG.md, PnP, "Final refinement loss").
        let loss = refine::Loss {
            cutoff2: cut2,
            cauchy_c2: if cauchy > 0.0 {
                Some(cauchy * cauchy)
            } else {
                None
            },
        };
        if subset_lm {
            if !best_collected {
                score::collect_under(
                    model_mm,
                    image_px,
                    camera,
                    &pose,
                    gather2,
                    &mut best_under_cut,
                );
            }
            let sub = subset.get_or_insert_with(PointSubset::new).fill(
                model_mm,
                image_px,
                &best_under_cut,
                p.refine_max_points,
            );
            pose = refine::lm(
                sub.model(),
                sub.image(),
                camera,
                &pose,
                &loss,
                p.refine_iterations,
            )
            .pose;
            // One Gauss-Newton step on all points from the subset's optimum takes back the
            // precision the subset gave away (in the tests: within 0.15 mm of the all-points
            // optimum, against 1.8-7 mm without it); the candidate's cost comes with the final
            // scoring pass, and the step is kept only if it lowers the cost.
            if let Some((cand, cost_before)) =
                refine::gauss_newton_step(model_mm, image_px, camera, &pose, &loss)
            {
                let score = refine::final_score(
                    model_mm,
                    image_px,
                    camera,
                    &cand,
                    Some(&loss),
                    thr2,
                    inlier_mask.as_deref_mut(),
                );
                if score.cost < cost_before {
                    pose = cand;
                    if score.inliers < accept {
                        return Err(PnpError::NoConsensus);
                    }
                    return Ok(estimate(&pose, &score, iterations));
                }
            }
        } else {
            pose = refine::lm(
                model_mm,
                image_px,
                camera,
                &pose,
                &loss,
                p.refine_iterations,
            )
            .pose;
        }
    }
    let est = finish(
        model_mm,
        image_px,
        camera,
        &pose,
        thr2,
        iterations,
        inlier_mask,
    );
    if est.inliers < accept {
        return Err(PnpError::NoConsensus);
    }
    Ok(est)
}

/// Final scoring: inlier count, RMS over the inliers, optional mask.
pub(crate) fn finish(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    thr2: f64,
    iterations: u32,
    mask: Option<&mut [bool]>,
) -> PoseEstimate {
    let score = refine::final_score(model, image, k, pose, None, thr2, mask);
    estimate(pose, &score, iterations)
}

/// The estimate of `pose` from its final score.
fn estimate(pose: &Pose, score: &refine::FinalScore, iterations: u32) -> PoseEstimate {
    PoseEstimate {
        rotation: pose.rotation,
        translation_mm: pose.translation_mm,
        inliers: score.inliers,
        rms_px: if score.inliers > 0 {
            libm::sqrt(score.sq_sum / score.inliers as f64)
        } else {
            0.0
        },
        iterations,
    }
}

/// Whether three model points span a proper triangle (not collinear, no duplicates).
fn triangle_ok(x: &[[f64; 3]; 3]) -> bool {
    let a = linalg::sub(x[1], x[0]);
    let b = linalg::sub(x[2], x[0]);
    let c = linalg::cross(a, b);
    linalg::norm_sq(c) > 1e-10 * linalg::norm_sq(a) * linalg::norm_sq(b)
}

fn has_duplicate(model: &[[f64; 3]], idx: &[usize]) -> bool {
    for i in 0..idx.len() {
        for j in (i + 1)..idx.len() {
            if model[idx[i]] == model[idx[j]] {
                return true;
            }
        }
    }
    false
}

/// [`collinear_or_planar`]'s first answer, for the tests.
#[cfg(test)]
pub(crate) fn collinear_for_tests(model: &[[f64; 3]]) -> bool {
    collinear_or_planar(model).0
}

/// Whether all model points lie on one line (second principal variance ~0), and whether on
/// one plane (the smallest principal variance under 1e-9 of the largest: planar up to rounding,
/// e.g. under 3 um of spread for a 100 mm object; a thin object is not).
fn collinear_or_planar(model: &[[f64; 3]]) -> (bool, bool) {
    // One pass: the scatter about the first point, S = Σ d dᵀ - s sᵀ / n with d = x - x₀ and
    // s = Σ d (shifting by a point of the set keeps the cancellation small; two passes over
    // the points, mean then scatter, were 3 % of a call at N = 1000).
    let Some(&x0) = model.first() else {
        return (true, false);
    };
    let n = model.len() as f64;
    let mut s = [0.0; 3];
    let mut m = [0.0; 6];
    for x in model {
        let d = linalg::sub(*x, x0);
        s = linalg::add(s, d);
        m[0] += d[0] * d[0];
        m[1] += d[0] * d[1];
        m[2] += d[0] * d[2];
        m[3] += d[1] * d[1];
        m[4] += d[1] * d[2];
        m[5] += d[2] * d[2];
    }
    let c = |a: usize, b: usize, v: f64| v - s[a] * s[b] / n;
    let (c00, c01, c02) = (c(0, 0, m[0]), c(0, 1, m[1]), c(0, 2, m[2]));
    let (c11, c12, c22) = (c(1, 1, m[3]), c(1, 2, m[4]), c(2, 2, m[5]));
    let cov = [[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]];
    let (ev, _) = linalg::sym_eigen::<3>(&cov, 3);
    let collinear = !(ev[2] > 0.0) || !(ev[1] > 1e-12 * ev[2]);
    (collinear, !collinear && !(ev[0] > 1e-9 * ev[2]))
}
