//! Golden bits of the RANSAC pose (SPEC 8: same seed, same bits, on every machine).
//!
//! The case is generated with IEEE-exact operations only (+, −, ×, ÷, sqrt; integer PRNG), so
//! its inputs are the same bits everywhere; the committed constants are `f64::to_bits` of R and
//! t for seed 7. They were computed once by this code and checked for plausibility by the
//! assertions below (rotation within 0.5° and translation within 5 mm of the truth, RMS under
//! 1 px, inlier count near the true one). Any change of bits in the pose core fails here; if
//! a change is intended, rerun with `SCCN_PRINT_GOLDEN=1` and update the constants, saying why.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use sccn_core::pnp::{
    CameraIntrinsics, MinimalSolver, Pose, PoseEstimate, RansacParams, SplitMix64, solve_pnp_ransac,
};

const K: CameraIntrinsics = CameraIntrinsics::new(572.4114, 573.57043, 325.2611, 242.04899);

/// Rotation of the unit quaternion (1, 2, 3, 4)/√30: arithmetic and one sqrt only.
fn truth() -> Pose {
    let n = (1.0f64 + 4.0 + 9.0 + 16.0).sqrt();
    let (w, x, y, z) = (1.0 / n, 2.0 / n, 3.0 / n, 4.0 / n);
    Pose {
        rotation: [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ],
        translation_mm: [35.0, -20.0, 900.0],
    }
}

