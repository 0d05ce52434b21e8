//! Pose scores of `eval` (SPEC 9) and the paper's table: ADD for asymmetric objects, ADD-S for
//! the objects BOP lists as symmetric (LM-O: eggbox, glue), ADD-S' (minimum of the direct and
//! the mirror-reflected pose's ADD) for the objects the package codes as mirror-symmetric; a pose
//! is correct when its error is under 0.1 x diameter.

use std::collections::BTreeMap;
use std::io::Write;

use crate::bop::ModelInfo;
use crate::draw::Pose;
use crate::package::{ModelPackage, PackageObject};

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

fn to_f64(p: &[f32; 3]) -> [f64; 3] {
    [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// ADD, mm (0 for no points).
pub fn add(est: &Pose, gt: &Pose, points: &[[f32; 3]]) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let s: f64 = points
        .iter()
        .map(|p| {
            let x = to_f64(p);
            dist(est.apply(x), gt.apply(x))
        })
        .sum();
    s / points.len() as f64
}

/// ADD-S, mm: for each ground-truth point, the closest estimated point (brute force).
pub fn adds(est: &Pose, gt: &Pose, points: &[[f32; 3]]) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let e: Vec<[f64; 3]> = points.iter().map(|p| est.apply(to_f64(p))).collect();
    let mut s = 0.0;
    for p in points {
        let g = gt.apply(to_f64(p));
        let mut best = f64::INFINITY;
        for q in &e {
            let d2 = (q[0] - g[0]).powi(2) + (q[1] - g[1]).powi(2) + (q[2] - g[2]).powi(2);
            if d2 < best {
                best = d2;
            }
        }
        s += best.sqrt();
    }
    s / points.len() as f64
}

/// The mirror of the package's symmetry: x -> R_sym^T (reflect_a(R_sym x)), reflection about
/// the box middle of each symmetric axis a in the symmetry frame.
pub fn mirror_point(obj: &PackageObject, x: [f64; 3]) -> [f64; 3] {
    let r = obj.colorcode.r_sym.map(|row| row.map(f64::from));
    let mut p = [0.0; 3];
    for i in 0..3 {
        p[i] = r[i][0] * x[0] + r[i][1] * x[1] + r[i][2] * x[2];
    }
    for (a, v) in p.iter_mut().enumerate() {
        if obj.colorcode.sym_axes[a] {
            let mid =
                f64::from(obj.colorcode.box_min[a]) + 0.5 * f64::from(obj.colorcode.box_size[a]);
            *v = 2.0 * mid - *v;
        }
    }
    let mut out = [0.0; 3];
    for i in 0..3 {
        out[i] = r[0][i] * p[0] + r[1][i] * p[1] + r[2][i] * p[2];
    }
    out
}

/// Scores `est` against `gt` on the model points.
pub fn score_pose(
    est: &Pose,
    gt: &Pose,
    points: &[[f32; 3]],
    info: &ModelInfo,
    obj: &PackageObject,
) -> PoseScores {
    let a = add(est, gt, points);
    let s = adds(est, gt, points);
    let prime = obj.is_symmetric().then(|| {
        let n = points.len().max(1) as f64;
        let reflected: f64 = points
            .iter()
            .map(|p| {
                let x = to_f64(p);
                dist(est.apply(mirror_point(obj, x)), gt.apply(x))
            })
            .sum::<f64>()
            / n;
        a.min(reflected)
    });
    PoseScores {
        add: a,
        adds: s,
        adds_prime: prime,
        add_or_s: if info.is_symmetric() { s } else { a },
        diameter: info.diameter,
    }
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
