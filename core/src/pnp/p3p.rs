//! Lambda Twist P3P (Persson & Nordberg, ECCV 2018), written from the paper.
//!
//! Unknown depths Λ = (λ1, λ2, λ3) along unit bearings yᵢ satisfy
//! ΛᵀMᵢⱼΛ = aᵢⱼ = |Xᵢ - Xⱼ|². Two homogeneous quadratics D1 = a23·M12 - a12·M23 and
//! D2 = a23·M13 - a13·M23 vanish at the solution; a real root γ of det(D1 + γD2) = 0 makes
//! D0 = D1 + γD2 degenerate, so ΛᵀD0Λ = 0 splits into two planes (from the eigen decomposition of
//! D0). On each plane the problem becomes a quadratic in one ratio, the scale follows from one
//! distance, and a few Gauss-Newton steps polish the depths. Up to four solutions.

use heapless::Vec as HVec;

use super::Pose;
use super::linalg::{self, Mat3, Vec3};

/// Gauss-Newton iterations on the depths.
const DEPTH_GN_ITERATIONS: usize = 3;

fn det_rows(a: Vec3, b: Vec3, c: Vec3) -> f64 {
    linalg::dot(a, linalg::cross(b, c))
}

fn quad_form(d: &Mat3, u: Vec3, w: Vec3) -> f64 {
    linalg::dot(u, linalg::mat_vec(d, w))
}

/// Real roots of the monic cubic x³ + a x² + b x + c; returns them and their count.
fn cubic_roots(a: f64, b: f64, c: f64) -> ([f64; 3], usize) {
    let q = (a * a - 3.0 * b) / 9.0;
    let r = (2.0 * a * a * a - 9.0 * a * b + 27.0 * c) / 54.0;
    let q3 = q * q * q;
    let mut roots = [0.0; 3];
    let count;
    if r * r < q3 {
        let sq = libm::sqrt(q);
        let th = libm::acos((r / libm::sqrt(q3)).clamp(-1.0, 1.0));
        let two_pi = 2.0 * core::f64::consts::PI;
        roots[0] = -2.0 * sq * libm::cos(th / 3.0) - a / 3.0;
        roots[1] = -2.0 * sq * libm::cos((th + two_pi) / 3.0) - a / 3.0;
        roots[2] = -2.0 * sq * libm::cos((th - two_pi) / 3.0) - a / 3.0;
        count = 3;
    } else {
        let big_a = -libm::copysign(libm::cbrt(libm::fabs(r) + libm::sqrt(r * r - q3)), r);
        let big_b = if big_a != 0.0 { q / big_a } else { 0.0 };
        roots[0] = big_a + big_b - a / 3.0;
        count = 1;
    }
    // Newton polish.
    for x in roots.iter_mut().take(count) {
        for _ in 0..2 {
            let f = ((*x + a) * *x + b) * *x + c;
            let df = (3.0 * *x + 2.0 * a) * *x + b;
            if df != 0.0 {
                *x -= f / df;
            }
        }
    }
    (roots, count)
}

