//! MSAC scoring of a pose (SPEC 8): the squared reprojection error r² of every point
//! ([`scoring_residual_sq`], infinity behind the camera), the truncated cost Σ min(r², τ²) with
//! its inlier count, and the variants RANSAC runs per hypothesis: with an early stop once the
//! cost passes a bail, with the count in the adaptive stop's band, collecting the points under
//! the refinement's cutoff.
//!
//! Every pass gives the same bits on every path: one point at a time
//! (`for_each_residual_portable`), two at a time on the baseline vector unit (SSE2 on x86_64,
//! NEON on aarch64) and four at a time on AVX2 (x86_64, run-time detection: [`crate::pnp::cpu`]),
//! each computing a point with the same IEEE operations in the same order and adding the cost
//! terms in point order (tested). The vector passes project their points with the
//! per-architecture `frame` and `project` of the normal-equation passes (`refine/normal_eq.rs`).
//!
//! Each pass keeps a `_baseline` twin (its SSE2 / NEON body) beside the dispatcher that picks
//! AVX2: the tests run both paths in one process without a process-wide switch, and folding the
//! twins into their dispatchers was not shown to cost no speed (benches/LOG.md, PnP).

use super::refine::Candidates;
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
use super::refine::normal_eq;
use super::{CameraIntrinsics, Pose};

/// Depth below which a camera-frame point counts as behind the camera (mm).
pub(crate) const MIN_DEPTH_MM: f64 = 1e-9;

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

/// Calls `f(i, r²)` for every point i in order (r² of [`scoring_residual_sq`]) until `f`
/// returns false: the one loop of every scoring pass. On x86_64 (SSE2) and aarch64 (NEON) the
/// residuals are computed two at a time (the same operations per lane, so the same bits; tested).
#[inline(always)]
pub(crate) fn for_each_residual<F: FnMut(usize, f64) -> bool>(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    f: F,
) {
    #[cfg(target_arch = "x86_64")]
    if super::cpu::avx2_active() {
        // SAFETY: the CPU has AVX2 (run-time detection).
        #[allow(unsafe_code)]
        unsafe {
            return avx2::for_each_residual(model, image, k, pose, f);
        }
    }
    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
    {
        // SAFETY: SSE2 / NEON are in the x86_64 / aarch64 baselines; the call is `unsafe` only
        // because the callee is a `target_feature` function.
        #[allow(unsafe_code)]
        unsafe {
            simd::for_each_residual(model, image, k, pose, f)
        }
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    for_each_residual_portable(model, image, k, pose, f)
}

/// [`for_each_residual`] one point at a time.
#[cfg_attr(any(target_arch = "x86_64", target_arch = "aarch64"), allow(dead_code))]
#[inline(always)]
pub(in crate::pnp) fn for_each_residual_portable<F: FnMut(usize, f64) -> bool>(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    mut f: F,
) {
    for (i, (p, u)) in model.iter().zip(image.iter()).enumerate() {
        if !f(i, scoring_residual_sq(pose, k, p, u)) {
            return;
        }
    }
}

/// MSAC cost (px²) and inlier count of `pose`. Stops early, returning a cost above `bail`, once
/// the partial cost exceeds `bail` (the AVX2 pass tests it every four points: the same
/// decisions, other partial sums; the inlier count is then partial too).
///
/// (The MSAC term is written out in each scoring pass: a shared helper returning the term and
/// the inlier flag compiled to slower loops, up to 16 % of a call at 60 % outliers, measured.)
#[inline]
pub(crate) fn msac_cost(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    thr2: f64,
    bail: f64,
) -> (f64, usize) {
    #[cfg(target_arch = "x86_64")]
    if super::cpu::avx2_active() {
        // SAFETY: the CPU has AVX2 (run-time detection).
        #[allow(unsafe_code)]
        let (c, i, _) = unsafe {
            avx2::msac_scores::<false, false>(model, image, k, pose, (thr2, 0.0, 0.0), bail, None)
        };
        return (c, i);
    }
    msac_cost_baseline(model, image, k, pose, thr2, bail)
}

/// [`msac_cost`] on the baseline passes.
#[inline]
fn msac_cost_baseline(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    thr2: f64,
    bail: f64,
) -> (f64, usize) {
    let mut cost = 0.0;
    let mut inl = 0usize;
    for_each_residual(model, image, k, pose, |_, e| {
        if e < thr2 {
            cost += e;
            inl += 1;
        } else {
            cost += thr2;
        }
        cost <= bail
    });
    (cost, inl)
}

/// [`msac_cost`] that also collects the points with r² under `cut2` into `under_cut` (cleared
/// first; complete only when the pass did not stop early, i.e. the cost is at most `bail`).
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) fn msac_cost_collect(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    thr2: f64,
    cut2: f64,
    bail: f64,
    under_cut: &mut Candidates,
) -> (f64, usize) {
    #[cfg(target_arch = "x86_64")]
    if super::cpu::avx2_active() {
        // SAFETY: the CPU has AVX2 (run-time detection).
        #[allow(unsafe_code)]
        let (c, i, _) = unsafe {
            avx2::msac_scores::<false, true>(
                model,
                image,
                k,
                pose,
                (thr2, 0.0, cut2),
                bail,
                Some(under_cut),
            )
        };
        return (c, i);
    }
    msac_cost_collect_baseline(model, image, k, pose, thr2, cut2, bail, under_cut)
}