/// 300 points in a 110 x 90 x 70 mm box, 45% outliers, noise = sum of two uniforms (±1.5 px).
fn case() -> (Vec<[f64; 3]>, Vec<[f64; 2]>, usize) {
    let pose = truth();
    let mut g = SplitMix64::new(20261213);
    let mut u = move || (g.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let mut model = Vec::new();
    let mut image = Vec::new();
    let mut n_in = 0;
    for _ in 0..300 {
        let x = [110.0 * u() - 55.0, 90.0 * u() - 45.0, 70.0 * u() - 35.0];
        let p = K.project(pose.transform(x)).expect("in front");
        let outlier = u() < 0.45;
        let px = if outlier {
            [p[0] + 160.0 * u() - 80.0, p[1] + 160.0 * u() - 80.0]
        } else {
            n_in += 1;
            [
                p[0] + 1.5 * (u() + u() - 1.0),
                p[1] + 1.5 * (u() + u() - 1.0),
            ]
        };
        model.push(x);
        image.push(px);
    }
    (model, image, n_in)
}

fn bits(e: &PoseEstimate) -> [u64; 12] {
    let mut b = [0u64; 12];
    for i in 0..3 {
        for j in 0..3 {
            b[3 * i + j] = e.rotation[i][j].to_bits();
        }
        b[9 + i] = e.translation_mm[i].to_bits();
    }
    b
}

/// R row-major then t, seed 7, P3P samples (27 iterations); P3P and EPnP samples agree within
/// 2e-6 mm here. Re-bless only with a reason (what changed each time: benches/LOG.md, "Golden
/// re-blessings").
const GOLDEN_P3P: [u64; 12] = [
    0xbfe55ac4da3b3ebf,
    0x3fc15b8bd88e95fb,
    0x3fe76f1a453268e7,
    0x3fe551ae2ed2d70f,
    0xbfd52c228b4f8cfe,
    0x3fe5633a65eef8bb,
    0x3fd54e2ea396ce3c,
    0x3fede282ff15fa5d,
    0x3fc0b1a81b4eced7,
    0x4041843b340252ef,
    0xc033e51b304df8e0,
    0x408c12b9ea1f86f3,
];
/// Same with EPnP samples (98 iterations).
const GOLDEN_EPNP: [u64; 12] = [
    0xbfe55ac4d87b4769,
    0x3fc15b8bd953b451,
    0x3fe76f1a46c17f0e,
    0x3fe551ae2fccd089,
    0xbfd52c228e70f6ce,
    0x3fe5633a642f7115,
    0x3fd54e2ea6b238d8,
    0x3fede282fe80de0a,
    0x3fc0b1a81c20be8d,
    0x4041843b34c7d8a5,
    0xc033e51b2fddff65,
    0x408c12b9eb2681e4,
];

fn check(solver: MinimalSolver, golden: &[u64; 12]) {
    let (model, image, n_in) = case();
    let params = RansacParams {
        seed: 7,
        solver,
        ..RansacParams::default()
    };
    let est = solve_pnp_ransac(&model, &image, &K, &params, None).unwrap();
    // Plausibility against the truth.
    let t = truth();
    let mut tr = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            tr += est.rotation[i][j] * t.rotation[i][j];
        }
    }
    let angle = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
    let te: f64 = (0..3)
        .map(|i| (est.translation_mm[i] - t.translation_mm[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(angle < 0.5, "{solver:?}: rotation error {angle} deg");
    assert!(te < 5.0, "{solver:?}: translation error {te} mm");
    assert!(est.rms_px < 1.0, "{solver:?}: rms {}", est.rms_px);
    assert!(
        est.inliers + 10 >= n_in && est.inliers <= n_in + 10,
        "{solver:?}: inliers {} vs {n_in}",
        est.inliers
    );
    // Same bits on every repeat, with and without a mask.
    let mut mask = vec![false; model.len()];
    for _ in 0..5 {
        let again = solve_pnp_ransac(&model, &image, &K, &params, Some(&mut mask)).unwrap();
        assert_eq!(
            bits(&again),
            bits(&est),
            "{solver:?}: bits differ between runs"
        );
        assert_eq!(again.iterations, est.iterations);
        assert_eq!(again.rms_px.to_bits(), est.rms_px.to_bits());
    }
    assert_eq!(mask.iter().filter(|&&m| m).count(), est.inliers);
    if std::env::var_os("SCCN_PRINT_GOLDEN").is_some() {
        println!("{solver:?}: {:?} iterations {}", bits(&est), est.iterations);
    }
    assert_eq!(&bits(&est), golden, "{solver:?}: pose bits changed");
}

#[test]
fn golden_pose_bits_p3p() {
    check(MinimalSolver::P3p, &GOLDEN_P3P);
}

#[test]
fn golden_pose_bits_epnp() {
    check(MinimalSolver::Epnp, &GOLDEN_EPNP);
}

/// The two golden poses come from different minimal solvers and sample streams but end in the
/// same refined optimum: they must agree far below the noise (an independent cross-check of
/// the committed constants). LM stops at steps under 1e-6 rad (and 1e-6 relative translation)
/// or a relative cost decrease under 1e-7, so the two end ~1e-9 apart in R.
#[test]
fn golden_poses_of_both_solvers_agree() {
    for i in 0..12 {
        let a = f64::from_bits(GOLDEN_P3P[i]);
        let b = f64::from_bits(GOLDEN_EPNP[i]);
        let tol = if i < 9 { 1e-7 } else { 1e-4 };
        assert!((a - b).abs() < tol, "component {i}: {a} vs {b}");
    }
}

/// Cases of every size and outlier ratio (N = 16 ... 1000, 0-60% outliers, three noise levels),
/// generated like [`case`] with IEEE-exact operations only.
fn sweep_case(n: usize, outliers: f64, sigma: f64, seed: u64) -> (Vec<[f64; 3]>, Vec<[f64; 2]>) {
    let pose = truth();
    let mut g = SplitMix64::new(seed);
    let mut u = move || (g.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let mut model = Vec::new();
    let mut image = Vec::new();
    for _ in 0..n {
        let x = [110.0 * u() - 55.0, 90.0 * u() - 45.0, 70.0 * u() - 35.0];
        let p = K.project(pose.transform(x)).expect("in front");
        let px = if u() < outliers {
            [p[0] + 160.0 * u() - 80.0, p[1] + 160.0 * u() - 80.0]
        } else {
            [
                p[0] + sigma * (u() + u() - 1.0),
                p[1] + sigma * (u() + u() - 1.0),
            ]
        };
        model.push(x);
        image.push(px);
    }
    (model, image)
}

/// FNV-1a over the pose bits, inlier counts and iterations of 45 cases: every path of the
/// solver (LM on all points and on gathered subsets, the vector and the portable passes) shows
/// here. The single-case goldens above can keep their bits through a last-bit change of the
/// normal equations (steps near the optimum fall below the pose's last bit); this one moved in
/// 1397 of 1440 reference cases when the normal equations went to two lanes. Run on x86_64
/// (SSE2) and aarch64 (NEON, under qemu in `scripts/test-all.sh`): the same hash.
#[test]
fn golden_hash_over_a_sweep_of_cases() {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: u64| {
        for b in x.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    let mut cases = 0;
    let mut ok = 0;
    for (ni, &n) in [16usize, 50, 100, 300, 1000].iter().enumerate() {
        for (oi, &outliers) in [0.0, 0.3, 0.6].iter().enumerate() {
            for (si, &sigma) in [0.5, 1.5, 3.0].iter().enumerate() {
                let seed = 1000 + 100 * ni as u64 + 10 * oi as u64 + si as u64;
                let (model, image) = sweep_case(n, outliers, sigma, seed);
                let params = RansacParams {
                    seed,
                    ..RansacParams::default()
                };
                cases += 1;
                match solve_pnp_ransac(&model, &image, &K, &params, None) {
                    Ok(est) => {
                        bits(&est).iter().for_each(|&b| eat(b));
                        eat(est.inliers as u64);
                        eat(u64::from(est.iterations));
                        let t = est.translation_mm;
                        if (t[2] - 900.0).abs() < 20.0 {
                            ok += 1;
                        }
                    }
                    Err(e) => eat(0xdead ^ (format!("{e:?}").len() as u64)),
                }
            }
        }
    }
    assert_eq!(cases, 45);
    // plausibility: nearly all sweeps find the object (the hard ones: 16 points, 60% outliers)
    assert!(ok >= 40, "{ok} of {cases} poses near the truth");
    if std::env::var_os("SCCN_PRINT_GOLDEN").is_some() {
        println!("sweep hash {h:#018x}, {ok} of {cases} near the truth");
    }
    assert_eq!(h, 0xd5bf_571f_b92d_1922, "sweep hash changed");
}
