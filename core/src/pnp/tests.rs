//! Tests of the PnP solvers on generated data (std is available under `cfg(test)`).
//! Length: one file of tests only (the solvers' shared generated scenes), no library code.
#![allow(clippy::unwrap_used)]

use super::*;
use proptest::prelude::*;

const K: CameraIntrinsics = CameraIntrinsics::new(572.4114, 573.57043, 325.2611, 242.04899);

struct Gen(SplitMix64);

impl Gen {
    fn new(seed: u64) -> Self {
        Gen(SplitMix64::new(seed))
    }
    fn uniform(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }
    fn gauss(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * core::f64::consts::PI * u2).cos()
    }
    fn rotation(&mut self) -> [[f64; 3]; 3] {
        // Uniform random rotation from a random unit quaternion.
        let q = [self.gauss(), self.gauss(), self.gauss(), self.gauss()];
        linalg::quat_to_mat(q)
    }
}

/// A LINEMOD-like scene: box of `size` mm at depth `depth` mm, random rotation, points
/// uniform in the box (or on its z = 0 plane), projections with Gaussian noise `sigma` px and a
/// fraction `outliers` of image points replaced by uniform positions near the object.
struct Scene {
    pose: Pose,
    model: Vec<[f64; 3]>,
    image: Vec<[f64; 2]>,
    is_outlier: Vec<bool>,
    diameter: f64,
}

fn scene(seed: u64, n: usize, sigma: f64, outliers: f64, planar: bool) -> Scene {
    let mut g = Gen::new(seed);
    let rotation = g.rotation();
    let depth = g.range(500.0, 1200.0);
    let size = [
        g.range(70.0, 130.0),
        g.range(70.0, 130.0),
        g.range(70.0, 130.0),
    ];
    let translation_mm = [
        g.range(-0.2, 0.2) * depth,
        g.range(-0.15, 0.15) * depth,
        depth,
    ];
    let pose = Pose {
        rotation,
        translation_mm,
    };
    let mut model = Vec::new();
    let mut image = Vec::new();
    let mut is_outlier = Vec::new();
    let n_out = (outliers * n as f64).round() as usize;
    for i in 0..n {
        let x = [
            g.range(-0.5, 0.5) * size[0],
            g.range(-0.5, 0.5) * size[1],
            if planar {
                0.0
            } else {
                g.range(-0.5, 0.5) * size[2]
            },
        ];
        let uv = K.project(pose.transform(x)).unwrap();
        let (u, out) = if i < n_out {
            let c = K.project(translation_mm).unwrap();
            let r = 600.0 * 100.0 / depth;
            ([c[0] + g.range(-r, r), c[1] + g.range(-r, r)], true)
        } else {
            (
                [uv[0] + sigma * g.gauss(), uv[1] + sigma * g.gauss()],
                false,
            )
        };
        model.push(x);
        image.push(u);
        is_outlier.push(out);
    }
    // Shuffle deterministically so outliers are not a prefix.
    for i in (1..n).rev() {
        let j = g.0.below(i + 1);
        model.swap(i, j);
        image.swap(i, j);
        is_outlier.swap(i, j);
    }
    let diameter = (size[0] * size[0] + size[1] * size[1] + size[2] * size[2]).sqrt();
    Scene {
        pose,
        model,
        image,
        is_outlier,
        diameter,
    }
}

/// Rotation error in degrees, from the chordal distance (accurate for tiny angles, where the
/// acos of the trace loses half the digits): |Ra - Rb|_F = 2 sqrt(2) sin(θ/2).
fn rot_err_deg(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> f64 {
    let mut f = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            f += (a[i][j] - b[i][j]).powi(2);
        }
    }
    let s = (f.sqrt() / (2.0 * 2f64.sqrt())).min(1.0);
    (2.0 * s.asin()).to_degrees()
}

fn trans_err(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    linalg::norm(linalg::sub(*a, *b))
}

/// ADD over the 8 corners of a box of the scene's extent (as the reference scorer does).
fn add_corners(s: &Scene, est: &Pose) -> f64 {
    add_between(s, est, &s.pose)
}

/// ADD between two poses over the 8 corners of the scene's box.
fn add_between(s: &Scene, a: &Pose, b: &Pose) -> f64 {
    let half = s.diameter / (2.0 * 3f64.sqrt());
    let mut sum = 0.0;
    for c in 0..8 {
        let x = [
            if c & 1 == 0 { -half } else { half },
            if c & 2 == 0 { -half } else { half },
            if c & 4 == 0 { -half } else { half },
        ];
        sum += linalg::norm(linalg::sub(a.transform(x), b.transform(x)));
    }
    sum / 8.0
}

