//! Decoding with every sign convention (SPEC 6 + 8): the paper's symmetry loss cannot tell a
//! crop's signs from their negation, so [`best_pose`] decodes the points with each of the
//! `2^|A|` [`SignFlips`] variants of the symmetric axes, runs RANSAC-PnP on each decoding and keeps
//! the best pose; [`best_pose_with`] can first rescale the codes about their mean (with a
//! [`SurfaceTable`]).

use super::{ColorCodeSpec, SignFlips};
use crate::estimator::PointBuffers;
use crate::pnp::{CameraIntrinsics, PnpError, PoseEstimate, RansacParams, solve_pnp_ransac};
use crate::posestage::{RESCALE_MIN_GAIN, RESCALE_POINTS, RESCALE_RANGE, SurfaceTable};

/// Stage 8: decodes the `n` points of `pts` with each sign convention of `spec`'s symmetric axes
/// (SPEC 6), optionally moves them onto the surface, and runs RANSAC-PnP on each decoding;
/// returns the pose with the most inliers (then the lower RMS) and its sign flips, or the error of
/// the first decoding. Points whose decode fails (a NaN code) are dropped from `pts`.
pub fn best_pose<const N: usize>(
    spec: &ColorCodeSpec,
    pts: &mut PointBuffers<N>,
    n: usize,
    camera: &CameraIntrinsics,
    ransac: &RansacParams,
    surface: Option<&SurfaceTable<'_>>,
) -> (Result<PoseEstimate, PnpError>, u8) {
    best_pose_with(spec, pts, n, camera, ransac, surface, false)
}

/// [`best_pose`] with the settings of [`PoseStageParams`](crate::posestage::PoseStageParams)
/// that act on the decoding:
/// `rescale_codes` (with `surface`).
pub fn best_pose_with<const N: usize>(
    spec: &ColorCodeSpec,
    pts: &mut PointBuffers<N>,
    n: usize,
    camera: &CameraIntrinsics,
    ransac: &RansacParams,
    surface: Option<&SurfaceTable<'_>>,
    rescale_codes: bool,
) -> (Result<PoseEstimate, PnpError>, u8) {
    let mut n = n.min(N);
    let mut best: Option<(PoseEstimate, SignFlips)> = None;
    let mut first_err = PnpError::TooFewPoints { needed: 4, got: n };
    for (v, flips) in spec.sign_variants().enumerate() {
        let scale = match surface {
            Some(t) if rescale_codes => code_scale(spec, pts, n, flips, t),
            _ => None,
        };
        let mut m = 0usize;
        for i in 0..n {
            let code = match scale {
                Some((mean, f)) => scaled_code(pts.code[i], mean, f),
                None => pts.code[i],
            };
            // Every sampled point is on the object, so the decode succeeds; a NaN code would
            // drop the point (the image point is moved along to keep the pairs aligned).
            if let Some(x) = spec.decode_prediction(code, pts.sym[i], flips) {
                let x = [f64::from(x[0]), f64::from(x[1]), f64::from(x[2])];
                // A window mean lies inside a curved surface (a mean of its points), where it
                // projects; only a pixel's own code is moved onto the surface.
                pts.model_mm[m] = match surface {
                    Some(t) if !pts.averaged[i] => t.snap(x),
                    _ => x,
                };
                pts.averaged[m] = pts.averaged[i];
                pts.crop_px[m] = pts.crop_px[i];
                pts.image_px[m] = pts.image_px[i];
                pts.code[m] = pts.code[i];
                pts.sym[m] = pts.sym[i];
                m += 1;
            }
        }
        pts.len = m;
        n = m;
        match solve_pnp_ransac(&pts.model_mm[..m], &pts.image_px[..m], camera, ransac, None) {
            Ok(p) => {
                let better = match &best {
                    None => true,
                    Some((b, _)) => {
                        p.inliers > b.inliers || (p.inliers == b.inliers && p.rms_px < b.rms_px)
                    }
                };
                if better {
                    best = Some((p, flips));
                }
            }
            Err(e) => {
                if v == 0 {
                    first_err = e;
                }
            }
        }
    }
    match best {
        Some((p, f)) => (Ok(p), f.0),
        None => (Err(first_err), 0),
    }
}