/// [`msac_cost_collect`] on the baseline passes.
#[inline]
#[allow(clippy::too_many_arguments)]
fn msac_cost_collect_baseline(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    thr2: f64,
    cut2: f64,
    bail: f64,
    under_cut: &mut Candidates,
) -> (f64, usize) {
    let mut cost = 0.0;
    let mut inl = 0usize;
    under_cut.clear();
    for_each_residual(model, image, k, pose, |i, e| {
        if e < thr2 {
            cost += e;
            inl += 1;
        } else {
            cost += thr2;
        }
        if e < cut2 {
            under_cut.offer(i);
        }
        cost <= bail
    });
    (cost, inl)
}

/// MSAC cost (px²), inlier count and the count of the points with r² under `band2` (the
/// adaptive stop's band) of `pose`, stopping early as [`msac_cost`] does. After an early stop
/// the counts are partial: those of the points up to the end of the group of four (from the
/// first point) in which the cost passed `bail`, or up to the point where it did after the last
/// whole group, on every path alike (the AVX2 pass tests the bail once per group).
#[inline]
pub(crate) fn msac_cost_band(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    thr2: f64,
    band2: f64,
    bail: f64,
) -> (f64, usize, usize) {
    #[cfg(target_arch = "x86_64")]
    if super::cpu::avx2_active() {
        // SAFETY: the CPU has AVX2 (run-time detection).
        #[allow(unsafe_code)]
        return unsafe {
            avx2::msac_scores::<true, false>(model, image, k, pose, (thr2, band2, 0.0), bail, None)
        };
    }
    msac_cost_band_baseline(model, image, k, pose, thr2, band2, bail)
}

/// [`msac_cost_band`] on the baseline passes.
#[inline]
fn msac_cost_band_baseline(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    thr2: f64,
    band2: f64,
    bail: f64,
) -> (f64, usize, usize) {
    let mut cost = 0.0;
    let mut inl = 0usize;
    let mut band = 0usize;
    let whole = model.len().min(image.len()) / 4 * 4;
    for_each_residual(model, image, k, pose, |i, e| {
        if e < thr2 {
            cost += e;
            inl += 1;
        } else {
            cost += thr2;
        }
        band += (e < band2) as usize;
        // within a whole group of four, the bail is tested at its last point only
        cost <= bail || (i < whole && (i + 1) % 4 != 0)
    });
    (cost, inl, band)
}

/// MSAC cost (px²) and inlier count of `pose` as [`msac_cost`] (no early exit), with the count
/// of the points with r² under `band2` (the adaptive stop's band), collecting the points with
/// r² under `cut2` (the final refinement's cutoff) into `under_cut` (cleared first), in the same
/// pass.
#[allow(clippy::too_many_arguments)]
pub(crate) fn msac_cost_counts(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    thr2: f64,
    band2: f64,
    cut2: f64,
    under_cut: &mut Candidates,
) -> (f64, usize, usize) {
    #[cfg(target_arch = "x86_64")]
    if super::cpu::avx2_active() {
        // SAFETY: the CPU has AVX2 (run-time detection).
        #[allow(unsafe_code)]
        return unsafe {
            avx2::msac_scores::<true, true>(
                model,
                image,
                k,
                pose,
                (thr2, band2, cut2),
                f64::INFINITY,
                Some(under_cut),
            )
        };
    }
    msac_cost_counts_baseline(model, image, k, pose, thr2, band2, cut2, under_cut)
}

/// [`msac_cost_counts`] on the baseline passes.
#[inline]
#[allow(clippy::too_many_arguments)]
fn msac_cost_counts_baseline(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    thr2: f64,
    band2: f64,
    cut2: f64,
    under_cut: &mut Candidates,
) -> (f64, usize, usize) {
    let mut cost = 0.0;
    let mut inl = 0usize;
    let mut band = 0usize;
    under_cut.clear();
    for_each_residual(model, image, k, pose, |i, e| {
        if e < thr2 {
            cost += e;
            inl += 1;
        } else {
            cost += thr2;
        }
        band += (e < band2) as usize;
        if e < cut2 {
            under_cut.offer(i);
        }
        true
    });
    (cost, inl, band)
}