fn assert_orthonormal(r: &[[f64; 3]; 3]) {
    let rtr = linalg::mat_mul(&linalg::transpose(r), r);
    for i in 0..3 {
        for j in 0..3 {
            let e = if i == j { 1.0 } else { 0.0 };
            assert!((rtr[i][j] - e).abs() < 1e-9, "not orthonormal: {r:?}");
        }
    }
    assert!((linalg::det3(r) - 1.0).abs() < 1e-9, "det != 1: {r:?}");
}

#[test]
fn epnp_recovers_exact_pose_for_every_n_from_4_to_50() {
    for n in 4..=50 {
        for rep in 0..5 {
            let s = scene(1000 * n as u64 + rep, n, 0.0, 0.0, false);
            let est = solve_epnp(&s.model, &s.image, &K).unwrap();
            assert_orthonormal(&est.rotation);
            let re = rot_err_deg(&est.rotation, &s.pose.rotation);
            let te = trans_err(&est.translation_mm, &s.pose.translation_mm);
            assert!(re < 1e-5 && te < 1e-4, "n={n} rep={rep} re={re} te={te}");
            assert!(est.rms_px < 1e-6, "n={n} rms={}", est.rms_px);
            assert_eq!(est.inliers, n);
        }
    }
}

#[test]
fn epnp_recovers_planar_objects() {
    for n in [4usize, 5, 8, 20, 100] {
        for rep in 0..5 {
            let s = scene(77 + 31 * n as u64 + rep, n, 0.0, 0.0, true);
            let est = solve_epnp(&s.model, &s.image, &K).unwrap();
            assert_orthonormal(&est.rotation);
            let te = trans_err(&est.translation_mm, &s.pose.translation_mm);
            let re = rot_err_deg(&est.rotation, &s.pose.rotation);
            assert!(re < 1e-4 && te < 1e-3, "planar n={n} re={re} te={te}");
        }
    }
}

#[test]
fn epnp_noise_error_is_bounded() {
    // σ = 1 px, N = 100: median translation error a few mm at ~0.5-1.2 m.
    let mut te = Vec::new();
    for rep in 0..40 {
        let s = scene(5000 + rep, 100, 1.0, 0.0, false);
        let est = solve_epnp(&s.model, &s.image, &K).unwrap();
        te.push(trans_err(&est.translation_mm, &s.pose.translation_mm));
    }
    te.sort_by(|a, b| a.partial_cmp(b).unwrap());
    assert!(te[20] < 10.0, "median te {}", te[20]);
}

#[test]
fn p3p_recovers_exact_pose_and_all_solutions_reproject() {
    let mut found = 0;
    let total = 2000;
    for rep in 0..total {
        let s = scene(90_000 + rep, 3, 0.0, 0.0, false);
        let m = [s.model[0], s.model[1], s.model[2]];
        let u = [s.image[0], s.image[1], s.image[2]];
        let sols = solve_p3p(&m, &u, &K).unwrap();
        assert!(sols.len() <= 4);
        let mut ok = false;
        for p in sols.iter() {
            assert_orthonormal(&p.rotation);
            for i in 0..3 {
                let e = reprojection_sq(p, &K, m[i], u[i]).unwrap().sqrt();
                assert!(e < 1e-5, "solution does not reproject: {e}");
            }
            if rot_err_deg(&p.rotation, &s.pose.rotation) < 1e-6
                && trans_err(&p.translation_mm, &s.pose.translation_mm) < 1e-6
            {
                ok = true;
            }
        }
        if ok {
            found += 1;
        }
    }
    assert!(
        found as f64 >= 0.999 * total as f64,
        "found {found} of {total}"
    );
}

#[test]
fn p3p_rejects_collinear_points() {
    let m = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 0.0, 0.0]];
    let u = [[300.0, 200.0], [310.0, 200.0], [320.0, 200.0]];
    assert_eq!(solve_p3p(&m, &u, &K), Err(PnpError::Degenerate));
}

fn ransac_success_rate(
    n: usize,
    sigma: f64,
    outliers: f64,
    params: &RansacParams,
    cases: u64,
) -> f64 {
    let mut ok = 0;
    for rep in 0..cases {
        let s = scene(777 + 1000 * n as u64 + rep, n, sigma, outliers, false);
        if let Ok(est) = solve_pnp_ransac(&s.model, &s.image, &K, params, None)
            && add_corners(&s, &est.pose()) < 0.1 * s.diameter
        {
            ok += 1;
        }
    }
    ok as f64 / cases as f64
}

