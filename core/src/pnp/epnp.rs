//! EPnP (Lepetit, Moreno-Noguer & Fua 2009) in f64, with no buffer proportional to N.
//!
//! Structure follows OpenCV's `epnp.cpp`: control points from the centroid and the principal axes,
//! barycentric coordinates, the null space of MᵀM, the three beta approximations each polished by
//! Gauss-Newton, and a rigid alignment per candidate, the one with the lowest reprojection error
//! winning. Differences, all for speed or robustness without changing the estimator:
//! - image points are normalised by K first (M has O(1) entries, so MᵀM is well conditioned);
//! - MᵀM is accumulated in one pass as four 4x4 moment sums (MᵀM = Σ ααᵀ ⊗ G(x, y), where G only
//!   depends on the normalised point), 40 multiply-adds per point instead of 156;
//! - the rigid alignment needs no second pass: the camera-frame centroid is control point 0 and
//!   the cross covariance follows from the same Σ ααᵀ; Horn's quaternion method gives the
//!   rotation, which is always proper (the reflection fix of the SVD form is built in);
//! - planar objects (smallest principal variance ~0) use three control points in the plane
//!   (9 unknowns, beta cases N = 1 and 2) instead of a singular fourth one.

use super::linalg::{self, Mat3, Vec3};
use super::{CameraIntrinsics, PnpError, Pose, Subset};

/// Gauss-Newton iterations on the betas (OpenCV uses 5).
const BETA_GN_ITERATIONS: usize = 10;

/// Result of one EPnP solve: the pose and its sum of squared reprojection errors (px²) over the
/// points it was computed from.
pub(crate) struct EpnpSolution {
    pub pose: Pose,
    pub sq_error_px2: f64,
    pub used: usize,
}

