//! Tests of the scene renderer: the noise table, exact ground truth against analytic cubes
//! (free and table layouts), the same bits per seed, the exact float helpers, pose sampling.

use super::backgrounds::floor_i64;
use super::placement::{Placer, norm};
use super::*;
use crate::raster::tests::{cube_hit, cube_hull, hull_distance};

fn cube_assets() -> SceneAssets {
    let objects = [(1u32, 80.0f32), (2, 120.0)]
        .iter()
        .map(|&(obj_id, side)| {
            let mesh = Mesh::cube(side, [0.8, 0.5, 0.3]);
            let h = f64::from(side) / 2.0;
            SceneObject {
                obj_id,
                radius: f64::from(mesh.radius()),
                mesh,
                box_min: [-h; 3],
                box_size: [2.0 * h; 3],
            }
        })
        .collect();
    SceneAssets {
        objects,
        distractors: Vec::new(),
        photos: Vec::new(),
        table: TableAssets::default(),
    }
}

#[test]
fn noise_table_is_a_symmetric_unit_normal_and_fills_in_order() {
    let t = normal_quantiles();
    assert!(t.windows(2).all(|p| p[0] < p[1]), "quantiles increase");
    for k in 0..128 {
        assert!((t[k] + t[255 - k]).abs() < 1e-6, "symmetric at {k}");
    }
    let var: f64 = t.iter().map(|&x| f64::from(x) * f64::from(x)).sum::<f64>() / 256.0;
    assert!((var - 1.0).abs() < 1e-6, "unit variance, got {var}");
    // Quantiles of N(0, 1) at 0.5 / 256 and 0.5 (before the variance rescale of ~1.01).
    assert!(
        (t[0] + 2.88).abs() < 0.05 && t[128] > 0.0 && t[128] < 0.01,
        "{} {}",
        t[0],
        t[128]
    );
    // Eight samples per draw, byte k of the draw (little end first) for sample k.
    let mut a = Rng::new(3);
    let mut b = a.clone();
    let mut z = [0.0f32; 11];
    fill_normal(&mut a, &scaled_normal_table(2.0), &mut z);
    let (d0, d1) = (b.next_u64().to_le_bytes(), b.next_u64().to_le_bytes());
    for (k, &zk) in z.iter().enumerate() {
        let byte = if k < 8 { d0[k] } else { d1[k - 8] };
        assert_eq!(zk, 2.0 * t[usize::from(byte)]);
    }
    assert_eq!(a.next_u64(), b.next_u64(), "two draws for 11 samples");
}

#[test]
fn gt_pose_reprojects_onto_the_mask_and_coord_holds_the_surface_points() {
    let params = SceneParams {
        p_object: 1.0,
        p_occluder: 1.0,
        ..SceneParams::default()
    };
    check_ground_truth(&cube_assets(), &params, 0..6, 0.0);
}

#[test]
fn table_scenes_have_exact_ground_truth_and_the_same_bits_per_seed() {
    let mut assets = cube_assets();
    assets.table = TableAssets::build(&[], 1);
    let params = SceneParams {
        p_object: 1.0,
        p_occluder: 0.5,
        layout: SceneLayout::Table(TableParams::default()),
        ..SceneParams::default()
    };
    // Cubes lying on a side show two faces at grazing angles, where the z-buffer (1/z in
    // f32) may give a pixel just beside an edge to the other face: its coordinate is then
    // on the shared edge, a few micrometres from the exact hit.
    check_ground_truth(&assets, &params, 0..6, 0.02);
    let cam = Camera::lmo();
    let a = render_image(&assets, &cam, &params, 4).unwrap();
    let b = render_image(&assets, &cam, &params, 4).unwrap();
    let c = render_image(&assets, &cam, &params, 5).unwrap();
    assert_eq!(a.rgb, b.rgb);
    assert_eq!(a.instances.len(), b.instances.len());
    for (x, y) in a.instances.iter().zip(&b.instances) {
        assert_eq!(x.coord, y.coord);
        assert_eq!(x.pose, y.pose);
    }
    assert_ne!(a.rgb, c.rgb);
    // the table fills the lower part of the view at least: few pixels keep the background
    let free = render_image(&cube_assets(), &cam, &SceneParams::default(), 4).unwrap();
    assert_ne!(a.rgb, free.rgb);
}