#[test]
fn ransac_exact_data_both_solvers() {
    for solver in [MinimalSolver::P3p, MinimalSolver::Epnp] {
        let params = RansacParams {
            solver,
            ..RansacParams::default()
        };
        for n in [4usize, 5, 10, 50, 200] {
            if solver == MinimalSolver::Epnp && n < params.epnp_sample_size {
                continue;
            }
            let s = scene(31 + n as u64, n, 0.0, 0.0, false);
            let mut mask = vec![false; n];
            let est = solve_pnp_ransac(&s.model, &s.image, &K, &params, Some(&mut mask)).unwrap();
            assert_eq!(est.inliers, n);
            assert!(mask.iter().all(|&m| m));
            assert!(est.rms_px < 1e-6, "{solver:?} n={n} rms={}", est.rms_px);
            assert!(rot_err_deg(&est.rotation, &s.pose.rotation) < 1e-5);
            assert!(trans_err(&est.translation_mm, &s.pose.translation_mm) < 1e-4);
        }
    }
}

#[test]
fn ransac_noise_sweep_bounds() {
    // Median translation error grows roughly linearly with σ.
    for (sigma, bound) in [(0.5, 3.0), (1.0, 5.0), (2.0, 10.0)] {
        let mut te = Vec::new();
        for rep in 0..20 {
            let s = scene(4242 + rep, 200, sigma, 0.0, false);
            let est =
                solve_pnp_ransac(&s.model, &s.image, &K, &RansacParams::default(), None).unwrap();
            te.push(trans_err(&est.translation_mm, &s.pose.translation_mm));
            // Nearly every point is an inlier at 3 px for σ <= 1.
            if sigma <= 1.0 {
                assert!(est.inliers >= 190, "σ={sigma} inliers={}", est.inliers);
            }
            assert!(
                est.rms_px < 1.6 * sigma + 0.1,
                "σ={sigma} rms={}",
                est.rms_px
            );
        }
        te.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert!(te[10] < bound, "σ={sigma}: median te {} >= {bound}", te[10]);
    }
}

#[test]
fn stop_band_cuts_iterations_under_heavy_noise_not_accuracy() {
    // σ = 2 px against a 3 px threshold: the textbook stop counts a third of the true inliers as
    // outliers; the 2x band counts them and stops much earlier with the same pose quality.
    let textbook = RansacParams {
        stop_band_factor: 1.0,
        ..RansacParams::default()
    };
    let banded = RansacParams::default();
    assert_eq!(banded.stop_band_factor, 2.0);
    let (mut it_t, mut it_b) = (0u32, 0u32);
    let (mut te_t, mut te_b) = (Vec::new(), Vec::new());
    for rep in 0..20 {
        let s = scene(777 + rep, 200, 2.0, 0.4, false);
        let a = solve_pnp_ransac(&s.model, &s.image, &K, &textbook, None).unwrap();
        let b = solve_pnp_ransac(&s.model, &s.image, &K, &banded, None).unwrap();
        it_t += a.iterations;
        it_b += b.iterations;
        te_t.push(trans_err(&a.translation_mm, &s.pose.translation_mm));
        te_b.push(trans_err(&b.translation_mm, &s.pose.translation_mm));
    }
    assert!(
        2 * it_b < it_t,
        "iterations: banded {it_b}, textbook {it_t}"
    );
    te_t.sort_by(|a, b| a.partial_cmp(b).unwrap());
    te_b.sort_by(|a, b| a.partial_cmp(b).unwrap());
    assert!(
        te_b[10] < 1.2 * te_t[10] + 0.5,
        "median te: banded {} textbook {}",
        te_b[10],
        te_t[10]
    );
    assert!(
        te_b[19] < 10.0 * te_b[10] + 5.0,
        "worst te {} vs median {}",
        te_b[19],
        te_b[10]
    );
}

#[test]
fn ransac_outlier_sweep_success_rates() {
    let p = RansacParams::default();
    for (outliers, min_rate) in [(0.0, 1.0), (0.2, 0.95), (0.4, 0.95), (0.6, 0.9)] {
        let r = ransac_success_rate(200, 1.0, outliers, &p, 20);
        assert!(
            r >= min_rate,
            "outliers {outliers}: success {r} < {min_rate}"
        );
    }
    let e = RansacParams {
        solver: MinimalSolver::Epnp,
        ..RansacParams::default()
    };
    for (outliers, min_rate) in [(0.0, 1.0), (0.4, 0.9)] {
        let r = ransac_success_rate(100, 1.0, outliers, &e, 20);
        assert!(
            r >= min_rate,
            "EPnP outliers {outliers}: success {r} < {min_rate}"
        );
    }
}

#[test]
fn ransac_outlier_mask_matches_truth() {
    let s = scene(9, 300, 0.5, 0.4, false);
    let mut mask = vec![false; 300];
    let est = solve_pnp_ransac(
        &s.model,
        &s.image,
        &K,
        &RansacParams::default(),
        Some(&mut mask),
    )
    .unwrap();
    let mut wrong = 0;
    for i in 0..300 {
        if mask[i] == s.is_outlier[i] {
            wrong += 1;
        }
    }
    // Some uniform outliers land within 3 px of their true projection by chance.
    assert!(wrong <= 6, "wrong {wrong}");
    assert_eq!(est.inliers, mask.iter().filter(|&&m| m).count());
}