/// Runs EPnP on the points of `subset`.
pub(crate) fn epnp(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    subset: Subset<'_>,
) -> Result<EpnpSolution, PnpError> {
    // Pass 1: centroid.
    let mut n = 0usize;
    let mut sum = [0.0; 3];
    subset.visit(model, image, k, &mut |i| {
        n += 1;
        sum = linalg::add(sum, model[i]);
    });
    if n < 4 {
        return Err(PnpError::TooFewPoints { needed: 4, got: n });
    }
    let inv_n = 1.0 / n as f64;
    let c0 = linalg::scale(sum, inv_n);

    // Pass 2: covariance -> principal axes.
    let mut cov = [[0.0; 3]; 3];
    subset.visit(model, image, k, &mut |i| {
        let d = linalg::sub(model[i], c0);
        for a in 0..3 {
            for b in a..3 {
                cov[a][b] += d[a] * d[b];
            }
        }
    });
    cov[1][0] = cov[0][1];
    cov[2][0] = cov[0][2];
    cov[2][1] = cov[1][2];
    let (ev, evec) = linalg::sym_eigen::<3>(&cov, 3);
    // Ascending: ev[2] largest.
    if !(ev[2] > 0.0) || !(ev[1] > 1e-12 * ev[2]) {
        return Err(PnpError::Degenerate);
    }
    let planar = !(ev[0] > 1e-10 * ev[2]);
    let nc = if planar { 3 } else { 4 };
    // Control directions w_j = C_j - C_0, largest axis first; alpha_j = (v_j . (p - c0)) / s_j.
    let mut axis = [[0.0; 3]; 3];
    let mut s = [0.0; 3];
    for j in 0..(nc - 1) {
        let col = 2 - j;
        axis[j] = [evec[0][col], evec[1][col], evec[2][col]];
        s[j] = libm::sqrt(ev[col] * inv_n);
    }
    let inv_s = [
        1.0 / s[0],
        1.0 / s[1],
        if planar { 0.0 } else { 1.0 / s[2] },
    ];
    let alphas = |p: Vec3| -> [f64; 4] {
        let d = linalg::sub(p, c0);
        let a1 = linalg::dot(axis[0], d) * inv_s[0];
        let a2 = linalg::dot(axis[1], d) * inv_s[1];
        let a3 = linalg::dot(axis[2], d) * inv_s[2];
        [1.0 - a1 - a2 - a3, a1, a2, a3]
    };

    // Pass 3: moment sums. S[w][j][k] = Σ weight_w · α_j α_k with weights 1, x, y, x²+y².
    let mut s1 = [[0.0; 4]; 4];
    let mut sx = [[0.0; 4]; 4];
    let mut sy = [[0.0; 4]; 4];
    let mut sr = [[0.0; 4]; 4];
    let (ifx, ify) = (1.0 / k.fx, 1.0 / k.fy);
    subset.visit(model, image, k, &mut |i| {
        let al = alphas(model[i]);
        let x = (image[i][0] - k.cx) * ifx;
        let y = (image[i][1] - k.cy) * ify;
        let r = x * x + y * y;
        for a in 0..nc {
            for b in a..nc {
                let p = al[a] * al[b];
                s1[a][b] += p;
                sx[a][b] += x * p;
                sy[a][b] += y * p;
                sr[a][b] += r * p;
            }
        }
    });
    for a in 0..4 {
        for b in 0..a {
            s1[a][b] = s1[b][a];
            sx[a][b] = sx[b][a];
            sy[a][b] = sy[b][a];
            sr[a][b] = sr[b][a];
        }
    }
    // MᵀM from the moments. Rows of M for a point: [α_j, 0, -α_j x] and [0, α_j, -α_j y].
    let d = 3 * nc;
    let mut mtm = [[0.0; 12]; 12];
    for a in 0..nc {
        for b in 0..nc {
            let (ra, rb) = (3 * a, 3 * b);
            mtm[ra][rb] = s1[a][b];
            mtm[ra + 1][rb + 1] = s1[a][b];
            mtm[ra][rb + 2] = -sx[a][b];
            mtm[ra + 2][rb] = -sx[a][b];
            mtm[ra + 1][rb + 2] = -sy[a][b];
            mtm[ra + 2][rb + 1] = -sy[a][b];
            mtm[ra + 2][rb + 2] = sr[a][b];
        }
    }
    let (_w, v) = linalg::sym_eigen_ql::<12>(&mtm, d);
    // Null-space basis: the 4 eigenvectors of the smallest eigenvalues (column 0 = smallest).
    let null =
        |kv: usize, cp: usize| -> Vec3 { [v[3 * cp][kv], v[3 * cp + 1][kv], v[3 * cp + 2][kv]] };

    // World control points (relative to C0) for the distance constraints.
    let mut cw = [[0.0; 3]; 4];
    for j in 1..nc {
        cw[j] = linalg::scale(axis[j - 1], s[j - 1]);
    }
    // L (pairs x 10) and rho (pairs).
    let mut l = [[0.0; 10]; 6];
    let mut rho = [0.0; 6];
    let mut np = 0usize;
    for a in 0..nc {
        for b in (a + 1)..nc {
            let mut dv = [[0.0; 3]; 4];
            for (kv, dvk) in dv.iter_mut().enumerate() {
                *dvk = linalg::sub(null(kv, a), null(kv, b));
            }
            let row = &mut l[np];
            row[0] = linalg::dot(dv[0], dv[0]);
            row[1] = 2.0 * linalg::dot(dv[0], dv[1]);
            row[2] = linalg::dot(dv[1], dv[1]);
            row[3] = 2.0 * linalg::dot(dv[0], dv[2]);
            row[4] = 2.0 * linalg::dot(dv[1], dv[2]);
            row[5] = linalg::dot(dv[2], dv[2]);
            row[6] = 2.0 * linalg::dot(dv[0], dv[3]);
            row[7] = 2.0 * linalg::dot(dv[1], dv[3]);
            row[8] = 2.0 * linalg::dot(dv[2], dv[3]);
            row[9] = linalg::dot(dv[3], dv[3]);
            rho[np] = linalg::norm_sq(linalg::sub(cw[a], cw[b]));
            np += 1;
        }
    }

    // Beta candidates.
    let mut cands: [[f64; 4]; 3] = [[0.0; 4]; 3];
    let mut ncand = 0usize;
    let mut push = |b: Option<[f64; 4]>| {
        if let Some(b) = b {
            cands[ncand] = b;
            ncand += 1;
        }
    };
    if planar {
        push(betas_n1(&l, &rho, np));
        push(betas_n2(&l, &rho, np));
    } else {
        push(betas_n4(&l, &rho, np));
        push(betas_n2(&l, &rho, np));
        push(betas_n3(&l, &rho, np));
    }
    let nb = if planar { 2 } else { 4 };

    // Pose per candidate; pick the lowest squared reprojection error.
    let mut poses: [Option<Pose>; 3] = [None, None, None];
    for (ci, beta0) in cands.iter().take(ncand).enumerate() {
        let beta = gauss_newton_betas(&l, &rho, np, nb, *beta0);
        // Camera control points.
        let mut cc = [[0.0; 3]; 4];
        for (cp, ccp) in cc.iter_mut().enumerate().take(nc) {
            for kv in 0..4 {
                *ccp = linalg::add(*ccp, linalg::scale(null(kv, cp), beta[kv]));
            }
        }
        // The camera-frame centroid is control point 0: put it in front of the camera.
        if cc[0][2] < 0.0 {
            for ccp in cc.iter_mut() {
                *ccp = linalg::scale(*ccp, -1.0);
            }
        }
        // Cross covariance H = Σ_i (p_i - c0)(pc_i - cc0)ᵀ = Σ_{j,k>=1} S1[j][k] w_j d_kᵀ.
        let mut h = [[0.0; 3]; 3];
        for j in 1..nc {
            for kk in 1..nc {
                let dk = linalg::sub(cc[kk], cc[0]);
                let f = s1[j][kk];
                for a in 0..3 {
                    for b in 0..3 {
                        h[a][b] += f * cw[j][a] * dk[b];
                    }
                }
            }
        }
        let r = horn_rotation(&h);
        let t = linalg::sub(cc[0], linalg::mat_vec(&r, c0));
        if t.iter().all(|x| x.is_finite()) && r.iter().flatten().all(|x| x.is_finite()) {
            poses[ci] = Some(Pose {
                rotation: r,
                translation_mm: t,
            });
        }
    }
    // With exactly 4 points the null space is 4-dimensional and no beta approximation is exact,
    // so Gauss-Newton can end in a wrong minimum: add the P3P solutions of the first three
    // points as candidates (the fourth point picks the right one below).
    let mut extra: heapless::Vec<Pose, 4> = heapless::Vec::new();
    if n == 4 {
        let mut idx = [0usize; 4];
        let mut m = 0;
        subset.visit(model, image, k, &mut |i| {
            idx[m] = i;
            m += 1;
        });
        let xw = [model[idx[0]], model[idx[1]], model[idx[2]]];
        let y = [
            super::bearing(k, image[idx[0]]),
            super::bearing(k, image[idx[1]]),
            super::bearing(k, image[idx[2]]),
        ];
        super::p3p::lambda_twist(&xw, &y, &mut extra);
    }
    let mut all: [Option<Pose>; 7] = [None; 7];
    all[..3].copy_from_slice(&poses);
    for (slot, p) in all[3..].iter_mut().zip(extra.iter()) {
        *slot = Some(*p);
    }
    let poses = all;
    // Pass 4: reprojection errors of all candidates in one sweep.
    let mut err = [0.0f64; 7];
    subset.visit(model, image, k, &mut |i| {
        for (ci, p) in poses.iter().enumerate() {
            if let Some(p) = p {
                err[ci] += super::reprojection_sq(p, k, model[i], image[i]).unwrap_or(1e12);
            }
        }
    });
    let mut best: Option<(Pose, f64)> = None;
    for (ci, p) in poses.iter().enumerate() {
        if let Some(p) = p {
            let better = match &best {
                Some((_, e)) => err[ci] < *e,
                None => true,
            };
            if better && err[ci].is_finite() {
                best = Some((*p, err[ci]));
            }
        }
    }
    match best {
        Some((pose, e)) => Ok(EpnpSolution {
            pose,
            sq_error_px2: e,
            used: n,
        }),
        None => Err(PnpError::Degenerate),
    }
}

