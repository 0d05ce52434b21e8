//! Pose scores of `eval` (SPEC 9) and the paper's table: ADD for asymmetric objects, ADD-S for
//! the objects BOP lists as symmetric (LM-O: eggbox, glue), ADD-S' (minimum of the direct and
//! the mirror-reflected pose's ADD) for the objects the package codes as mirror-symmetric; a pose
//! is correct when its error is under 0.1 x diameter.

use std::collections::BTreeMap;
use std::io::Write;

use crate::bop::ModelInfo;
use crate::package::{ModelPackage, PackageObject};
use sccn_core::pnp::Pose;

/// Errors of one estimated pose against the ground truth, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseScores {
    /// ADD: mean distance of corresponding model points.
    pub add: f64,
    /// ADD-S: mean distance to the closest transformed model point.
    pub adds: f64,
    /// ADD-S': min(ADD, ADD of the pose composed with the package's mirror); `None` when the
    /// package does not code the object as mirror-symmetric.
    pub adds_prime: Option<f64>,
    /// The error the table uses: ADD-S when BOP lists a symmetry, else ADD.
    pub add_or_s: f64,
    /// Diameter, mm.
    pub diameter: f64,
}

impl PoseScores {
    /// ADD(-S) < 0.1 d.
    pub fn correct(&self) -> bool {
        self.add_or_s < 0.1 * self.diameter
    }
    /// ADD-S' < 0.1 d (false when not applicable).
    pub fn correct_prime(&self) -> bool {
        self.adds_prime.is_some_and(|e| e < 0.1 * self.diameter)
    }
}

/// The package's mirror of a mirror-symmetric object (first symmetric axis), for ADD-S'.
pub fn package_mirror(obj: &PackageObject) -> Option<sccn_core::metrics::ModelMirror> {
    if !obj.is_symmetric() {
        return None;
    }
    let axis = obj.colorcode.sym_axes.iter().position(|&a| a)?;
    let r = obj.colorcode.r_sym.map(|row| row.map(f64::from));
    let mid =
        f64::from(obj.colorcode.box_min[axis]) + 0.5 * f64::from(obj.colorcode.box_size[axis]);
    sccn_core::metrics::ModelMirror::from_symmetry_frame(&r, axis, mid).ok()
}

/// Scores `est` against `gt` on the model points (mm) with the core's metrics (SPEC 9); ADD-S
/// through [`crate::nearest`] (the same value, far faster).
pub fn score_pose(
    est: &Pose,
    gt: &Pose,
    points: &[[f64; 3]],
    info: &ModelInfo,
    obj: &PackageObject,
) -> Result<PoseScores, sccn_core::metrics::MetricError> {
    let a = sccn_core::metrics::add_mm(est, gt, points)?;
    // The kd-tree's ADD-S: the core's brute-force value bit for bit, in O(n log n).
    let s = crate::nearest::adds_mm(est, gt, points)?;
    let prime = match package_mirror(obj) {
        Some(m) => Some(sccn_core::metrics::adds_prime_mm(est, gt, points, &m)?.error_mm),
        None => None,
    };
    Ok(PoseScores {
        add: a,
        adds: s,
        adds_prime: prime,
        add_or_s: if info.is_symmetric() { s } else { a },
        diameter: info.diameter,
    })
}

/// Matches the estimates of one object in one image to its ground-truth instances: estimates in
/// the given order (best score first) each take the still unmatched instance they fit best
/// (lowest ADD(-S)), as BOP's evaluation matches several instances. Returns one entry per
/// ground-truth instance, in its order: the scores of the estimate matched to it, or `None`
/// (missed). Estimates beyond the instance count are false positives and do not change recall.
pub fn match_instances<E>(
    n_estimates: usize,
    n_gt: usize,
    mut score: impl FnMut(usize, usize) -> Result<PoseScores, E>,
) -> Result<Vec<Option<PoseScores>>, E> {
    let mut out: Vec<Option<PoseScores>> = vec![None; n_gt];
    for e in 0..n_estimates {
        let mut best: Option<(usize, PoseScores)> = None;
        for (g, slot) in out.iter().enumerate() {
            if slot.is_some() {
                continue;
            }
            let s = score(e, g)?;
            if best.as_ref().is_none_or(|(_, b)| s.add_or_s < b.add_or_s) {
                best = Some((g, s));
            }
        }
        match best {
            Some((g, s)) => out[g] = Some(s),
            None => break, // every instance is matched
        }
    }
    Ok(out)
}