#[test]
fn ransac_planar_objects() {
    for solver in [MinimalSolver::P3p, MinimalSolver::Epnp] {
        let p = RansacParams {
            solver,
            ..RansacParams::default()
        };
        let mut ok = 0;
        for rep in 0..10 {
            let s = scene(600 + rep, 100, 1.0, 0.3, true);
            let est = solve_pnp_ransac(&s.model, &s.image, &K, &p, None).unwrap();
            if add_corners(&s, &est.pose()) < 0.1 * s.diameter {
                ok += 1;
            } else {
                // A small plane seen from afar has two poses that fit nearly equally (the
                // planar flip ambiguity); a wrong pick must at least fit the data about as well.
                let (c_est, _) =
                    score::msac_cost(&s.model, &s.image, &K, &est.pose(), 9.0, f64::INFINITY);
                let (c_gt, _) =
                    score::msac_cost(&s.model, &s.image, &K, &s.pose, 9.0, f64::INFINITY);
                assert!(
                    c_est < 1.2 * c_gt,
                    "{solver:?} planar rep {rep}: {c_est} vs {c_gt}"
                );
            }
        }
        let min_ok = if solver == MinimalSolver::P3p { 10 } else { 8 };
        assert!(ok >= min_ok, "{solver:?} planar: {ok} of 10");
    }
}

#[test]
fn points_behind_the_camera_are_outliers() {
    let s = scene(12, 100, 0.5, 0.0, false);
    // Cost of a pose that puts everything behind the camera: every point at the threshold.
    let behind = Pose {
        rotation: s.pose.rotation,
        translation_mm: [0.0, 0.0, -5000.0],
    };
    let (c, inl) = score::msac_cost(&s.model, &s.image, &K, &behind, 9.0, f64::INFINITY);
    assert_eq!(inl, 0);
    assert_eq!(c, 9.0 * 100.0);
    // Add 30 correspondences whose model points lie behind the camera in the true pose; their
    // image points are arbitrary: they must not be counted as inliers.
    let mut model = s.model.clone();
    let mut image = s.image.clone();
    let rt = linalg::transpose(&s.pose.rotation);
    for i in 0..30 {
        // x_cam with z < 0, mapped back to the model frame.
        let xc = [(i as f64) * 10.0, 5.0, -200.0 - i as f64];
        let xm = linalg::mat_vec(&rt, linalg::sub(xc, s.pose.translation_mm));
        model.push(xm);
        // The mirror-image projection, which a sign error would accept.
        let u = [K.fx * xc[0] / -xc[2] + K.cx, K.fy * xc[1] / -xc[2] + K.cy];
        image.push(u);
    }
    let mut mask = vec![false; model.len()];
    let est = solve_pnp_ransac(
        &model,
        &image,
        &K,
        &RansacParams::default(),
        Some(&mut mask),
    )
    .unwrap();
    assert!(mask[100..].iter().all(|&m| !m));
    assert_eq!(est.inliers, 100);
    assert!(trans_err(&est.translation_mm, &s.pose.translation_mm) < 5.0);
}

#[test]
fn duplicated_points_are_handled() {
    let s = scene(13, 40, 0.5, 0.0, false);
    let mut model = s.model.clone();
    let mut image = s.image.clone();
    model.extend_from_slice(&s.model);
    image.extend_from_slice(&s.image);
    for solver in [MinimalSolver::P3p, MinimalSolver::Epnp] {
        let p = RansacParams {
            solver,
            ..RansacParams::default()
        };
        let est = solve_pnp_ransac(&model, &image, &K, &p, None).unwrap();
        assert_eq!(est.inliers, 80);
        assert!(trans_err(&est.translation_mm, &s.pose.translation_mm) < 10.0);
    }
    let est = solve_epnp(&model, &image, &K).unwrap();
    assert!(trans_err(&est.translation_mm, &s.pose.translation_mm) < 10.0);
    // All points identical: degenerate.
    let same = vec![[1.0, 2.0, 3.0]; 10];
    let uv = vec![[300.0, 200.0]; 10];
    assert_eq!(
        solve_pnp_ransac(&same, &uv, &K, &RansacParams::default(), None),
        Err(PnpError::Degenerate)
    );
    assert_eq!(solve_epnp(&same, &uv, &K), Err(PnpError::Degenerate));
}