/// Rotation maximising Σ cᵢᵀ R pᵢ for the cross covariance `h[a][b] = Σ p_a c_b` (Horn 1987).
pub(crate) fn horn_rotation(h: &Mat3) -> Mat3 {
    let (sxx, sxy, sxz) = (h[0][0], h[0][1], h[0][2]);
    let (syx, syy, syz) = (h[1][0], h[1][1], h[1][2]);
    let (szx, szy, szz) = (h[2][0], h[2][1], h[2][2]);
    let nmat = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (_w, v) = linalg::sym_eigen::<4>(&nmat, 4);
    linalg::quat_to_mat([v[0][3], v[1][3], v[2][3], v[3][3]])
}

/// Selects columns `cols` of L into a least-squares system.
fn solve_cols(l: &[[f64; 10]; 6], rho: &[f64; 6], np: usize, cols: &[usize]) -> Option<[f64; 5]> {
    let mut a = [[0.0; 5]; 6];
    for r in 0..np {
        for (c, &col) in cols.iter().enumerate() {
            a[r][c] = l[r][col];
        }
    }
    linalg::lstsq(&a, rho, np, cols.len())
}

/// N = 1: B11 only.
fn betas_n1(l: &[[f64; 10]; 6], rho: &[f64; 6], np: usize) -> Option<[f64; 4]> {
    let b = solve_cols(l, rho, np, &[0])?;
    Some([libm::sqrt(libm::fabs(b[0])), 0.0, 0.0, 0.0])
}