/// Counts of one object over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ObjectTally {
    /// Targets scored (with a ground-truth pose).
    pub targets: usize,
    /// Targets with an estimated pose.
    pub estimated: usize,
    /// Correct by ADD(-S).
    pub correct: usize,
    /// Correct by ADD-S'.
    pub correct_prime: usize,
}

impl ObjectTally {
    /// Adds one target: its scores, or `None` when no pose was estimated.
    pub fn add(&mut self, scores: Option<&PoseScores>) {
        self.targets += 1;
        if let Some(s) = scores {
            self.estimated += 1;
            self.correct += usize::from(s.correct());
            self.correct_prime += usize::from(s.correct_prime());
        }
    }
}

fn pct(n: usize, d: usize) -> f64 {
    if d == 0 {
        0.0
    } else {
        100.0 * n as f64 / d as f64
    }
}

/// Writes the paper's table: one row per object (ADD(-S) %, ADD-S' % for mirror-symmetric
/// objects), the mean over objects, then frames and FPS.
pub fn write_table(
    w: &mut impl Write,
    package: &ModelPackage,
    infos: &BTreeMap<u32, ModelInfo>,
    tallies: &BTreeMap<u32, ObjectTally>,
    frames: usize,
    busy_s: f64,
) -> std::io::Result<()> {
    writeln!(
        w,
        "{:<6} {:<12} {:>8} {:>9} {:>10} {:>9}",
        "obj", "name", "targets", "detected", "ADD(-S) %", "ADD-S' %"
    )?;
    let (mut sum, mut sum_prime, mut n) = (0.0, 0.0, 0usize);
    for (id, t) in tallies {
        let Some(obj) = package.object(*id) else {
            continue;
        };
        let sym = infos.get(id).is_some_and(ModelInfo::is_symmetric);
        let v = pct(t.correct, t.targets);
        let prime = if obj.is_symmetric() {
            pct(t.correct_prime, t.targets)
        } else {
            v
        };
        sum += v;
        sum_prime += prime;
        n += 1;
        writeln!(
            w,
            "{:<6} {:<12} {:>8} {:>9} {:>10.1} {:>9}",
            id,
            format!("{}{}", obj.name, if sym { " (S)" } else { "" }),
            t.targets,
            t.estimated,
            v,
            if obj.is_symmetric() {
                format!("{prime:.1}")
            } else {
                "-".into()
            }
        )?;
    }
    let n = n.max(1) as f64;
    writeln!(
        w,
        "{:<6} {:<12} {:>8} {:>9} {:>10.1} {:>9.1}",
        "mean",
        "",
        "",
        "",
        sum / n,
        sum_prime / n
    )?;
    writeln!(
        w,
        "{frames} frames, {:.2} s in the pipeline, {:.1} FPS (ADD-S' column: ADD(-S) where the object is not mirror-symmetric)",
        busy_s,
        if busy_s > 0.0 {
            frames as f64 / busy_s
        } else {
            0.0
        }
    )
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::package::{ColorCodeModeName, ColorCodeSettings};

    // Independent, written-out versions of the metrics (no shared code with the core).
    fn apply(p: &Pose, x: [f64; 3]) -> [f64; 3] {
        let (r, t) = (&p.rotation, &p.translation_mm);
        [0, 1, 2].map(|i| r[i][0] * x[0] + r[i][1] * x[1] + r[i][2] * x[2] + t[i])
    }
    fn pose(r: [f64; 9], t: [f64; 3]) -> Pose {
        crate::bop::pose_from_rt(&r, t)
    }
    fn d(a: [f64; 3], b: [f64; 3]) -> f64 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }
    fn add_ref(e: &Pose, g: &Pose, pts: &[[f64; 3]]) -> f64 {
        pts.iter()
            .map(|x| d(apply(e, *x), apply(g, *x)))
            .sum::<f64>()
            / pts.len() as f64
    }
    fn adds_ref(e: &Pose, g: &Pose, pts: &[[f64; 3]]) -> f64 {
        pts.iter()
            .map(|x| {
                pts.iter()
                    .map(|y| d(apply(g, *x), apply(e, *y)))
                    .fold(f64::INFINITY, f64::min)
            })
            .sum::<f64>()
            / pts.len() as f64
    }
    /// Mirror about the plane y = mid of a symmetry frame rotated by `r` (model -> sym).
    fn mirror_ref(r: &[[f64; 3]; 3], mid: f64, x: [f64; 3]) -> [f64; 3] {
        let mut p = [0.0; 3];
        for i in 0..3 {
            p[i] = (0..3).map(|k| r[i][k] * x[k]).sum();
        }
        p[1] = 2.0 * mid - p[1];
        [0, 1, 2].map(|j| (0..3).map(|i| r[i][j] * p[i]).sum())
    }

    fn rot(ax: f64, ay: f64, az: f64) -> [f64; 9] {
        let (sx, cx) = ax.sin_cos();
        let (sy, cy) = ay.sin_cos();
        let (sz, cz) = az.sin_cos();
        // Rz Ry Rx
        [
            cz * cy,
            cz * sy * sx - sz * cx,
            cz * sy * cx + sz * sx,
            sz * cy,
            sz * sy * sx + cz * cx,
            sz * sy * cx - cz * sx,
            -sy,
            cy * sx,
            cy * cx,
        ]
    }

    fn object(sym: bool) -> (PackageObject, [[f64; 3]; 3]) {
        let r = rot(0.3, -0.2, 0.5);
        let rs = [[r[0], r[1], r[2]], [r[3], r[4], r[5]], [r[6], r[7], r[8]]];
        let obj = PackageObject {
            obj_id: 1,
            name: "x".into(),
            class_index: 1,
            diameter: 100.0,
            model_box_min: [-50.0; 3],
            model_box_size: [100.0; 3],
            colorcode: ColorCodeSettings {
                mode: if sym {
                    ColorCodeModeName::SymmetricAnisotropic
                } else {
                    ColorCodeModeName::Anisotropic
                },
                r_sym: rs.map(|row| row.map(|v| v as f32)),
                sym_axes: [false, sym, false],
                box_min: [-40.0, -30.0, -20.0],
                box_size: [80.0, 64.0, 40.0],
            },
        };
        (obj, rs.map(|row| row.map(|v| f64::from(v as f32))))
    }

    fn info(symmetric: bool) -> ModelInfo {
        ModelInfo {
            diameter: 100.0,
            min_x: -50.0,
            min_y: -50.0,
            min_z: -50.0,
            size_x: 100.0,
            size_y: 100.0,
            size_z: 100.0,
            symmetries_discrete: if symmetric {
                vec![vec![1.0; 16]]
            } else {
                vec![]
            },
            symmetries_continuous: vec![],
        }
    }

    fn points() -> Vec<[f64; 3]> {
        // A deterministic cloud (LCG), not symmetric.
        let mut s = 12345u64;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 80.0 - 40.0
        };
        (0..200)
            .map(|_| [next(), next() * 0.7, next() * 0.5])
            .collect()
    }

    #[test]
    fn core_metrics_agree_with_independent_computation() {
        let pts = points();
        let (obj, rs) = object(true);
        let gt = pose(rot(0.1, 0.2, 0.3), [10.0, -20.0, 800.0]);
        for (k, est) in [
            gt,
            Pose {
                rotation: gt.rotation,
                translation_mm: [13.0, -20.0, 804.0],
            },
            pose(rot(0.15, 0.1, 0.35), [12.0, -18.0, 790.0]),
        ]
        .iter()
        .enumerate()
        {
            let sc = score_pose(est, &gt, &pts, &info(false), &obj).expect("scores");
            let a = add_ref(est, &gt, &pts);
            let s = adds_ref(est, &gt, &pts);
            let mid = -30.0 + 32.0;
            let refl = pts
                .iter()
                .map(|x| d(apply(est, mirror_ref(&rs, mid, *x)), apply(&gt, *x)))
                .sum::<f64>()
                / pts.len() as f64;
            assert!((sc.add - a).abs() < 1e-9, "{k}: {} vs {a}", sc.add);
            assert!((sc.adds - s).abs() < 1e-9, "{k}: {} vs {s}", sc.adds);
            let p = sc.adds_prime.expect("symmetric object");
            assert!(
                (p - a.min(refl)).abs() < 1e-6,
                "{k}: {p} vs {}",
                a.min(refl)
            );
            assert!(sc.adds <= sc.add + 1e-12);
            assert_eq!(sc.add_or_s, sc.add);
        }
        // The translation offset (3, 0, 4) gives ADD = 5 exactly.
        let est = Pose {
            rotation: gt.rotation,
            translation_mm: [13.0, -20.0, 804.0],
        };
        let sc = score_pose(&est, &gt, &pts, &info(true), &obj).expect("scores");
        assert!((sc.add - 5.0).abs() < 1e-9);
        assert_eq!(sc.add_or_s, sc.adds);
        assert!(sc.correct());
    }

    #[test]
    fn mirrored_estimate_is_correct_only_under_adds_prime() {
        let pts = points();
        let (obj, rs) = object(true);
        let gt = pose(rot(0.0, 0.0, 0.0), [0.0, 0.0, 600.0]);
        // An "estimate" that puts every point where its mirror image belongs: est(x) =
        // gt(mirror(x)); as a pose it is gt composed with the (improper) mirror, so build it
        // from the mirror's matrix.
        let m = package_mirror(&obj).expect("mirror");
        let est = Pose {
            rotation: m.linear,
            translation_mm: [m.offset_mm[0], m.offset_mm[1], m.offset_mm[2] + 600.0],
        };
        let check = mirror_ref(&rs, 2.0, pts[0]);
        assert!(d(m.apply(pts[0]), check) < 1e-4);
        let sc = score_pose(&est, &gt, &pts, &info(false), &obj).expect("scores");
        assert!(sc.add > 10.0, "direct ADD {}", sc.add);
        assert!(sc.adds_prime.expect("sym") < 1e-3);
        assert!(sc.correct_prime());
        let (plain, _) = object(false);
        assert!(
            score_pose(&est, &gt, &pts, &info(false), &plain)
                .expect("scores")
                .adds_prime
                .is_none()
        );
    }

    #[test]
    fn instances_are_matched_to_their_best_estimate() {
        let sc = |err: f64| PoseScores {
            add: err,
            adds: err,
            adds_prime: None,
            add_or_s: err,
            diameter: 100.0,
        };
        // error of estimate e against instance g: estimate 0 fits instance 1, estimate 1 fits 0
        let err = [[50.0, 1.0], [2.0, 60.0]];
        let m = match_instances::<()>(2, 2, |e, g| Ok(sc(err[e][g]))).unwrap();
        assert_eq!(m, vec![Some(sc(2.0)), Some(sc(1.0))]);
        // one estimate for two instances: one scored, one missed
        let m = match_instances::<()>(1, 2, |e, g| Ok(sc(err[e][g]))).unwrap();
        assert_eq!(m, vec![None, Some(sc(1.0))]);
        // more estimates than instances: the best-ranked one takes the instance
        let m = match_instances::<()>(2, 1, |e, _| Ok(sc([30.0, 1.0][e]))).unwrap();
        assert_eq!(m, vec![Some(sc(30.0))]);
        // no estimates
        assert_eq!(
            match_instances::<()>(0, 2, |_, _| Ok(sc(0.0))).unwrap(),
            vec![None, None]
        );
        // errors pass through
        assert_eq!(match_instances(1, 1, |_, _| Err("bad")), Err("bad"));
    }

    #[test]
    fn tally_counts() {
        let mut t = ObjectTally::default();
        t.add(None);
        let ok = PoseScores {
            add: 1.0,
            adds: 1.0,
            adds_prime: Some(1.0),
            add_or_s: 1.0,
            diameter: 100.0,
        };
        t.add(Some(&ok));
        assert_eq!(
            t,
            ObjectTally {
                targets: 2,
                estimated: 1,
                correct: 1,
                correct_prime: 1
            }
        );
    }
}