#[test]
fn degenerate_and_invalid_inputs_are_errors() {
    let p = RansacParams::default();
    let line: Vec<[f64; 3]> = (0..10)
        .map(|i| [i as f64, 2.0 * i as f64, 0.5 * i as f64])
        .collect();
    let uv: Vec<[f64; 2]> = (0..10).map(|i| [300.0 + i as f64, 200.0]).collect();
    assert_eq!(
        solve_pnp_ransac(&line, &uv, &K, &p, None),
        Err(PnpError::Degenerate)
    );
    assert_eq!(solve_epnp(&line, &uv, &K), Err(PnpError::Degenerate));

    let s = scene(14, 20, 0.0, 0.0, false);
    assert_eq!(
        solve_pnp_ransac(&s.model[..3], &s.image[..3], &K, &p, None),
        Err(PnpError::TooFewPoints { needed: 4, got: 3 })
    );
    assert_eq!(
        solve_epnp(&s.model[..3], &s.image[..3], &K),
        Err(PnpError::TooFewPoints { needed: 4, got: 3 })
    );
    let e5 = RansacParams {
        solver: MinimalSolver::Epnp,
        ..p
    };
    assert_eq!(
        solve_pnp_ransac(&s.model[..4], &s.image[..4], &K, &e5, None),
        Err(PnpError::TooFewPoints { needed: 5, got: 4 })
    );
    assert_eq!(
        solve_pnp_ransac(&s.model, &s.image[..19], &K, &p, None),
        Err(PnpError::LengthMismatch {
            model: 20,
            image: 19
        })
    );
    let mut short = [false; 5];
    assert_eq!(
        solve_pnp_ransac(&s.model, &s.image, &K, &p, Some(&mut short)),
        Err(PnpError::MaskLengthMismatch {
            expected: 20,
            got: 5
        })
    );
    let mut m = s.model.clone();
    m[7][1] = f64::NAN;
    assert_eq!(
        solve_pnp_ransac(&m, &s.image, &K, &p, None),
        Err(PnpError::NonFinite)
    );
    assert_eq!(solve_epnp(&m, &s.image, &K), Err(PnpError::NonFinite));
    let mut u = s.image.clone();
    u[3][0] = f64::INFINITY;
    assert_eq!(
        solve_pnp_ransac(&s.model, &u, &K, &p, None),
        Err(PnpError::NonFinite)
    );
    let bad_k = CameraIntrinsics::new(0.0, 500.0, 320.0, 240.0);
    assert_eq!(
        solve_pnp_ransac(&s.model, &s.image, &bad_k, &p, None),
        Err(PnpError::InvalidIntrinsics)
    );
    for bad in [
        RansacParams {
            threshold_px: 0.0,
            ..p
        },
        RansacParams {
            threshold_px: f64::NAN,
            ..p
        },
        RansacParams {
            confidence: 1.0,
            ..p
        },
        RansacParams {
            max_iterations: 0,
            ..p
        },
        RansacParams {
            solver: MinimalSolver::Epnp,
            epnp_sample_size: 3,
            ..p
        },
        RansacParams {
            stop_band_factor: 0.5,
            ..p
        },
        RansacParams {
            stop_band_factor: f64::INFINITY,
            ..p
        },
    ] {
        assert_eq!(
            solve_pnp_ransac(&s.model, &s.image, &K, &bad, None),
            Err(PnpError::InvalidParams)
        );
    }
    // Pure noise with a tiny threshold: no consensus.
    let mut g = Gen::new(3);
    let noise: Vec<[f64; 2]> = (0..20)
        .map(|_| [g.range(0.0, 640.0), g.range(0.0, 480.0)])
        .collect();
    let tight = RansacParams {
        threshold_px: 1e-6,
        max_iterations: 20,
        ..p
    };
    assert_eq!(
        solve_pnp_ransac(&s.model, &noise, &K, &tight, None),
        Err(PnpError::NoConsensus)
    );
}

#[test]
fn same_seed_same_bits_and_seed_matters() {
    let s = scene(15, 150, 1.5, 0.5, false);
    let p = RansacParams {
        seed: 1234,
        ..RansacParams::default()
    };
    let a = solve_pnp_ransac(&s.model, &s.image, &K, &p, None).unwrap();
    for _ in 0..3 {
        let b = solve_pnp_ransac(&s.model, &s.image, &K, &p, None).unwrap();
        for i in 0..3 {
            assert_eq!(a.translation_mm[i].to_bits(), b.translation_mm[i].to_bits());
            for j in 0..3 {
                assert_eq!(a.rotation[i][j].to_bits(), b.rotation[i][j].to_bits());
            }
        }
        assert_eq!(a.iterations, b.iterations);
    }
    let c = solve_pnp_ransac(
        &s.model,
        &s.image,
        &K,
        &RansacParams { seed: 99, ..p },
        None,
    )
    .unwrap();
    assert!(add_corners(&s, &c.pose()) < 0.1 * s.diameter);
    assert!(add_corners(&s, &a.pose()) < 0.1 * s.diameter);
}