/// Collects the points with r² under `cut2` (px²) under `pose` into `under_cut` (cleared first).
pub(crate) fn collect_under(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    cut2: f64,
    under_cut: &mut Candidates,
) {
    under_cut.clear();
    for_each_residual(model, image, k, pose, |i, e| {
        if e < cut2 {
            under_cut.offer(i);
        }
        true
    });
}

/// The baseline residual loop, two points at a time, written once for the 2 x f64 vector
/// modules of [`normal_eq`] (their `frame`, `project` and `lanes`); `$feature` is the module's
/// target feature.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
macro_rules! two_lane_residuals {
    ($feature:literal) => {
        /// [`super::for_each_residual`] two points at a time: per lane the operations of
        /// `scoring_residual_sq` (1/z is computed for a point behind the camera too, and
        /// replaced by infinity), and `f` is called in point order.
        #[target_feature(enable = $feature)]
        pub(in crate::pnp) fn for_each_residual<F: FnMut(usize, f64) -> bool>(
            model: &[[f64; 3]],
            image: &[[f64; 2]],
            k: &CameraIntrinsics,
            pose: &Pose,
            mut f: F,
        ) {
            let fr = frame(pose, k);
            let n = model.len().min(image.len());
            let mut i = 0;
            while i + 1 < n {
                let pr = project(&fr, (&model[i], &model[i + 1]), (&image[i], &image[i + 1]));
                let (e, z) = (lanes(pr.e), lanes(pr.z));
                for l in 0..2 {
                    let el = if z[l] > MIN_DEPTH_MM {
                        e[l]
                    } else {
                        f64::INFINITY
                    };
                    if !f(i + l, el) {
                        return;
                    }
                }
                i += 2;
            }
            if i < n {
                f(i, super::scoring_residual_sq(pose, k, &model[i], &image[i]));
            }
        }
    };
}

/// The residual loop on SSE2 (x86_64 baseline).
#[cfg(target_arch = "x86_64")]
pub(in crate::pnp) mod sse2 {
    use super::MIN_DEPTH_MM;
    use super::normal_eq::sse2::{frame, lanes, project};
    use crate::pnp::{CameraIntrinsics, Pose};

    two_lane_residuals!("sse2");
}

/// The residual loop on NEON (aarch64 baseline).
#[cfg(target_arch = "aarch64")]
pub(in crate::pnp) mod neon {
    use super::MIN_DEPTH_MM;
    use super::normal_eq::neon::{frame, lanes, project};
    use crate::pnp::{CameraIntrinsics, Pose};

    two_lane_residuals!("neon");
}

#[cfg(target_arch = "aarch64")]
pub(in crate::pnp) use neon as simd;
/// The residual loop of this target's baseline vector unit: SSE2 on x86_64, NEON on aarch64.
#[cfg(target_arch = "x86_64")]
pub(in crate::pnp) use sse2 as simd;

/// The scoring passes on AVX2, four points at a time (x86_64 CPUs that have it).
#[cfg(target_arch = "x86_64")]
pub(in crate::pnp) mod avx2 {
    use super::normal_eq::avx2::{frame, lanes, project, splat};
    use super::{Candidates, MIN_DEPTH_MM};
    use crate::pnp::{CameraIntrinsics, Pose};
    use core::arch::x86_64::{
        _CMP_GT_OQ, _CMP_LT_OQ, _mm256_blendv_pd, _mm256_cmp_pd, _mm256_movemask_pd,
    };

    /// [`super::for_each_residual`] four points at a time (the same r² bits as the scoring
    /// passes' scalar and SSE2 arithmetic), `f` called in point order.
    #[target_feature(enable = "avx2")]
    pub(in crate::pnp) fn for_each_residual<F: FnMut(usize, f64) -> bool>(
        model: &[[f64; 3]],
        image: &[[f64; 2]],
        k: &CameraIntrinsics,
        pose: &Pose,
        mut f: F,
    ) {
        let fr = frame(pose, k);
        let n = model.len().min(image.len());
        let mut i = 0;
        while i + 4 <= n {
            let pr = project(
                &fr,
                [&model[i], &model[i + 1], &model[i + 2], &model[i + 3]],
                [&image[i], &image[i + 1], &image[i + 2], &image[i + 3]],
            );
            let (e, z) = (lanes(pr.e), lanes(pr.z));
            for l in 0..4 {
                let el = if z[l] > MIN_DEPTH_MM {
                    e[l]
                } else {
                    f64::INFINITY
                };
                if !f(i + l, el) {
                    return;
                }
            }
            i += 4;
        }
        while i < n {
            let e = super::scoring_residual_sq(pose, k, &model[i], &image[i]);
            if !f(i, e) {
                return;
            }
            i += 1;
        }
    }