#[test]
fn chromatic_shift_moves_red_and_blue_apart_and_keeps_green() {
    let (w, h) = (32usize, 8usize);
    // a bright vertical line at x = 10 in every channel
    let mut img = vec![0.0f32; 3 * w * h];
    for v in 0..h {
        for c in 0..3 {
            img[3 * (v * w + 10) + c] = 200.0;
        }
    }
    let before = img.clone();
    chromatic_shift(&mut img, w, h, 2.0, 0.0);
    let col = |c: usize| -> Vec<f32> { (0..w).map(|u| img[3 * (3 * w + u) + c]).collect() };
    assert_eq!(col(0)[12], 200.0, "red line moved by +2");
    assert_eq!(col(0)[10], 0.0);
    assert_eq!(col(2)[8], 200.0, "blue line moved by -2");
    for (i, (a, b)) in img.iter().zip(&before).enumerate() {
        if i % 3 == 1 {
            assert_eq!(a, b, "green unchanged");
        }
    }
    // a half-pixel shift splits the line over two columns, keeping its energy
    let mut img2 = before.clone();
    chromatic_shift(&mut img2, w, h, 0.5, 0.0);
    let red: f32 = (0..w).map(|u| img2[3 * (3 * w + u)]).sum();
    assert!((red - 200.0).abs() < 1e-3 && img2[3 * (3 * w + 10)] == 100.0);
}

/// Masks, coordinates and counts of every instance against the analytic cube; `edge_mm`
/// is the slack of a coordinate beyond a quantisation step (mm).
fn check_ground_truth(
    assets: &SceneAssets,
    params: &SceneParams,
    seeds: core::ops::Range<u64>,
    edge_mm: f64,
) {
    let cam = Camera::lmo();
    let mut checked = 0;
    for seed in seeds {
        let img = render_image(assets, &cam, params, seed).unwrap();
        for inst in &img.instances {
            let side = if inst.obj_id == 1 { 80.0 } else { 120.0 };
            let hull = cube_hull(&cam, &inst.pose, side);
            let (mut visib, mut all_in) = (0u64, 0u64);
            for v in 0..cam.height {
                for u in 0..cam.width {
                    let i = v * cam.width + u;
                    let c = [u as f64 + 0.5, v as f64 + 0.5];
                    let d = hull_distance(&hull, c);
                    let m = inst.mask.at(i) == 255;
                    all_in += u64::from(m);
                    if d > 0.01 {
                        assert!(
                            m,
                            "seed {seed} ({u}, {v}) inside the GT projection, not in mask"
                        );
                    } else if d < -0.01 {
                        assert!(
                            !m,
                            "seed {seed} ({u}, {v}) outside the GT projection, in mask"
                        );
                    }
                    if inst.mask_visib.at(i) == 255 {
                        assert!(m, "mask_visib outside mask");
                        visib += 1;
                        let q = inst.coord.at(i);
                        let p: Vec<f64> = (0..3)
                            .map(|k| f64::from(q[k]) / 65535.0 * side - side / 2.0)
                            .collect();
                        if d > 0.01 {
                            let want = cube_hit(&cam, &inst.pose, side, c[0], c[1]).unwrap();
                            for k in 0..3 {
                                // Half a quantisation step plus rounding slack.
                                assert!(
                                    (p[k] - want[k]).abs() <= side / 65535.0 + edge_mm,
                                    "seed {seed} ({u}, {v}): coord {p:?} vs {want:?}"
                                );
                            }
                        }
                    } else {
                        assert_eq!(inst.coord.at(i), [0, 0, 0]);
                    }
                }
            }
            assert_eq!(visib, inst.info.px_count_visib);
            assert_eq!(all_in, inst.info.px_count_valid);
            if inst.info.px_count_all > 0 {
                let f = visib as f64 / inst.info.px_count_all as f64;
                assert_eq!(f, inst.info.visib_fract);
            }
            checked += 1;
        }
    }
    assert!(checked >= 8, "only {checked} instances checked");
}

