//! Small fixed-size f64 linear algebra for the PnP solvers: 3-vectors, 3x3 matrices, cyclic
//! Jacobi and tridiagonal-QL eigen solvers for small symmetric matrices, a Householder
//! least-squares solver and a 6x6 Cholesky solve. Everything is written out in plain f64 arithmetic in a fixed order (no FMA
//! intrinsics, no platform maths), so the bits are the same on every machine.

/// 3x3 matrix, row-major.
pub type Mat3 = [[f64; 3]; 3];
/// 3-vector.
pub type Vec3 = [f64; 3];

/// 3x3 identity matrix.
pub const IDENTITY3: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

#[inline]
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
pub fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

#[inline]
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
pub fn norm_sq(a: Vec3) -> f64 {
    dot(a, a)
}

#[inline]
pub fn norm(a: Vec3) -> f64 {
    libm::sqrt(dot(a, a))
}

/// `m * v`.
#[inline]
pub fn mat_vec(m: &Mat3, v: Vec3) -> Vec3 {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

/// `a * b`.
pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for (i, row) in c.iter_mut().enumerate() {
        for (j, cij) in row.iter_mut().enumerate() {
            *cij = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

/// Transpose (used by the tests).
#[allow(dead_code)]
pub fn transpose(a: &Mat3) -> Mat3 {
    [
        [a[0][0], a[1][0], a[2][0]],
        [a[0][1], a[1][1], a[2][1]],
        [a[0][2], a[1][2], a[2][2]],
    ]
}

/// Determinant (used by the tests).
#[allow(dead_code)]
pub fn det3(a: &Mat3) -> f64 {
    dot(a[0], cross(a[1], a[2]))
}

/// Largest deviation of an entry of RᵀR from the identity that a matrix taken for a rotation
/// may have (P3P solutions, the start of a refinement).
pub const ROTATION_TOLERANCE: f64 = 1e-7;

/// True when `r` is a rotation: RᵀR within [`ROTATION_TOLERANCE`] of I entry by entry, and
/// det > 0 (false for NaN).
pub fn is_rotation(r: &Mat3) -> bool {
    let rtr = mat_mul(&transpose(r), r);
    for (i, row) in rtr.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            let want = if i == j { 1.0 } else { 0.0 };
            if !(libm::fabs(v - want) <= ROTATION_TOLERANCE) {
                return false;
            }
        }
    }
    dot(r[0], cross(r[1], r[2])) > 0.0
}

/// Inverse of a 3x3 matrix by the adjugate; `None` when |det| is below `tiny`.
pub fn inv3(a: &Mat3, tiny: f64) -> Option<Mat3> {
    let c0 = cross(a[1], a[2]);
    let c1 = cross(a[2], a[0]);
    let c2 = cross(a[0], a[1]);
    let det = dot(a[0], c0);
    if !(libm::fabs(det) > tiny) {
        return None;
    }
    let id = 1.0 / det;
    // Columns of the inverse are the cross products divided by det.
    Some([
        [c0[0] * id, c1[0] * id, c2[0] * id],
        [c0[1] * id, c1[1] * id, c2[1] * id],
        [c0[2] * id, c1[2] * id, c2[2] * id],
    ])
}

/// Rotation matrix of the rotation vector `w` (axis * angle, rad), by Rodrigues' formula.
pub fn exp_so3(w: Vec3) -> Mat3 {
    let th2 = norm_sq(w);
    let (a, b) = if th2 < 1e-16 {
        // Taylor series of sin(x)/x and (1-cos x)/x^2.
        (1.0 - th2 / 6.0, 0.5 - th2 / 24.0)
    } else {
        let th = libm::sqrt(th2);
        (libm::sin(th) / th, (1.0 - libm::cos(th)) / th2)
    };
    let (x, y, z) = (w[0], w[1], w[2]);
    [
        [
            1.0 - b * (y * y + z * z),
            b * x * y - a * z,
            b * x * z + a * y,
        ],
        [
            b * x * y + a * z,
            1.0 - b * (x * x + z * z),
            b * y * z - a * x,
        ],
        [
            b * x * z - a * y,
            b * y * z + a * x,
            1.0 - b * (x * x + y * y),
        ],
    ]
}

/// Rotation matrix of a (not necessarily unit) quaternion `q = (w, x, y, z)`.
pub fn quat_to_mat(q: [f64; 4]) -> Mat3 {
    let n = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    let s = if n > 0.0 { 2.0 / n } else { 0.0 };
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    [
        [
            1.0 - s * (y * y + z * z),
            s * (x * y - w * z),
            s * (x * z + w * y),
        ],
        [
            s * (x * y + w * z),
            1.0 - s * (x * x + z * z),
            s * (y * z - w * x),
        ],
        [
            s * (x * z - w * y),
            s * (y * z + w * x),
            1.0 - s * (x * x + y * y),
        ],
    ]
}

/// Eigen decomposition of the leading `n x n` block of the symmetric matrix `a` by cyclic Jacobi
/// rotations. Returns the eigenvalues in ascending order and the matching eigenvectors as the
/// columns of the second matrix (only the leading `n x n` block is meaningful).
///
/// Jacobi is slower than tridiagonal QL but has excellent relative accuracy on the small
/// eigenvalues, which are the ones EPnP needs, and its fixed sweep order keeps it deterministic.
pub fn sym_eigen<const N: usize>(a: &[[f64; N]; N], n: usize) -> ([f64; N], [[f64; N]; N]) {
    let n = if n > N { N } else { n };
    let mut m = *a;
    let mut v = [[0.0; N]; N];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..50 {
        let mut off = 0.0;
        let mut diag = 0.0;
        for i in 0..n {
            diag += m[i][i] * m[i][i];
            for j in (i + 1)..n {
                off += m[i][j] * m[i][j];
            }
        }
        if off <= 1e-32 * diag || off == 0.0 {
            break;
        }
        for p in 0..n {
            for q in (p + 1)..n {
                let apq = m[p][q];
                if apq == 0.0 {
                    continue;
                }
                let app = m[p][p];
                let aqq = m[q][q];
                let theta = (aqq - app) / (2.0 * apq);
                let t = {
                    let at = libm::fabs(theta);
                    let t = if at > 1e150 {
                        0.5 / at
                    } else {
                        1.0 / (at + libm::sqrt(theta * theta + 1.0))
                    };
                    if theta < 0.0 { -t } else { t }
                };
                let c = 1.0 / libm::sqrt(t * t + 1.0);
                let s = t * c;
                // Rotate rows/columns p and q: A' = J^T A J.
                for k in 0..n {
                    let akp = m[k][p];
                    let akq = m[k][q];
                    m[k][p] = c * akp - s * akq;
                    m[k][q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let apk = m[p][k];
                    let aqk = m[q][k];
                    m[p][k] = c * apk - s * aqk;
                    m[q][k] = s * apk + c * aqk;
                }
                m[p][q] = 0.0;
                m[q][p] = 0.0;
                for row in v.iter_mut().take(n) {
                    let vkp = row[p];
                    let vkq = row[q];
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut w = [0.0; N];
    for i in 0..n {
        w[i] = m[i][i];
    }
    sort_ascending(&mut w, &mut v, n);
    (w, v)
}

/// Sorts eigenvalues ascending with their eigenvector columns (selection sort; ties keep the
/// lower index first, so the order is deterministic).
fn sort_ascending<const N: usize>(w: &mut [f64; N], v: &mut [[f64; N]; N], n: usize) {
    for i in 0..n {
        let mut best = i;
        for j in (i + 1)..n {
            if w[j] < w[best] {
                best = j;
            }
        }
        if best != i {
            w.swap(i, best);
            for row in v.iter_mut().take(n) {
                row.swap(i, best);
            }
        }
    }
}

/// Eigen decomposition of the leading `n x n` block of the symmetric matrix `a` by Householder
/// tridiagonalisation and the implicit QL algorithm. Same contract as [`sym_eigen`]: eigenvalues
/// ascending, eigenvectors as columns.
///
/// About 6x fewer flops than cyclic Jacobi at 12 x 12 (EPnP's MᵀM). Its error on an eigenvalue
/// is absolute (~1e-16 x the largest), which is ample for EPnP's null space: the smallest
/// eigenvalues there are noise-level, many orders above that. Fixed operation order: the same
/// bits on every machine. Falls back to [`sym_eigen`] in the (never observed) case that an
/// eigenvalue does not converge in 30 QL steps, or on non-finite input.
pub fn sym_eigen_ql<const N: usize>(a: &[[f64; N]; N], n: usize) -> ([f64; N], [[f64; N]; N]) {
    let n = if n > N { N } else { n };
    let mut z = *a;
    let mut d = [0.0; N];
    let mut e = [0.0; N];
    if n == 0 {
        return (d, z);
    }
    tridiagonalize(&mut z, n, &mut d, &mut e);
    if !tridiagonal_ql(&mut z, n, &mut d, &mut e) {
        return sym_eigen(a, n);
    }
    sort_ascending(&mut d, &mut z, n);
    for row in z.iter_mut().skip(n) {
        row.iter_mut().for_each(|x| *x = 0.0);
    }
    (d, z)
}

/// Householder reduction of the symmetric `z` (leading `n x n`) to tridiagonal form: diagonal in
/// `d`, sub-diagonal in `e[1..n]`; `z` becomes the accumulated orthogonal transform.
fn tridiagonalize<const N: usize>(
    z: &mut [[f64; N]; N],
    n: usize,
    d: &mut [f64; N],
    e: &mut [f64; N],
) {
    for i in (1..n).rev() {
        let l = i - 1;
        let mut h = 0.0;
        if l > 0 {
            let mut scale = 0.0;
            for k in 0..i {
                scale += libm::fabs(z[i][k]);
            }
            if scale == 0.0 {
                e[i] = z[i][l];
            } else {
                for k in 0..i {
                    z[i][k] /= scale;
                    h += z[i][k] * z[i][k];
                }
                let f = z[i][l];
                let g = if f >= 0.0 {
                    -libm::sqrt(h)
                } else {
                    libm::sqrt(h)
                };
                e[i] = scale * g;
                h -= f * g;
                z[i][l] = f - g;
                let mut f = 0.0;
                for j in 0..i {
                    z[j][i] = z[i][j] / h;
                    let mut g = 0.0;
                    for k in 0..=j {
                        g += z[j][k] * z[i][k];
                    }
                    for k in (j + 1)..i {
                        g += z[k][j] * z[i][k];
                    }
                    e[j] = g / h;
                    f += e[j] * z[i][j];
                }
                let hh = f / (h + h);
                for j in 0..i {
                    let f = z[i][j];
                    let g = e[j] - hh * f;
                    e[j] = g;
                    for k in 0..=j {
                        z[j][k] -= f * e[k] + g * z[i][k];
                    }
                }
            }
        } else {
            e[i] = z[i][l];
        }
        d[i] = h;
    }
    d[0] = 0.0;
    e[0] = 0.0;
    for i in 0..n {
        if d[i] != 0.0 {
            for j in 0..i {
                let mut g = 0.0;
                for k in 0..i {
                    g += z[i][k] * z[k][j];
                }
                for k in 0..i {
                    z[k][j] -= g * z[k][i];
                }
            }
        }
        d[i] = z[i][i];
        z[i][i] = 1.0;
        for j in 0..i {
            z[j][i] = 0.0;
            z[i][j] = 0.0;
        }
    }
}

/// sqrt(a² + b²) without destructive underflow or overflow.
fn hypot(a: f64, b: f64) -> f64 {
    let (aa, ab) = (libm::fabs(a), libm::fabs(b));
    if aa > ab {
        let r = ab / aa;
        aa * libm::sqrt(1.0 + r * r)
    } else if ab == 0.0 {
        0.0
    } else {
        let r = aa / ab;
        ab * libm::sqrt(1.0 + r * r)
    }
}

/// Implicit QL with Wilkinson-style shifts on the tridiagonal (`d`, `e[1..n]`), rotating the
/// columns of `z`. False when a step limit is hit or a value is not finite.
fn tridiagonal_ql<const N: usize>(
    z: &mut [[f64; N]; N],
    n: usize,
    d: &mut [f64; N],
    e: &mut [f64; N],
) -> bool {
    for i in 1..n {
        e[i - 1] = e[i];
    }
    e[n - 1] = 0.0;
    for l in 0..n {
        let mut iter = 0;
        loop {
            let mut m = l;
            while m + 1 < n {
                let dd = libm::fabs(d[m]) + libm::fabs(d[m + 1]);
                if !(libm::fabs(e[m]) > f64::EPSILON * dd) {
                    break;
                }
                m += 1;
            }
            if m == l {
                break;
            }
            iter += 1;
            if iter > 30 {
                return false;
            }
            let mut g = (d[l + 1] - d[l]) / (2.0 * e[l]);
            let mut r = hypot(g, 1.0);
            g = d[m] - d[l]
                + e[l]
                    / (g + if g >= 0.0 {
                        libm::fabs(r)
                    } else {
                        -libm::fabs(r)
                    });
            let (mut s, mut c, mut p) = (1.0, 1.0, 0.0);
            let mut deflated = false;
            let mut i = m;
            while i > l {
                i -= 1;
                let f = s * e[i];
                let b = c * e[i];
                r = hypot(f, g);
                e[i + 1] = r;
                if r == 0.0 {
                    d[i + 1] -= p;
                    e[m] = 0.0;
                    deflated = true;
                    break;
                }
                s = f / r;
                c = g / r;
                g = d[i + 1] - p;
                r = (d[i] - g) * s + 2.0 * c * b;
                p = s * r;
                d[i + 1] = g + p;
                g = c * r - b;
                for row in z.iter_mut().take(n) {
                    let f = row[i + 1];
                    row[i + 1] = s * row[i] + c * f;
                    row[i] = c * row[i] - s * f;
                }
            }
            if deflated {
                continue;
            }
            d[l] -= p;
            e[l] = g;
            e[m] = 0.0;
            if !(d[l].is_finite() && g.is_finite()) {
                return false;
            }
        }
    }
    true
}

/// Least-squares solution of `A x = b` for an `m x n` system (m <= 6, n <= 5, m >= n) by
/// Householder QR. `None` when A is rank deficient.
pub fn lstsq(a: &[[f64; 5]; 6], b: &[f64; 6], m: usize, n: usize) -> Option<[f64; 5]> {
    let mut a = *a;
    let mut b = *b;
    if m < n || m > 6 || n > 5 {
        return None;
    }
    let mut scale_ref = 0.0;
    for row in a.iter().take(m) {
        for x in row.iter().take(n) {
            scale_ref += x * x;
        }
    }
    let tiny = 1e-24 * (scale_ref + 1e-300);
    for k in 0..n {
        let mut nrm = 0.0;
        for row in a.iter().take(m).skip(k) {
            nrm += row[k] * row[k];
        }
        if !(nrm > tiny) {
            return None;
        }
        let nrm = libm::sqrt(nrm);
        let alpha = if a[k][k] > 0.0 { -nrm } else { nrm };
        // v = a[k..m][k] - alpha e_k
        let mut v = [0.0; 6];
        for i in k..m {
            v[i] = a[i][k];
        }
        v[k] -= alpha;
        let mut vv = 0.0;
        for vi in v.iter().take(m).skip(k) {
            vv += vi * vi;
        }
        if vv == 0.0 {
            continue;
        }
        for j in k..n {
            let mut s = 0.0;
            for i in k..m {
                s += v[i] * a[i][j];
            }
            let f = 2.0 * s / vv;
            for i in k..m {
                a[i][j] -= f * v[i];
            }
        }
        let mut s = 0.0;
        for i in k..m {
            s += v[i] * b[i];
        }
        let f = 2.0 * s / vv;
        for i in k..m {
            b[i] -= f * v[i];
        }
    }
    let mut x = [0.0; 5];
    for k in (0..n).rev() {
        let mut s = b[k];
        for j in (k + 1)..n {
            s -= a[k][j] * x[j];
        }
        if a[k][k] == 0.0 {
            return None;
        }
        x[k] = s / a[k][k];
    }
    Some(x)
}

/// Solves `H x = g` for a symmetric positive definite 6x6 `H` by Cholesky; `None` if `H` is not
/// positive definite.
pub fn cholesky_solve6(h: &[[f64; 6]; 6], g: &[f64; 6]) -> Option<[f64; 6]> {
    let mut l = [[0.0; 6]; 6];
    for i in 0..6 {
        for j in 0..=i {
            let mut s = h[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if !(s > 0.0) {
                    return None;
                }
                l[i][i] = libm::sqrt(s);
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut y = [0.0; 6];
    for i in 0..6 {
        let mut s = g[i];
        for k in 0..i {
            s -= l[i][k] * y[k];
        }
        y[i] = s / l[i][i];
    }
    let mut x = [0.0; 6];
    for i in (0..6).rev() {
        let mut s = y[i];
        for k in (i + 1)..6 {
            s -= l[k][i] * x[k];
        }
        x[i] = s / l[i][i];
    }
    Some(x)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_reconstructs_symmetric_matrix() {
        let a = [
            [4.0, 1.0, 0.5, 0.2],
            [1.0, 3.0, 0.1, 0.7],
            [0.5, 0.1, 2.0, 0.3],
            [0.2, 0.7, 0.3, 1.0],
        ];
        let (w, v) = sym_eigen(&a, 4);
        for i in 0..3 {
            assert!(w[i] <= w[i + 1]);
        }
        for i in 0..4 {
            for j in 0..4 {
                let mut s = 0.0;
                for k in 0..4 {
                    s += v[i][k] * w[k] * v[j][k];
                }
                assert!((s - a[i][j]).abs() < 1e-12, "{i} {j} {s}");
            }
        }
    }

    fn reconstruct_err<const N: usize>(
        a: &[[f64; N]; N],
        w: &[f64; N],
        v: &[[f64; N]; N],
        n: usize,
    ) -> f64 {
        let mut worst: f64 = 0.0;
        for i in 0..n {
            for j in 0..n {
                let mut s = 0.0;
                for k in 0..n {
                    s += v[i][k] * w[k] * v[j][k];
                }
                worst = worst.max((s - a[i][j]).abs());
            }
        }
        worst
    }

    #[test]
    fn ql_matches_jacobi_on_random_psd_12x12() {
        // MᵀM-like: sums of outer products of random rows, rank-deficient by design in half
        // of the cases (8 rows < 12) so that there is a true null space.
        let mut state = 0x1234_5678_u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
        };
        for case in 0..50 {
            let rows = if case % 2 == 0 { 8 } else { 40 };
            let mut a = [[0.0; 12]; 12];
            for _ in 0..rows {
                let r: [f64; 12] = core::array::from_fn(|_| next());
                for i in 0..12 {
                    for j in 0..12 {
                        a[i][j] += r[i] * r[j];
                    }
                }
            }
            let (wq, vq) = sym_eigen_ql(&a, 12);
            let (wj, vj) = sym_eigen(&a, 12);
            assert!(reconstruct_err(&a, &wq, &vq, 12) < 1e-12, "case {case}");
            for k in 0..12 {
                assert!((wq[k] - wj[k]).abs() < 1e-12, "case {case} eigenvalue {k}");
                if k > 0 {
                    assert!(wq[k - 1] <= wq[k]);
                }
                // orthonormal columns
                for l in 0..12 {
                    let dot: f64 = (0..12).map(|i| vq[i][k] * vq[i][l]).sum();
                    let want = if k == l { 1.0 } else { 0.0 };
                    assert!((dot - want).abs() < 1e-12, "case {case} ({k},{l})");
                }
            }
            // the null space (4 smallest) spans the same subspace as Jacobi's: projector equal
            for i in 0..12 {
                for j in 0..12 {
                    let pq: f64 = (0..4).map(|k| vq[i][k] * vq[j][k]).sum();
                    let pj: f64 = (0..4).map(|k| vj[i][k] * vj[j][k]).sum();
                    if case % 2 == 0 {
                        assert!((pq - pj).abs() < 1e-9, "case {case} projector ({i},{j})");
                    }
                }
            }
        }
    }

    #[test]
    fn ql_handles_diagonal_small_and_degenerate_input() {
        let a = [[3.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]];
        let (w, v) = sym_eigen_ql(&a, 3);
        assert_eq!(w, [1.0, 2.0, 3.0]);
        assert!(reconstruct_err(&a, &w, &v, 3) == 0.0);
        let zero = [[0.0; 4]; 4];
        let (w, _) = sym_eigen_ql(&zero, 4);
        assert_eq!(w, [0.0; 4]);
        let one = [[5.0]];
        assert_eq!(sym_eigen_ql(&one, 1).0, [5.0]);
        // leading block only
        let mut b = [[0.0; 5]; 5];
        b[0][0] = 2.0;
        b[1][1] = 1.0;
        b[0][1] = 0.5;
        b[1][0] = 0.5;
        b[4][4] = 100.0; // outside the block: ignored
        let (w, v) = sym_eigen_ql(&b, 2);
        assert!(reconstruct_err(&b, &w, &v, 2) < 1e-15);
        assert!(w[0] < w[1] && w[1] < 3.0);
        // NaN input does not panic
        let nan = [[f64::NAN, 1.0], [1.0, 2.0]];
        let _ = sym_eigen_ql(&nan, 2);
    }

    #[test]
    fn lstsq_solves_overdetermined_consistent_system() {
        let mut a = [[0.0; 5]; 6];
        let x_true = [1.0, -2.0, 0.5];
        let mut b = [0.0; 6];
        for i in 0..6 {
            for j in 0..3 {
                a[i][j] = ((i * 3 + j) as f64 * 0.37).sin() + if i == j { 2.0 } else { 0.0 };
                b[i] += a[i][j] * x_true[j];
            }
        }
        let x = lstsq(&a, &b, 6, 3).unwrap();
        for j in 0..3 {
            assert!((x[j] - x_true[j]).abs() < 1e-12);
        }
    }

    #[test]
    fn exp_so3_is_a_rotation() {
        let r = exp_so3([0.3, -0.2, 0.9]);
        let rtr = mat_mul(&transpose(&r), &r);
        for i in 0..3 {
            for j in 0..3 {
                let e = if i == j { 1.0 } else { 0.0 };
                assert!((rtr[i][j] - e).abs() < 1e-14);
            }
        }
        assert!((det3(&r) - 1.0).abs() < 1e-14);
    }

    #[test]
    fn inverse_and_cholesky() {
        let a = [[2.0, 0.5, 0.1], [0.3, 1.5, -0.2], [0.0, 0.4, 3.0]];
        let ai = inv3(&a, 1e-12).unwrap();
        let p = mat_mul(&a, &ai);
        for i in 0..3 {
            for j in 0..3 {
                let e = if i == j { 1.0 } else { 0.0 };
                assert!((p[i][j] - e).abs() < 1e-14);
            }
        }
        let mut h = [[0.0; 6]; 6];
        for i in 0..6 {
            for j in 0..6 {
                h[i][j] = if i == j {
                    4.0
                } else {
                    1.0 / (1.0 + (i + j) as f64)
                };
            }
        }
        let g = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let x = cholesky_solve6(&h, &g).unwrap();
        for i in 0..6 {
            let mut s = 0.0;
            for j in 0..6 {
                s += h[i][j] * x[j];
            }
            assert!((s - g[i]).abs() < 1e-12);
        }
    }
}