#[test]
fn opencv_parity_preset_works() {
    let p = RansacParams::opencv_parity();
    let r = ransac_success_rate(100, 1.0, 0.2, &p, 10);
    assert!(r >= 0.9, "parity success {r}");
}

#[test]
fn refine_pose_improves_a_perturbed_pose() {
    let s = scene(16, 100, 0.5, 0.2, false);
    let start = Pose {
        rotation: linalg::mat_mul(&s.pose.rotation, &linalg::exp_so3([0.003, -0.002, 0.001])),
        translation_mm: linalg::add(s.pose.translation_mm, [1.0, -1.0, 3.0]),
    };
    let est = refine_pose(&s.model, &s.image, &K, &start, 3.0, 30).unwrap();
    assert!(trans_err(&est.translation_mm, &s.pose.translation_mm) < 2.0);
    assert!(est.inliers >= 78);
    assert!(est.rms_px < 1.0);
}

#[test]
fn refine_pose_refuses_a_start_that_is_not_a_rotation() {
    let s = scene(16, 100, 0.5, 0.2, false);
    let scaled = s.pose.rotation.map(|row| row.map(|v| v * 0.9998));
    let start = Pose {
        rotation: scaled,
        translation_mm: s.pose.translation_mm,
    };
    assert_eq!(
        refine_pose(&s.model, &s.image, &K, &start, 3.0, 30),
        Err(PnpError::InvalidParams)
    );
    assert!(refine_pose(&s.model, &s.image, &K, &s.pose, 3.0, 30).is_ok());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn prop_epnp_and_ransac_recover_random_poses(seed in any::<u64>(), n in 6usize..120, planar in any::<bool>()) {
        let s = scene(seed, n, 0.0, 0.0, planar);
        let est = solve_epnp(&s.model, &s.image, &K).unwrap();
        prop_assert!(trans_err(&est.translation_mm, &s.pose.translation_mm) < 1e-2);
        let r = solve_pnp_ransac(&s.model, &s.image, &K, &RansacParams::default(), None).unwrap();
        prop_assert!(rot_err_deg(&r.rotation, &s.pose.rotation) < 1e-5);
        prop_assert!(trans_err(&r.translation_mm, &s.pose.translation_mm) < 1e-4);
        prop_assert_eq!(r.inliers, n);
    }

    #[test]
    fn prop_ransac_with_noise_and_outliers(seed in any::<u64>(), out in 0.0f64..0.5) {
        let s = scene(seed, 150, 1.0, out, false);
        let r = solve_pnp_ransac(&s.model, &s.image, &K, &RansacParams::default(), None).unwrap();
        assert_orthonormal(&r.rotation);
        // Either the pose is correct, or (a badly conditioned far case) it explains the data at
        // least as well as the ground truth does: the estimator did its job.
        let (c_est, _) = score::msac_cost(&s.model, &s.image, &K, &r.pose(), 9.0, f64::INFINITY);
        let (c_gt, _) = score::msac_cost(&s.model, &s.image, &K, &s.pose, 9.0, f64::INFINITY);
        prop_assert!(add_corners(&s, &r.pose()) < 0.1 * s.diameter || c_est <= c_gt * 1.02,
            "add {} cost {} gt {}", add_corners(&s, &r.pose()), c_est, c_gt);
    }
}

#[test]
fn refinement_on_a_point_subset_stays_accurate() {
    // LM on a gathered subset (refine_max_points) then one Gauss-Newton step on all points,
    // against LM on all points: at N = 1000 with 30% outliers both pass ADD, agree within 1% of
    // the diameter (measured 0.29-1.34 mm, <= 0.7%; two steps gave 0.04-0.2 mm at the cost of a
    // normal-equations pass over all points), and the inliers are counted over all points.
    for rep in 0..5 {
        let s = scene(900 + rep, 1000, 1.0, 0.3, false);
        let all = RansacParams {
            refine_max_points: 0,
            ..RansacParams::default()
        };
        let sub = RansacParams {
            refine_max_points: 64,
            ..RansacParams::default()
        };
        let mut mask = [false; 1000];
        let a = solve_pnp_ransac(&s.model, &s.image, &K, &all, None).unwrap();
        let b = solve_pnp_ransac(&s.model, &s.image, &K, &sub, Some(&mut mask)).unwrap();
        assert!(add_corners(&s, &a.pose()) < 0.1 * s.diameter);
        assert!(add_corners(&s, &b.pose()) < 0.1 * s.diameter);
        let d = add_between(&s, &a.pose(), &b.pose());
        // without the full-point step at the end this was up to 7 mm (4.6% of the diameter)
        assert!(d < 0.01 * s.diameter, "rep {rep}: subset vs all {d} mm");
        // inliers are counted over every point, not the subset
        assert_eq!(b.inliers, mask.iter().filter(|&&m| m).count());
        assert!(b.inliers > 600, "rep {rep}: {} inliers", b.inliers);
    }
}

