//! The PnP call path allocates nothing: a counting global allocator sees zero allocations (on
//! this thread) while RANSAC, EPnP, P3P and the refinement run.
#![allow(clippy::expect_used)]

use sccn_core::pnp::{
    CameraIntrinsics, MinimalSolver, Pose, RansacParams, SplitMix64, refine_pose, solve_epnp,
    solve_p3p, solve_pnp_ransac,
};
use sccn_tests::counting_alloc::{CountingAllocator, count};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const K: CameraIntrinsics = CameraIntrinsics::new(572.4114, 573.57043, 325.2611, 242.04899);

/// 400 correspondences of a box at 800 mm, 40% uniform outliers, ±1 px uniform noise.
fn data() -> (Vec<[f64; 3]>, Vec<[f64; 2]>) {
    let mut g = SplitMix64::new(5);
    let mut u = move || (g.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let pose = Pose {
        rotation: [[0.0, -1.0, 0.0], [0.6, 0.0, -0.8], [0.8, 0.0, 0.6]],
        translation_mm: [20.0, -10.0, 800.0],
    };
    let mut model = Vec::new();
    let mut image = Vec::new();
    for i in 0..400 {
        let x = [100.0 * u() - 50.0, 80.0 * u() - 40.0, 60.0 * u() - 30.0];
        let p = K.project(pose.transform(x)).expect("in front");
        let px = if i % 5 < 2 {
            [p[0] + 120.0 * u() - 60.0, p[1] + 120.0 * u() - 60.0]
        } else {
            [p[0] + 2.0 * u() - 1.0, p[1] + 2.0 * u() - 1.0]
        };
        model.push(x);
        image.push(px);
    }
    (model, image)
}

#[test]
fn pnp_call_path_does_not_allocate() {
    let (model, image) = data();
    let mut mask = vec![false; model.len()];
    // The counter works: a Vec allocation is seen.
    let (_v, n) = count(|| vec![1u8; 10]);
    assert!(n >= 1, "counting allocator not active");

    for solver in [MinimalSolver::P3p, MinimalSolver::Epnp] {
        let params = RansacParams {
            solver,
            ..RansacParams::default()
        };
        let (r, n) = count(|| solve_pnp_ransac(&model, &image, &K, &params, Some(&mut mask)));
        let est = r.expect("pose");
        assert_eq!(n, 0, "{solver:?}: {n} allocations in solve_pnp_ransac");
        assert!(est.inliers >= 230, "{solver:?}: {} inliers", est.inliers);
        let (r, n) = count(|| refine_pose(&model, &image, &K, &est.pose(), 3.0, 20));
        assert!(r.is_ok());
        assert_eq!(n, 0, "refine_pose allocated");
    }
    let params = RansacParams::opencv_parity();
    let (r, n) = count(|| solve_pnp_ransac(&model, &image, &K, &params, None));
    assert!(r.is_ok());
    assert_eq!(n, 0, "opencv_parity allocated");
    let inl_model: Vec<[f64; 3]> = (0..400).filter(|i| i % 5 >= 2).map(|i| model[i]).collect();
    let inl_image: Vec<[f64; 2]> = (0..400).filter(|i| i % 5 >= 2).map(|i| image[i]).collect();
    let (r, n) = count(|| solve_epnp(&inl_model, &inl_image, &K));
    assert!(r.is_ok());
    assert_eq!(n, 0, "solve_epnp allocated");
    let m3 = [inl_model[0], inl_model[1], inl_model[2]];
    let i3 = [inl_image[0], inl_image[1], inl_image[2]];
    let (r, n) = count(|| solve_p3p(&m3, &i3, &K));
    assert!(r.is_ok_and(|s| !s.is_empty()));
    assert_eq!(n, 0, "solve_p3p allocated");
    // Error paths too.
    let (r, n) = count(|| solve_pnp_ransac(&model[..2], &image[..2], &K, &params, None));
    assert!(r.is_err());
    assert_eq!(n, 0);
}