/// Solves P3P for model points `xw` (mm) and unit bearing vectors `y`; pushes every solution with
/// positive depths into `out` (at most 4).
pub(crate) fn lambda_twist(xw: &[Vec3; 3], y: &[Vec3; 3], out: &mut HVec<Pose, 4>) {
    out.clear();
    let a12 = linalg::norm_sq(linalg::sub(xw[0], xw[1]));
    let a13 = linalg::norm_sq(linalg::sub(xw[0], xw[2]));
    let a23 = linalg::norm_sq(linalg::sub(xw[1], xw[2]));
    if !(a12 > 0.0 && a13 > 0.0 && a23 > 0.0) {
        return;
    }
    let b12 = linalg::dot(y[0], y[1]);
    let b13 = linalg::dot(y[0], y[2]);
    let b23 = linalg::dot(y[1], y[2]);
    // D1 = a23 M12 - a12 M23, D2 = a23 M13 - a13 M23.
    let d1: Mat3 = [
        [a23, -a23 * b12, 0.0],
        [-a23 * b12, a23 - a12, a12 * b23],
        [0.0, a12 * b23, -a12],
    ];
    let d2: Mat3 = [
        [a23, 0.0, -a23 * b13],
        [0.0, -a13, a13 * b23],
        [-a23 * b13, a13 * b23, a23 - a13],
    ];
    // det(D1 + γ D2) = c3 γ³ + c2 γ² + c1 γ + c0.
    let c3 = det_rows(d2[0], d2[1], d2[2]);
    let c2 = det_rows(d1[0], d2[1], d2[2])
        + det_rows(d2[0], d1[1], d2[2])
        + det_rows(d2[0], d2[1], d1[2]);
    let c1 = det_rows(d2[0], d1[1], d1[2])
        + det_rows(d1[0], d2[1], d1[2])
        + det_rows(d1[0], d1[1], d2[2]);
    let c0 = det_rows(d1[0], d1[1], d1[2]);
    let cmax = libm::fabs(c0)
        .max(libm::fabs(c1))
        .max(libm::fabs(c2))
        .max(libm::fabs(c3));
    if !(cmax > 0.0) || !cmax.is_finite() {
        return;
    }
    // D0 and the quadratic used on its planes (the one not nearly proportional to D0).
    let (d0, dq) = if libm::fabs(c3) <= 1e-14 * cmax {
        (d2, d1)
    } else {
        let (roots, nr) = cubic_roots(c2 / c3, c1 / c3, c0 / c3);
        let mut g = roots[0];
        for &r in roots.iter().take(nr).skip(1) {
            if libm::fabs(r) > libm::fabs(g) {
                g = r;
            }
        }
        let mut d0 = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                d0[i][j] = d1[i][j] + g * d2[i][j];
            }
        }
        (d0, if libm::fabs(g) >= 1.0 { d1 } else { d2 })
    };
    let (w, v) = linalg::sym_eigen::<3>(&d0, 3);
    // Null eigenvalue: the smallest in magnitude.
    let mut iz = 0;
    for i in 1..3 {
        if libm::fabs(w[i]) < libm::fabs(w[iz]) {
            iz = i;
        }
    }
    let (i1, i2) = match iz {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let (s1, s2) = (w[i1], w[i2]);
    if !(s1 * s2 < 0.0) {
        return;
    }
    let e1 = [v[0][i1], v[1][i1], v[2][i1]];
    let e2 = [v[0][i2], v[1][i2], v[2][i2]];
    let s = libm::sqrt(-s2 / s1);
    let pairs = [
        (a12, 0usize, 1usize, b12),
        (a13, 0, 2, b13),
        (a23, 1, 2, b23),
    ];
    // Distance used for the scale: the longest side (best conditioned).
    let mut scale_pair = pairs[0];
    for p in pairs.iter().skip(1) {
        if p.0 > scale_pair.0 {
            scale_pair = *p;
        }
    }
    for sign in [1.0, -1.0] {
        let nv = linalg::add(e1, linalg::scale(e2, sign * s));
        // Pivot on the largest component of the plane normal.
        let mut kp = 0;
        for i in 1..3 {
            if libm::fabs(nv[i]) > libm::fabs(nv[kp]) {
                kp = i;
            }
        }
        let (ii, jj) = match kp {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        if nv[kp] == 0.0 {
            continue;
        }
        // Λ = λ_jj · (τ p + q) with p = e_ii - (n_ii/n_kp) e_kp, q = e_jj - (n_jj/n_kp) e_kp.
        let mut p = [0.0; 3];
        let mut q = [0.0; 3];
        p[ii] = 1.0;
        p[kp] = -nv[ii] / nv[kp];
        q[jj] = 1.0;
        q[kp] = -nv[jj] / nv[kp];
        let qa = quad_form(&dq, p, p);
        let qb = quad_form(&dq, p, q);
        let qc = quad_form(&dq, q, q);
        let mut taus = [0.0; 2];
        let mut nt = 0;
        if libm::fabs(qa) <= 1e-14 * (libm::fabs(qb) + libm::fabs(qc)) {
            if qb != 0.0 {
                taus[0] = -qc / (2.0 * qb);
                nt = 1;
            }
        } else {
            let disc = qb * qb - qa * qc;
            if disc < 0.0 {
                continue;
            }
            let sd = libm::sqrt(disc);
            let qq = -(qb + libm::copysign(sd, qb));
            if qq != 0.0 {
                taus[0] = qq / qa;
                taus[1] = qc / qq;
                nt = 2;
            } else {
                taus[0] = 0.0;
                nt = 1;
            }
        }
        for &tau in taus.iter().take(nt) {
            let u = linalg::add(linalg::scale(p, tau), q);
            let (a, ia, ib, b) = scale_pair;
            let den = u[ia] * u[ia] + u[ib] * u[ib] - 2.0 * b * u[ia] * u[ib];
            if !(den > 0.0) {
                continue;
            }
            let mut lam = linalg::scale(u, libm::sqrt(a / den));
            if lam[0] < 0.0 && lam[1] < 0.0 && lam[2] < 0.0 {
                lam = linalg::scale(lam, -1.0);
            }
            if !(lam[0] > 0.0 && lam[1] > 0.0 && lam[2] > 0.0) {
                continue;
            }
            refine_depths(&mut lam, [a12, a13, a23], [b12, b13, b23]);
            if !(lam[0] > 0.0 && lam[1] > 0.0 && lam[2] > 0.0) {
                continue;
            }
            if let Some(pose) = pose_from_depths(xw, y, lam) {
                let _ = out.push(pose);
            }
        }
    }
}

fn depth_residuals(l: Vec3, a: [f64; 3], b: [f64; 3]) -> Vec3 {
    [
        l[0] * l[0] + l[1] * l[1] - 2.0 * b[0] * l[0] * l[1] - a[0],
        l[0] * l[0] + l[2] * l[2] - 2.0 * b[1] * l[0] * l[2] - a[1],
        l[1] * l[1] + l[2] * l[2] - 2.0 * b[2] * l[1] * l[2] - a[2],
    ]
}

/// Gauss-Newton on the three distance equations; keeps a step only if it lowers the residual.
fn refine_depths(lam: &mut Vec3, a: [f64; 3], b: [f64; 3]) {
    let mut r = depth_residuals(*lam, a, b);
    let mut e = linalg::norm_sq(r);
    for _ in 0..DEPTH_GN_ITERATIONS {
        if e == 0.0 {
            break;
        }
        let l = *lam;
        let j = [
            [2.0 * (l[0] - b[0] * l[1]), 2.0 * (l[1] - b[0] * l[0]), 0.0],
            [2.0 * (l[0] - b[1] * l[2]), 0.0, 2.0 * (l[2] - b[1] * l[0])],
            [0.0, 2.0 * (l[1] - b[2] * l[2]), 2.0 * (l[2] - b[2] * l[1])],
        ];
        let Some(ji) = linalg::inv3(&j, 0.0) else {
            break;
        };
        let dl = linalg::mat_vec(&ji, r);
        let cand = linalg::sub(l, dl);
        let rc = depth_residuals(cand, a, b);
        let ec = linalg::norm_sq(rc);
        if ec < e {
            *lam = cand;
            r = rc;
            e = ec;
        } else {
            break;
        }
    }
}

/// R and t from three model points and their camera-frame positions λᵢ yᵢ (`None` when they
/// give no rotation).
fn pose_from_depths(xw: &[Vec3; 3], y: &[Vec3; 3], lam: Vec3) -> Option<Pose> {
    let yc = [
        linalg::scale(y[0], lam[0]),
        linalg::scale(y[1], lam[1]),
        linalg::scale(y[2], lam[2]),
    ];
    let dx1 = linalg::sub(xw[0], xw[1]);
    let dx2 = linalg::sub(xw[0], xw[2]);
    let dx3 = linalg::cross(dx1, dx2);
    let dy1 = linalg::sub(yc[0], yc[1]);
    let dy2 = linalg::sub(yc[0], yc[2]);
    let dy3 = linalg::cross(dy1, dy2);
    // Columns dx1 dx2 dx3 -> matrix X (rows are components).
    let mx = [
        [dx1[0], dx2[0], dx3[0]],
        [dx1[1], dx2[1], dx3[1]],
        [dx1[2], dx2[2], dx3[2]],
    ];
    let my = [
        [dy1[0], dy2[0], dy3[0]],
        [dy1[1], dy2[1], dy3[1]],
        [dy1[2], dy2[2], dy3[2]],
    ];
    // det(mx) = |dx1 x dx2|²: reject nearly collinear triples.
    let tiny = 1e-12 * linalg::norm_sq(dx1) * linalg::norm_sq(dx2);
    let mxi = linalg::inv3(&mx, tiny)?;
    let r = linalg::mat_mul(&my, &mxi);
    // R is a rotation only where the depths make the camera-frame triangle congruent to the
    // model's; on a near-degenerate triple whose depths did not settle it is not, and that is no
    // solution (such a matrix can even be of rank 1).
    if !linalg::is_rotation(&r) {
        return None;
    }
    let t = linalg::sub(yc[0], linalg::mat_vec(&r, xw[0]));
    if r.iter().flatten().chain(t.iter()).all(|x| x.is_finite()) {
        Some(Pose {
            rotation: r,
            translation_mm: t,
        })
    } else {
        None
    }
}