#[test]
fn collinear_points_far_from_the_origin_are_degenerate_and_thin_sets_are_not() {
    let p = RansacParams::default();
    let uv: Vec<[f64; 2]> = (0..1000)
        .map(|i| [300.0 + (i % 37) as f64, 200.0 + (i % 11) as f64])
        .collect();
    // 1000 points on a line through (5 m, -3 m, 8 m), spread over 120 mm.
    let line: Vec<[f64; 3]> = (0..1000)
        .map(|i| {
            let l = 0.12 * i as f64;
            [5000.0 + 0.6 * l, -3000.0 + 0.8 * l, 8000.0 + 0.0 * l]
        })
        .collect();
    assert_eq!(
        solve_pnp_ransac(&line, &uv, &K, &p, None),
        Err(PnpError::Degenerate)
    );
    // The same line with every other point 0.01 mm off it: a thin set, not a line.
    let thin: Vec<[f64; 3]> = line
        .iter()
        .enumerate()
        .map(|(i, x)| [x[0], x[1], x[2] + if i % 2 == 0 { 0.01 } else { 0.0 }])
        .collect();
    assert!(!ransac::collinear_for_tests(&thin));
    assert!(ransac::collinear_for_tests(&line));
}

#[test]
fn scoring_passes_collect_an_even_spread_of_the_qualifying_points() {
    use refine::{Candidates, PointSubset, SUBSET_CAP};
    for count in [
        0usize, 1, 79, 80, 81, 255, 256, 257, 511, 512, 513, 1000, 5000,
    ] {
        let mut c = Candidates::new();
        // Points 0, 3, 6, ... qualify; the others are never offered (as in the passes).
        for j in 0..count {
            c.offer_for_tests(3 * j);
        }
        let got = c.indices();
        if count <= SUBSET_CAP {
            let all: Vec<u32> = (0..count).map(|j| 3 * j as u32).collect();
            assert_eq!(got, &all[..], "count {count}");
        } else {
            // Every stride-th qualifying point from the first, stride a power of two.
            assert!(got.len() > SUBSET_CAP / 2 && got.len() <= SUBSET_CAP);
            let stride = (got[1] - got[0]) / 3;
            assert!(stride.is_power_of_two());
            for (p, &i) in got.iter().enumerate() {
                assert_eq!(i, 3 * stride * p as u32, "count {count}");
            }
            assert_eq!(got.len() as u32, (count as u32).div_ceil(stride));
        }
        // The subset: min(len, max) of the collected points, spread evenly (the j-th taken
        // when floor((j + 1) max / len) steps).
        let model: Vec<[f64; 3]> = (0..3 * count.max(1))
            .map(|i| [i as f64, 0.0, 0.0])
            .collect();
        let image: Vec<[f64; 2]> = (0..3 * count.max(1)).map(|i| [i as f64, 1.0]).collect();
        let mut sub = PointSubset::new();
        let max = 80;
        let s = sub.fill(&model, &image, &c, max);
        let len = got.len();
        let expect: Vec<f64> = (0..len)
            .filter(|&j| len <= max || ((j + 1) * max) / len > (j * max) / len)
            .map(|j| got[j] as f64)
            .collect();
        assert_eq!(s.model().len(), len.min(max), "count {count}");
        let xs: Vec<f64> = s.model().iter().map(|m| m[0]).collect();
        assert_eq!(xs, expect, "count {count}");
        assert!(s.image().iter().zip(s.model()).all(|(u, m)| u[0] == m[0]));
    }
}

/// Exact planar data whose first sample's pose lay in the other basin of planar PnP (found by a
/// scan of 3,000 random planar scenes, and the proptest case of `proptest-regressions`): before
/// a planar model got a few samples at least, these ended 2e-5 to 2.8 deg off.
#[test]
fn exact_planar_data_in_the_other_basin_is_recovered() {
    let cases: [(u64, usize); 8] = [
        (293u64.wrapping_mul(0x9e37_79b9_7f4a_7c15), 119),
        (557u64.wrapping_mul(0x9e37_79b9_7f4a_7c15), 29),
        (1145u64.wrapping_mul(0x9e37_79b9_7f4a_7c15), 41),
        (1650u64.wrapping_mul(0x9e37_79b9_7f4a_7c15), 42),
        (1777u64.wrapping_mul(0x9e37_79b9_7f4a_7c15), 19),
        (2302u64.wrapping_mul(0x9e37_79b9_7f4a_7c15), 46),
        (2465u64.wrapping_mul(0x9e37_79b9_7f4a_7c15), 47),
        (9_264_952_902_408_699_614, 108),
    ];
    for (seed, n) in cases {
        let s = scene(seed, n, 0.0, 0.0, true);
        let r = solve_pnp_ransac(&s.model, &s.image, &K, &RansacParams::default(), None).unwrap();
        assert!(
            rot_err_deg(&r.rotation, &s.pose.rotation) < 1e-5,
            "seed {seed}: {} deg",
            rot_err_deg(&r.rotation, &s.pose.rotation)
        );
        assert!(trans_err(&r.translation_mm, &s.pose.translation_mm) < 1e-4);
        assert_eq!(r.inliers, n);
        assert!(r.iterations >= 3);
    }
}