/// N = 4 (OpenCV's approx 1): B11 B12 B13 B14.
fn betas_n4(l: &[[f64; 10]; 6], rho: &[f64; 6], np: usize) -> Option<[f64; 4]> {
    if np < 4 {
        return None;
    }
    let b = solve_cols(l, rho, np, &[0, 1, 3, 6])?;
    if b[0] < 0.0 {
        let s = libm::sqrt(-b[0]);
        Some([s, -b[1] / s, -b[2] / s, -b[3] / s])
    } else if b[0] > 0.0 {
        let s = libm::sqrt(b[0]);
        Some([s, b[1] / s, b[2] / s, b[3] / s])
    } else {
        None
    }
}

/// N = 2 (approx 2): B11 B12 B22.
fn betas_n2(l: &[[f64; 10]; 6], rho: &[f64; 6], np: usize) -> Option<[f64; 4]> {
    let b = solve_cols(l, rho, np, &[0, 1, 2])?;
    let (mut b0, b1) = if b[0] < 0.0 {
        (
            libm::sqrt(-b[0]),
            if b[2] < 0.0 { libm::sqrt(-b[2]) } else { 0.0 },
        )
    } else {
        (
            libm::sqrt(b[0]),
            if b[2] > 0.0 { libm::sqrt(b[2]) } else { 0.0 },
        )
    };
    if b[1] < 0.0 {
        b0 = -b0;
    }
    Some([b0, b1, 0.0, 0.0])
}

/// N = 3 (approx 3): B11 B12 B22 B13 B23.
fn betas_n3(l: &[[f64; 10]; 6], rho: &[f64; 6], np: usize) -> Option<[f64; 4]> {
    if np < 5 {
        return None;
    }
    let b = solve_cols(l, rho, np, &[0, 1, 2, 3, 4])?;
    let (mut b0, b1) = if b[0] < 0.0 {
        (
            libm::sqrt(-b[0]),
            if b[2] < 0.0 { libm::sqrt(-b[2]) } else { 0.0 },
        )
    } else {
        (
            libm::sqrt(b[0]),
            if b[2] > 0.0 { libm::sqrt(b[2]) } else { 0.0 },
        )
    };
    if b[1] < 0.0 {
        b0 = -b0;
    }
    let b2 = if b0 != 0.0 { b[3] / b0 } else { 0.0 };
    Some([b0, b1, b2, 0.0])
}

/// Gauss-Newton on the first `nb` betas of `Σ L·bb(β) = ρ`.
fn gauss_newton_betas(
    l: &[[f64; 10]; 6],
    rho: &[f64; 6],
    np: usize,
    nb: usize,
    mut beta: [f64; 4],
) -> [f64; 4] {
    for _ in 0..BETA_GN_ITERATIONS {
        let [b1, b2, b3, b4] = beta;
        let bb = [
            b1 * b1,
            b1 * b2,
            b2 * b2,
            b1 * b3,
            b2 * b3,
            b3 * b3,
            b1 * b4,
            b2 * b4,
            b3 * b4,
            b4 * b4,
        ];
        let d = [
            [2.0 * b1, b2, 0.0, b3, 0.0, 0.0, b4, 0.0, 0.0, 0.0],
            [0.0, b1, 2.0 * b2, 0.0, b3, 0.0, 0.0, b4, 0.0, 0.0],
            [0.0, 0.0, 0.0, b1, b2, 2.0 * b3, 0.0, 0.0, b4, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, b1, b2, b3, 2.0 * b4],
        ];
        let mut a = [[0.0; 5]; 6];
        let mut r = [0.0; 6];
        for i in 0..np {
            let mut s = 0.0;
            for c in 0..10 {
                s += l[i][c] * bb[c];
            }
            r[i] = rho[i] - s;
            for j in 0..nb {
                let mut s = 0.0;
                for c in 0..10 {
                    s += l[i][c] * d[j][c];
                }
                a[i][j] = s;
            }
        }
        match linalg::lstsq(&a, &r, np, nb) {
            Some(dx) => {
                let mut step = 0.0;
                let mut size = 0.0;
                for j in 0..nb {
                    beta[j] += dx[j];
                    step += dx[j] * dx[j];
                    size += beta[j] * beta[j];
                }
                if step <= 1e-24 * size {
                    break;
                }
            }
            None => break,
        }
    }
    beta
}