    /// The MSAC scoring passes ([`super::msac_cost`], `msac_cost_collect`, `msac_cost_band`, `msac_cost_counts`)
    /// four points at a time: cost Σ min(r², τ²) (a point behind the camera counts τ²) added in
    /// point order, so the same bits as one point at a time; the inliers (r² < `thr2`), with
    /// `BAND` the count under `band2`, with `COLLECT` the points under `cut2` offered to
    /// `under_cut` in order (cleared first; `COLLECT` and a `None` collect nothing). The test against `bail` is made after each group of
    /// four: the cost only grows, so the pass stops, with a cost above `bail`, in the same cases
    /// as a test per point (only the partial sums returned then differ, which every caller
    /// reads as "worse than `bail`").
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(in crate::pnp) fn msac_scores<const BAND: bool, const COLLECT: bool>(
        model: &[[f64; 3]],
        image: &[[f64; 2]],
        k: &CameraIntrinsics,
        pose: &Pose,
        (thr2, band2, cut2): (f64, f64, f64),
        bail: f64,
        mut under_cut: Option<&mut Candidates>,
    ) -> (f64, usize, usize) {
        let fr = frame(pose, k);
        let (vthr, vband, vcut) = (splat(thr2), splat(band2), splat(cut2));
        let (vmin, vinf) = (splat(MIN_DEPTH_MM), splat(f64::INFINITY));
        let mut cost = 0.0;
        let mut inl = 0usize;
        let mut band = 0usize;
        if COLLECT && let Some(c) = under_cut.as_deref_mut() {
            c.clear();
        }
        let n = model.len().min(image.len());
        let mut i = 0;
        while i + 4 <= n {
            let pr = project(
                &fr,
                [&model[i], &model[i + 1], &model[i + 2], &model[i + 3]],
                [&image[i], &image[i + 1], &image[i + 2], &image[i + 3]],
            );
            // r², infinity behind the camera (as the scalar passes)
            let e = _mm256_blendv_pd(vinf, pr.e, _mm256_cmp_pd::<_CMP_GT_OQ>(pr.z, vmin));
            let under = _mm256_cmp_pd::<_CMP_LT_OQ>(e, vthr);
            let t = lanes(_mm256_blendv_pd(vthr, e, under));
            cost += t[0];
            cost += t[1];
            cost += t[2];
            cost += t[3];
            inl += _mm256_movemask_pd(under).count_ones() as usize;
            if BAND {
                let m = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(e, vband));
                band += m.count_ones() as usize;
            }
            if COLLECT && let Some(c) = under_cut.as_deref_mut() {
                let mut m = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(e, vcut)) as u32;
                while m != 0 {
                    c.offer(i + m.trailing_zeros() as usize);
                    m &= m - 1;
                }
            }
            if !(cost <= bail) {
                return (cost, inl, band);
            }
            i += 4;
        }
        while i < n {
            let e = super::scoring_residual_sq(pose, k, &model[i], &image[i]);
            if e < thr2 {
                cost += e;
                inl += 1;
            } else {
                cost += thr2;
            }
            if BAND {
                band += (e < band2) as usize;
            }
            if COLLECT
                && e < cut2
                && let Some(c) = under_cut.as_deref_mut()
            {
                c.offer(i);
            }
            if !(cost <= bail) {
                break;
            }
            i += 1;
        }
        (cost, inl, band)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pnp::linalg;
    use crate::pnp::refine::SUBSET_CAP;

    /// The scoring passes (AVX2 where the CPU has it, four points a group) against their
    /// baseline versions and a plain per-point reference: the same cost bits, inliers, band
    /// counts and collected points when the pass runs to the end, and the same "worse than
    /// `bail`" decision when it stops early; on every length from 0 to 13 (the tails of a group)
    /// and longer ones, with points behind the camera and far off.
    #[test]
    fn scoring_passes_agree_with_a_per_point_reference() {
        let k = CameraIntrinsics::new(572.4, 573.6, 325.3, 242.0);
        let pose = Pose {
            rotation: linalg::exp_so3([0.2, -0.3, 0.1]),
            translation_mm: [10.0, -5.0, 800.0],
        };
        let mut rng = crate::pnp::SplitMix64::new(5);
        let mut u = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        let (mut model, mut image) = (std::vec::Vec::new(), std::vec::Vec::new());
        for i in 0..1003 {
            let mut p = [u() * 200.0, u() * 200.0, u() * 200.0];
            if i % 11 == 4 {
                p[2] = -3000.0; // behind the camera
            }
            let x = linalg::add(linalg::mat_vec(&pose.rotation, p), pose.translation_mm);
            let spread = if i % 3 == 1 { 40.0 } else { 4.0 };
            let z = if x[2].abs() > 1.0 { x[2] } else { 1.0 };
            model.push(p);
            image.push([
                k.fx * x[0] / z + k.cx + u() * spread,
                k.fy * x[1] / z + k.cy + u() * spread,
            ]);
        }
        let (thr2, band2, cut2) = (9.0, 36.0, 81.0);
        let lens = (0..=13).chain([64, 101, 1003]);
        for n in lens {
            let (m, im) = (&model[..n], &image[..n]);
            // the reference: one point at a time, no early stop
            let (mut cost, mut inl, mut band) = (0.0f64, 0usize, 0usize);
            let mut under = std::vec::Vec::new();
            for_each_residual_portable(m, im, &k, &pose, |i, e| {
                if e < thr2 {
                    cost += e;
                    inl += 1;
                } else {
                    cost += thr2;
                }
                band += (e < band2) as usize;
                if e < cut2 {
                    under.push(i as u32);
                }
                true
            });
            let mut c1 = Candidates::new();
            let mut c2 = Candidates::new();
            let r = [
                msac_cost(m, im, &k, &pose, thr2, f64::INFINITY),
                msac_cost_baseline(m, im, &k, &pose, thr2, f64::INFINITY),
            ];
            for (c, i) in r {
                assert_eq!((c.to_bits(), i), (cost.to_bits(), inl), "n {n}");
            }
            let r = [
                msac_cost_counts(m, im, &k, &pose, thr2, band2, cut2, &mut c1),
                msac_cost_counts_baseline(m, im, &k, &pose, thr2, band2, cut2, &mut c2),
            ];
            for (c, i, b) in r {
                assert_eq!((c.to_bits(), i, b), (cost.to_bits(), inl, band), "n {n}");
            }
            let want: std::vec::Vec<u32> = if under.len() <= SUBSET_CAP {
                under.clone()
            } else {
                std::vec::Vec::from(c2.indices())
            };
            assert_eq!(c1.indices(), &want[..], "n {n}");
            assert_eq!(c2.indices(), &want[..], "n {n}");
            // early stops: a bail under, at and over the full cost
            for bail in [cost * 0.3, cost * 0.9, cost, cost * 1.1] {
                // the band pass's partial counts, from the definition
                let (mut pc, mut pi, mut pb) = (0.0f64, 0usize, 0usize);
                let whole = n / 4 * 4;
                for_each_residual_portable(m, im, &k, &pose, |i, e| {
                    if e < thr2 {
                        pc += e;
                        pi += 1;
                    } else {
                        pc += thr2;
                    }
                    pb += (e < band2) as usize;
                    pc <= bail || (i < whole && (i + 1) % 4 != 0)
                });
                let r = [
                    msac_cost_band(m, im, &k, &pose, thr2, band2, bail),
                    msac_cost_band_baseline(m, im, &k, &pose, thr2, band2, bail),
                ];
                for (j, (c, i, b)) in r.into_iter().enumerate() {
                    assert_eq!(
                        (c.to_bits(), i, b),
                        (pc.to_bits(), pi, pb),
                        "n {n} bail {bail} band pass {j}"
                    );
                }
                let r = [
                    msac_cost(m, im, &k, &pose, thr2, bail),
                    msac_cost_baseline(m, im, &k, &pose, thr2, bail),
                    msac_cost_collect(m, im, &k, &pose, thr2, cut2, bail, &mut c1),
                    msac_cost_collect_baseline(m, im, &k, &pose, thr2, cut2, bail, &mut c2),
                ];
                for (j, (c, i)) in r.into_iter().enumerate() {
                    assert_eq!(c <= bail, cost <= bail, "n {n} bail {bail} pass {j}");
                    if cost <= bail {
                        assert_eq!((c.to_bits(), i), (cost.to_bits(), inl), "n {n} pass {j}");
                    } else {
                        assert!(c > bail);
                    }
                }
                if cost <= bail {
                    assert_eq!(c1.indices(), &want[..], "n {n}");
                    assert_eq!(c2.indices(), &want[..], "n {n}");
                }
            }
        }
    }
}