#[test]
fn poses_explaining_fewer_than_min_inliers_are_not_returned() {
    // 4 exact correspondences among 12 outliers: P3P on three of them and the fourth agree,
    // so with `min_inliers` 4 the pose is found, but 5 (the default) refuses it
    let mut s = scene(4242, 16, 0.0, 0.75, false);
    assert_eq!(s.is_outlier.iter().filter(|&&o| !o).count(), 4);
    let four = RansacParams {
        min_inliers: 4,
        ..RansacParams::default()
    };
    let est = solve_pnp_ransac(&s.model, &s.image, &K, &four, None).unwrap();
    assert!(est.inliers >= 4);
    assert!(add_corners(&s, &est.pose()) < 0.01 * s.diameter);
    let r = solve_pnp_ransac(&s.model, &s.image, &K, &RansacParams::default(), None);
    assert_eq!(r.unwrap_err(), PnpError::NoConsensus);
    // values under 4 count as 4
    let zero = RansacParams {
        min_inliers: 0,
        ..RansacParams::default()
    };
    let est0 = solve_pnp_ransac(&s.model, &s.image, &K, &zero, None).unwrap();
    assert_eq!(est0.rotation, est.rotation);
    // one more exact point: the default takes it
    let i = s.is_outlier.iter().position(|&o| o).unwrap();
    s.image[i] = K.project(s.pose.transform(s.model[i])).unwrap();
    let est5 = solve_pnp_ransac(&s.model, &s.image, &K, &RansacParams::default(), None).unwrap();
    assert!(est5.inliers >= 5);
    assert!(add_corners(&s, &est5.pose()) < 0.01 * s.diameter);
}

#[test]
fn support_lo_finds_poses_a_wrong_optimised_pose_hid() {
    // Few points, noise of the order of the threshold (2 px against 3), the objects further
    // away than `scene` puts them: where a minimal pose of the right basin costs more than an
    // optimised wrong one. Optimising the samples that explain more points in the stop band
    // finds the right pose sooner (fewer samples in all) and as often or more often.
    let on = RansacParams::default();
    assert!(on.support_lo);
    let off = RansacParams {
        support_lo: false,
        ..RansacParams::default()
    };
    for (n, outliers, zoom) in [(16usize, 0.2, 1.0), (16, 0.2, 1.5), (50, 0.6, 1.5)] {
        let (mut ok_on, mut ok_off, mut it_on, mut it_off) = (0, 0, 0u32, 0u32);
        // calls that found no pose (their samples are not reported): `on` may not have more, so
        // that its smaller sample count is not just fewer poses returned
        let (mut none_on, mut none_off) = (0, 0);
        for rep in 0..100 {
            let mut s = scene(9000 + rep, n, 0.0, outliers, false);
            s.pose.translation_mm = linalg::scale(s.pose.translation_mm, zoom);
            let mut g = Gen::new(rep);
            let c = K.project(s.pose.translation_mm).unwrap();
            for i in 0..s.model.len() {
                s.image[i] = if s.is_outlier[i] {
                    [c[0] + g.range(-40.0, 40.0), c[1] + g.range(-40.0, 40.0)]
                } else {
                    let uv = K.project(s.pose.transform(s.model[i])).unwrap();
                    [uv[0] + 2.0 * g.gauss(), uv[1] + 2.0 * g.gauss()]
                };
            }
            for (p, ok, it, none) in [
                (&on, &mut ok_on, &mut it_on, &mut none_on),
                (&off, &mut ok_off, &mut it_off, &mut none_off),
            ] {
                match solve_pnp_ransac(&s.model, &s.image, &K, p, None) {
                    Ok(est) => {
                        *it += est.iterations;
                        if add_corners(&s, &est.pose()) < 0.1 * s.diameter {
                            *ok += 1;
                        }
                    }
                    Err(_) => *none += 1,
                }
            }
        }
        let what = format!(
            "n {n}, outliers {outliers}, x{zoom}: on {ok_on} in {it_on} samples ({none_on} none), off {ok_off} in {it_off} ({none_off} none)"
        );
        assert!(ok_on >= ok_off, "{what}");
        assert!(none_on <= none_off, "{what}");
        assert!(it_on < it_off, "{what}");
    }
}