#[test]
fn same_seed_same_image_other_seed_other_image() {
    let assets = cube_assets();
    let cam = Camera::lmo();
    let params = SceneParams::default();
    let a = render_image(&assets, &cam, &params, 11).unwrap();
    let b = render_image(&assets, &cam, &params, 11).unwrap();
    let c = render_image(&assets, &cam, &params, 12).unwrap();
    assert_eq!(a.rgb, b.rgb);
    assert_eq!(a.contour, b.contour);
    assert_eq!(a.instances.len(), b.instances.len());
    for (x, y) in a.instances.iter().zip(&b.instances) {
        assert_eq!(x.coord, y.coord);
        assert_eq!(x.mask_visib, y.mask_visib);
        assert_eq!(x.pose, y.pose);
    }
    assert_ne!(a.rgb, c.rgb);
}

#[test]
fn floor_i64_is_floorf_cast() {
    let special = [
        0.0f32,
        -0.0,
        -0.5,
        -1.0,
        -1.000_000_1,
        0.999_999_94,
        2.5,
        -2.5,
        1e10,
        -1e10,
        1e30,
        -1e30,
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
    ];
    for x in special {
        assert_eq!(floor_i64(x), libm::floorf(x) as i64, "{x}");
    }
    for b in (0..u32::MAX).step_by(4099) {
        let x = f32::from_bits(b);
        assert_eq!(floor_i64(x), libm::floorf(x) as i64, "{x}");
    }
}

#[test]
fn quantize_is_the_saturating_cast() {
    let special = [
        -1.0f32,
        -0.0,
        0.0,
        0.499_999_97,
        0.5,
        1.5,
        2.5,
        127.499_99,
        254.5,
        254.999_98,
        255.0,
        255.5,
        1e9,
        -1e9,
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
    ];
    for v in special {
        assert_eq!(quantize(v), v.clamp(0.0, 255.0) as u8, "{v}");
    }
    // Every 97th f32 from -2 to -0 and from 0 to 258 (all binades, all kinds of fractions).
    let negative = (-0.0f32).to_bits()..=(-2.0f32).to_bits();
    let positive = 0..=258.0f32.to_bits();
    for b in negative.step_by(97).chain(positive.step_by(97)) {
        let v = f32::from_bits(b);
        assert_eq!(quantize(v), v.clamp(0.0, 255.0) as u8, "{v}");
    }
}

#[test]
fn sampled_poses_follow_the_lmo_ranges() {
    let cam = Camera::lmo();
    let params = SceneParams::default();
    let mut rng = Rng::new(5);
    let mut below = 0;
    for _ in 0..2000 {
        let r = sample_rotation(&mut rng, &params);
        // Camera position in the model frame = -R^T t; its direction is -R^T z_cam, so the
        // elevation is asin of the model z of -(third row of R).
        let el = libm::asin(-r[2][2]).to_degrees();
        assert!(
            (params.negative_elevation_deg - 1e-9..=89.0 + 1e-9).contains(&el),
            "{el}"
        );
        if el < 0.0 {
            below += 1;
        }
        // Orthonormal.
        for i in 0..3 {
            for j in 0..3 {
                let d: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
                assert!((d - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }
    assert!(
        (100..350).contains(&below),
        "{below} of 2000 below the horizon"
    );
    let mut placer = Placer {
        camera: &cam,
        params: &params,
        placed: Vec::new(),
        cluster: None,
    };
    for _ in 0..8 {
        let t = placer.place(&mut rng, 60.0).unwrap();
        let d = norm(t);
        assert!((400.0..=1500.0).contains(&d));
    }
    // No two bounding spheres overlap.
    for (i, a) in placer.placed.iter().enumerate() {
        for b in &placer.placed[i + 1..] {
            let d = [a.0[0] - b.0[0], a.0[1] - b.0[1], a.0[2] - b.0[2]];
            assert!(norm(d) >= a.1 + b.1);
        }
    }
}