/// `mean + f (code - mean)`, per channel.
fn scaled_code(code: [f32; 3], mean: [f64; 3], f: f64) -> [f32; 3] {
    [0, 1, 2].map(|i| (mean[i] + f * (f64::from(code[i]) - mean[i])) as f32)
}

/// The mean code of the first `n` points and the factor about it that puts their decodings
/// (sign flips `flips`) closest to the surface, measured on the points with their own codes (a
/// window mean lies inside a curved surface; all points when every code is one); `None`
/// without finite points, or when the best factor lowers the cost at 1 by less than
/// [`RESCALE_MIN_GAIN`] (noisy codes, where the minimum is shallow and biased).
fn code_scale<const N: usize>(
    spec: &ColorCodeSpec,
    pts: &PointBuffers<N>,
    n: usize,
    flips: SignFlips,
    table: &SurfaceTable<'_>,
) -> Option<([f64; 3], f64)> {
    let n = n.min(N);
    let mut mean = [0f64; 3];
    let mut count = 0usize;
    for c in &pts.code[..n] {
        if c.iter().all(|v| v.is_finite()) {
            for i in 0..3 {
                mean[i] += f64::from(c[i]);
            }
            count += 1;
        }
    }
    if count == 0 {
        return None;
    }
    mean = mean.map(|v| v / count as f64);
    let own = pts.averaged[..n].iter().filter(|a| !**a).count();
    let use_all = own == 0;
    let step = (if use_all { n } else { own })
        .div_ceil(RESCALE_POINTS)
        .max(1);
    let l = f64::from(spec.box_size[0].max(spec.box_size[1]).max(spec.box_size[2]));
    let cap = (0.05 * l) * (0.05 * l);
    let cost = |f: f64| -> f64 {
        let mut sum = 0.0;
        let chosen = (0..n).filter(|&i| use_all || !pts.averaged[i]);
        for i in chosen.step_by(step) {
            let code = scaled_code(pts.code[i], mean, f);
            if let Some(x) = spec.decode_prediction(code, pts.sym[i], flips) {
                let p = [f64::from(x[0]), f64::from(x[1]), f64::from(x[2])];
                let q = table.snap(p);
                let d: f64 = (0..3).map(|k| (p[k] - q[k]) * (p[k] - q[k])).sum();
                sum += d.min(cap);
            }
        }
        sum
    };
    // Grid search, then golden-section refinement around the best grid point.
    let (lo, hi) = RESCALE_RANGE;
    let steps = 9usize;
    let h = (hi - lo) / steps as f64;
    let mut best = (f64::INFINITY, 1.0);
    for k in 0..=steps {
        let f = lo + h * k as f64;
        let c = cost(f);
        if c < best.0 {
            best = (c, f);
        }
    }
    let (mut a, mut b) = ((best.1 - h).max(lo), (best.1 + h).min(hi));
    let g = 0.5 * (libm::sqrt(5.0) - 1.0);
    let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
    let (mut f1, mut f2) = (cost(x1), cost(x2));
    for _ in 0..8 {
        if f1 <= f2 {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - g * (b - a);
            f1 = cost(x1);
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + g * (b - a);
            f2 = cost(x2);
        }
    }
    let f = if f1 <= f2 { x1 } else { x2 };
    let (c, f) = if cost(f) <= best.0 {
        (cost(f), f)
    } else {
        best
    };
    let at_one = cost(1.0);
    (at_one > 0.0 && (at_one - c) >= RESCALE_MIN_GAIN * at_one).then_some((mean, f))
}
