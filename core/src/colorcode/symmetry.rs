//! Mirror-symmetry fitting (SPEC 6, last bullet): find the symmetry frame `R_sym` and the mirror
//! axis of a model from its vertices, and measure how well the mirrored model lies on itself.
//!
//! Method (deterministic, f64, no allocation):
//! 1. Candidate frames: the model's own axes (identity) and the principal axes of the vertex
//!    covariance (3x3 cyclic Jacobi, eigenvalues descending, each axis signed so that its largest
//!    component is positive, the third axis negated if needed for a proper rotation).
//! 2. Candidate planes: for each frame and axis `a`, the plane with normal `n` = row `a` through
//!    the box mid along `n` (`(min + max) / 2` of `n . x` over all vertices), which is exactly
//!    where the symmetric colour code folds ([`super::ColorCodeSpec`]).
//! 3. Score of a plane: reflect a deterministic, evenly spread subsample of the vertices (query
//!    `k` is vertex `k * N / Q`) and take the distance of each reflected point to the nearest
//!    vertex (brute force over all N vertices). RMS decides.
//! 4. The best plane of each frame is refined by a pattern search on its normal (tilts of 3
//!    degrees down to 3/16 degree about the two in-plane axes) and on its offset from the box
//!    mid (1.5 mm down to 0.09 mm: scanned meshes have stray bits that move the box),
//!    and the better of the two refined planes wins; the identity frame wins ties within 10 %
//!    of RMS, so objects already aligned keep their own axes.
//! 5. The winning frame is re-orthonormalised around the refined normal (right-handed), and the
//!    final RMS, maximum and 95th percentile are measured on a larger subsample.
//!
//! Distances to vertices overestimate distances to the surface by up to about half the vertex
//! spacing, so a tolerance of a few mm suits scanned meshes like LM-O's.
//!
//! Length: the fitting is about 640 lines; the rest of the file is its tests.

use core::fmt;

/// Why a mirror fit could not run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum SymmetryError {
    /// Fewer than 4 points.
    TooFewPoints {
        /// Points given.
        n: usize,
    },
    /// A point holds NaN or infinity.
    NonFinite,
    /// A query count in the params is 0 (or, for [`mirror_residuals`], the axis is not 0..3 or
    /// the plane is not finite).
    InvalidParams,
    /// The scratch holds fewer points than the model.
    ScratchTooSmall {
        /// Scratch length in points.
        len: usize,
        /// Points needed.
        needed: usize,
    },
}

impl fmt::Display for SymmetryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooFewPoints { n } => write!(f, "mirror fit needs at least 4 points, got {n}"),
            Self::NonFinite => write!(f, "non-finite model point"),
            Self::InvalidParams => write!(f, "invalid mirror fit parameters"),
            Self::ScratchTooSmall { len, needed } => {
                write!(f, "mirror fit scratch holds {len} points, needs {needed}")
            }
        }
    }
}

impl core::error::Error for SymmetryError {}

/// Parameters of [`fit_mirror_symmetry`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct MirrorFitParams {
    /// Reflected points used for the final statistics (default 2000; capped at the point count).
    pub final_queries: usize,
    /// Reflected points used to choose and refine the plane (default 256).
    pub search_queries: usize,
    /// Refine the best candidate normals by pattern search (default true).
    pub refine: bool,
}

impl Default for MirrorFitParams {
    fn default() -> Self {
        Self {
            final_queries: 2000,
            search_queries: 256,
            refine: true,
        }
    }
}

/// The best mirror plane found.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct MirrorFit {
    /// Model -> symmetry frame rotation, row-major (rows = frame axes; det +1).
    pub r_sym: [[f32; 3]; 3],
    /// Axis of the frame normal to the mirror plane (0 = x, 1 = y, 2 = z); the plane is
    /// `p_axis = plane_mm` in the symmetry frame.
    pub axis: usize,
    /// Position of the fitted plane along the axis in the symmetry frame, mm. The colour code
    /// folds at the box mid unless the spec is re-centred on this plane
    /// ([`super::ColorCodeSpec::with_mirror_plane`]).
    pub plane_mm: f32,
    /// Box mid of the vertices along the axis in the symmetry frame, mm.
    pub box_mid_mm: f32,
    /// RMS distance from a reflected vertex to the nearest vertex, mm.
    pub rms_mm: f32,
    /// 95th percentile of that distance, mm (resolution 0.05 mm, saturating at 51.2 mm).
    pub p95_mm: f32,
    /// Maximum of that distance, mm.
    pub max_mm: f32,
    /// True when the winning frame came from the principal axes, false for the model's axes.
    pub from_principal_axes: bool,
}

/// The decision SPEC 6 asks for: the mirrored mesh lies on itself when the RMS distance is at
/// most `tol_mm` and 95 % of the reflected vertices are within `2 tol_mm` (a few stray scan
/// vertices may not mirror; a missing part or a bump moves both numbers).
pub fn is_mirror_symmetric(fit: &MirrorFit, tol_mm: f32) -> bool {
    fit.rms_mm <= tol_mm && fit.p95_mm <= 2.0 * tol_mm
}

type V3 = [f64; 3];

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: V3) -> V3 {
    let n = libm::sqrt(dot(a, a));
    if n > 0.0 {
        [a[0] / n, a[1] / n, a[2] / n]
    } else {
        [1.0, 0.0, 0.0]
    }
}

fn to_v3(p: &[f32; 3]) -> V3 {
    [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]
}

/// Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations. Returns the
/// eigenvalues and the eigenvectors as rows (`vecs[i]` belongs to `vals[i]`), unsorted.
pub fn jacobi_eigen_symmetric(m: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let mut a = m;
    // v columns are eigenvectors; stored as v[row][col].
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..64 {
        let off = libm::fabs(a[0][1]) + libm::fabs(a[0][2]) + libm::fabs(a[1][2]);
        let scale = libm::fabs(a[0][0]) + libm::fabs(a[1][1]) + libm::fabs(a[2][2]);
        if off <= 1e-15 * scale || off == 0.0 {
            break;
        }
        for (p, q) in [(0usize, 1usize), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = {
                let s = if theta >= 0.0 { 1.0 } else { -1.0 };
                s / (libm::fabs(theta) + libm::sqrt(theta * theta + 1.0))
            };
            let c = 1.0 / libm::sqrt(t * t + 1.0);
            let s = t * c;
            // A <- J^T A J with J the rotation in the (p, q) plane.
            for row in a.iter_mut() {
                let akp = row[p];
                let akq = row[q];
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (rp, rq) = (a[p], a[q]);
            for k in 0..3 {
                a[p][k] = c * rp[k] - s * rq[k];
                a[q][k] = s * rp[k] + c * rq[k];
            }
            for row in v.iter_mut() {
                let vp = row[p];
                let vq = row[q];
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let vals = [a[0][0], a[1][1], a[2][2]];
    let vecs = [0, 1, 2].map(|i| [v[0][i], v[1][i], v[2][i]]);
    (vals, vecs)
}

/// Principal-axes frame of the points: rows = eigenvectors of the covariance, eigenvalues
/// descending, signed deterministically, det +1.
fn principal_frame(points: &[[f32; 3]]) -> [V3; 3] {
    let n = points.len() as f64;
    let mut c = [0f64; 3];
    for p in points {
        let p = to_v3(p);
        for i in 0..3 {
            c[i] += p[i];
        }
    }
    c = c.map(|v| v / n);
    let mut cov = [[0f64; 3]; 3];
    for p in points {
        let d = {
            let p = to_v3(p);
            [p[0] - c[0], p[1] - c[1], p[2] - c[2]]
        };
        for i in 0..3 {
            for j in 0..3 {
                cov[i][j] += d[i] * d[j];
            }
        }
    }
    let (vals, vecs) = jacobi_eigen_symmetric(cov);
    let mut order = [0usize, 1, 2];
    // Stable sort of 3 by eigenvalue, descending.
    for i in 0..3 {
        for j in 0..2 - i {
            if vals[order[j]] < vals[order[j + 1]] {
                order.swap(j, j + 1);
            }
        }
    }
    let mut rows = order.map(|i| normalize(vecs[i]));
    for r in rows.iter_mut() {
        let mut big = 0;
        for k in 1..3 {
            if libm::fabs(r[k]) > libm::fabs(r[big]) {
                big = k;
            }
        }
        if r[big] < 0.0 {
            *r = r.map(|v| -v);
        }
    }
    if dot(cross(rows[0], rows[1]), rows[2]) < 0.0 {
        rows[2] = rows[2].map(|v| -v);
    }
    rows
}

/// Box mid of the points along `n`.
fn box_mid(points: &[[f32; 3]], n: V3) -> f64 {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for p in points {
        let d = dot(to_v3(p), n);
        lo = lo.min(d);
        hi = hi.max(d);
    }
    (lo + hi) / 2.0
}

const HIST_BINS: usize = 1024;
const HIST_STEP_MM: f64 = 0.05;

struct PlaneScore {
    rms: f64,
    max: f64,
    p95: f64,
}

/// The vertices searched for the nearest neighbour of a reflected point: as given (brute force),
/// or sorted by x (scan outward from the reflected point's x, stop once `dx^2` alone reaches the
/// best squared distance). Both return the exact minimum, so the fit is the same bit for bit.
struct Refs<'a> {
    pts: &'a [[f32; 3]],
    sorted_x: bool,
}

impl Refs<'_> {
    #[inline]
    fn dist_sq(o: &[f32; 3], r: [f32; 3]) -> f32 {
        let dx = o[0] - r[0];
        let dy = o[1] - r[1];
        let dz = o[2] - r[2];
        dx * dx + dy * dy + dz * dz
    }

    /// Squared distance (f32) from `r` to the nearest vertex.
    fn nearest_sq(&self, r: [f32; 3]) -> f32 {
        let mut best = f32::INFINITY;
        if !self.sorted_x {
            for o in self.pts {
                let e = Self::dist_sq(o, r);
                if e < best {
                    best = e;
                }
            }
            return best;
        }
        let start = self.pts.partition_point(|o| o[0] < r[0]);
        for o in &self.pts[start..] {
            let dx = o[0] - r[0];
            if dx * dx >= best {
                break;
            }
            let e = Self::dist_sq(o, r);
            if e < best {
                best = e;
            }
        }
        for o in self.pts[..start].iter().rev() {
            let dx = o[0] - r[0];
            if dx * dx >= best {
                break;
            }
            let e = Self::dist_sq(o, r);
            if e < best {
                best = e;
            }
        }
        best
    }
}

/// Reflects `q` evenly spread vertices across the plane `n . x = d` and measures the distance to
/// the nearest vertex. Gives up (RMS = +inf) once the running sum shows the RMS will exceed
/// `abort_rms`.
fn score_plane(
    points: &[[f32; 3]],
    refs: &Refs<'_>,
    n: V3,
    d: f64,
    q: usize,
    want_hist: bool,
    abort_rms: f64,
) -> PlaneScore {
    let len = points.len();
    let q = q.min(len).max(1);
    let abort_sum = abort_rms * abort_rms * q as f64;
    let mut sum = 0f64;
    let mut max = 0f64;
    let mut hist = [0u32; HIST_BINS];
    for k in 0..q {
        // Query k is vertex k * len / q (in u128: no overflow for any slice length).
        let p = to_v3(&points[(k as u128 * len as u128 / q as u128) as usize]);
        let t = 2.0 * (dot(p, n) - d);
        // Squared distances in f32 (mm scale, ample precision to pick the nearest vertex).
        let r = [
            (p[0] - t * n[0]) as f32,
            (p[1] - t * n[1]) as f32,
            (p[2] - t * n[2]) as f32,
        ];
        let best = f64::from(refs.nearest_sq(r));
        sum += best;
        if sum > abort_sum {
            return PlaneScore {
                rms: f64::INFINITY,
                max: f64::INFINITY,
                p95: f64::INFINITY,
            };
        }
        let dist = libm::sqrt(best);
        if dist > max {
            max = dist;
        }
        if want_hist {
            let bin = ((dist / HIST_STEP_MM) as usize).min(HIST_BINS - 1);
            hist[bin] += 1;
        }
    }
    let mut p95 = 0.0;
    if want_hist {
        // Smallest bin edge with at least 95 % of the queries at or below it.
        let need = (q * 95).div_ceil(100) as u32;
        let mut acc = 0u32;
        for (i, &h) in hist.iter().enumerate() {
            acc += h;
            if acc >= need {
                p95 = (i + 1) as f64 * HIST_STEP_MM;
                break;
            }
        }
    }
    PlaneScore {
        rms: libm::sqrt(sum / q as f64),
        max,
        p95,
    }
}

/// Residuals of one mirror plane, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct MirrorResiduals {
    /// RMS distance from a reflected vertex to the nearest vertex, mm.
    pub rms_mm: f32,
    /// 95th percentile (0.05 mm resolution, saturating at 51.2 mm), mm.
    pub p95_mm: f32,
    /// Maximum, mm.
    pub max_mm: f32,
}

/// Measures a given mirror plane: row `axis` of `r_sym` is the normal, the plane is
/// `p_axis = plane_mm` in the symmetry frame; `queries` evenly spread vertices are reflected
/// (e.g. to check a hand-made `R_sym`, or a plane elsewhere than the box mid).
pub fn mirror_residuals(
    points: &[[f32; 3]],
    r_sym: &[[f32; 3]; 3],
    axis: usize,
    plane_mm: f32,
    queries: usize,
) -> Result<MirrorResiduals, SymmetryError> {
    if points.len() < 4 {
        return Err(SymmetryError::TooFewPoints { n: points.len() });
    }
    if axis >= 3 || queries == 0 || !plane_mm.is_finite() {
        return Err(SymmetryError::InvalidParams);
    }
    if points.iter().chain(r_sym).flatten().any(|v| !v.is_finite()) {
        return Err(SymmetryError::NonFinite);
    }
    let n = normalize(to_v3(&r_sym[axis]));
    let refs = Refs {
        pts: points,
        sorted_x: false,
    };
    let s = score_plane(
        points,
        &refs,
        n,
        f64::from(plane_mm),
        queries,
        true,
        f64::INFINITY,
    );
    Ok(MirrorResiduals {
        rms_mm: s.rms as f32,
        p95_mm: s.p95 as f32,
        max_mm: s.max as f32,
    })
}

/// Tangent basis of a unit normal.
fn tangents(n: V3) -> (V3, V3) {
    let mut e = [0.0; 3];
    let mut small = 0;
    for k in 1..3 {
        if libm::fabs(n[k]) < libm::fabs(n[small]) {
            small = k;
        }
    }
    e[small] = 1.0;
    let t1 = normalize(cross(n, e));
    let t2 = cross(n, t1);
    (t1, t2)
}

/// Pattern search on the plane: tilts of the normal and shifts of the offset `delta` from the box
/// mid; returns the refined normal, offset and search RMS.
fn refine_plane(
    points: &[[f32; 3]],
    refs: &Refs<'_>,
    mut n: V3,
    mut rms: f64,
    q: usize,
) -> (V3, f64, f64) {
    let mut delta = 0.0f64;
    for deg in [3.0f64, 1.5, 0.75, 0.375, 0.1875] {
        let step = libm::tan(deg * core::f64::consts::PI / 180.0);
        // Offset steps of 1.5 mm down to 0.09 mm, alongside the tilts.
        let shift = deg / 2.0;
        for _ in 0..8 {
            let (t1, t2) = tangents(n);
            let mut best: Option<(V3, f64, f64)> = None;
            let tilt = |t: V3, sg: f64| {
                normalize([
                    n[0] + sg * step * t[0],
                    n[1] + sg * step * t[1],
                    n[2] + sg * step * t[2],
                ])
            };
            let cands = [
                (tilt(t1, 1.0), delta),
                (tilt(t1, -1.0), delta),
                (tilt(t2, 1.0), delta),
                (tilt(t2, -1.0), delta),
                (n, delta + shift),
                (n, delta - shift),
            ];
            for (cand, dl) in cands {
                let bound = best.map_or(rms, |b| b.2);
                let s = score_plane(
                    points,
                    refs,
                    cand,
                    box_mid(points, cand) + dl,
                    q,
                    false,
                    bound,
                )
                .rms;
                if s < bound {
                    best = Some((cand, dl, s));
                }
            }
            match best {
                Some((c, dl, s)) => {
                    n = c;
                    delta = dl;
                    rms = s;
                }
                None => break,
            }
        }
    }
    (n, delta, rms)
}

/// Right-handed frame with row `axis` = `n`, the other rows taken from `frame` and
/// orthogonalised.
fn frame_around(frame: &[V3; 3], axis: usize, n: V3) -> [V3; 3] {
    let b = (axis + 1) % 3;
    let c = (axis + 2) % 3;
    let fb = frame[b];
    let k = dot(fb, n);
    let mut rb = normalize([fb[0] - k * n[0], fb[1] - k * n[1], fb[2] - k * n[2]]);
    if dot(rb, rb) < 0.5 {
        rb = tangents(n).0;
    }
    let mut rows = [[0.0; 3]; 3];
    rows[axis] = n;
    rows[b] = rb;
    rows[c] = cross(n, rb);
    rows
}

/// Fits the best mirror plane to model vertices (mm); see the module doc for the method.
/// Brute-force nearest-vertex search: `O(queries x N)` per plane tried. With a scratch buffer,
/// [`fit_mirror_symmetry_with_scratch`] gives the same result much faster.
pub fn fit_mirror_symmetry(
    points: &[[f32; 3]],
    params: &MirrorFitParams,
) -> Result<MirrorFit, SymmetryError> {
    check_input(points, params)?;
    let refs = Refs {
        pts: points,
        sorted_x: false,
    };
    fit_impl(points, &refs, params)
}

/// [`fit_mirror_symmetry`] with a caller-provided scratch of at least `points.len()` points,
/// which receives a copy of the points sorted by x to speed up the nearest-vertex search. The
/// result is identical (bit for bit) to [`fit_mirror_symmetry`]'s.
pub fn fit_mirror_symmetry_with_scratch(
    points: &[[f32; 3]],
    params: &MirrorFitParams,
    scratch: &mut [[f32; 3]],
) -> Result<MirrorFit, SymmetryError> {
    check_input(points, params)?;
    if scratch.len() < points.len() {
        return Err(SymmetryError::ScratchTooSmall {
            len: scratch.len(),
            needed: points.len(),
        });
    }
    let sorted = &mut scratch[..points.len()];
    sorted.copy_from_slice(points);
    sorted.sort_unstable_by(|a, b| a[0].total_cmp(&b[0]));
    let refs = Refs {
        pts: sorted,
        sorted_x: true,
    };
    fit_impl(points, &refs, params)
}

fn check_input(points: &[[f32; 3]], params: &MirrorFitParams) -> Result<(), SymmetryError> {
    if points.len() < 4 {
        return Err(SymmetryError::TooFewPoints { n: points.len() });
    }
    if params.final_queries == 0 || params.search_queries == 0 {
        return Err(SymmetryError::InvalidParams);
    }
    if points.iter().flatten().any(|v| !v.is_finite()) {
        return Err(SymmetryError::NonFinite);
    }
    Ok(())
}

fn fit_impl(
    points: &[[f32; 3]],
    refs: &Refs<'_>,
    params: &MirrorFitParams,
) -> Result<MirrorFit, SymmetryError> {
    let identity: [V3; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let frames = [identity, principal_frame(points)];
    let q = params.search_queries;
    // (frame index, axis, normal, search rms) of the best plane per frame.
    // (frame index, axis, normal, offset from the box mid, search rms) of the best plane per frame.
    let mut best: [(usize, usize, V3, f64, f64); 2] = [(0, 0, identity[0], 0.0, f64::INFINITY); 2];
    for (fi, frame) in frames.iter().enumerate() {
        for (axis, &n) in frame.iter().enumerate() {
            let s = score_plane(points, refs, n, box_mid(points, n), q, false, best[fi].4).rms;
            if s < best[fi].4 {
                best[fi] = (fi, axis, n, 0.0, s);
            }
        }
        if params.refine {
            let (n, delta, s) = refine_plane(points, refs, best[fi].2, best[fi].4, q);
            best[fi].2 = n;
            best[fi].3 = delta;
            best[fi].4 = s;
        }
    }
    let win = if best[0].4 <= best[1].4 * 1.10 {
        best[0]
    } else {
        best[1]
    };
    let (fi, axis, n, delta, _) = win;
    let rows = frame_around(&frames[fi], axis, n);
    let mid = box_mid(points, rows[axis]);
    let plane = mid + delta;
    let s = score_plane(
        points,
        refs,
        rows[axis],
        plane,
        params.final_queries,
        true,
        f64::INFINITY,
    );
    Ok(MirrorFit {
        r_sym: rows.map(|r| r.map(|v| v as f32)),
        axis,
        plane_mm: plane as f32,
        box_mid_mm: mid as f32,
        rms_mm: s.rms as f32,
        p95_mm: s.p95 as f32,
        max_mm: s.max as f32,
        from_principal_axes: fi == 1,
    })
}

#[cfg(test)]
// Tests may panic on setup failures: that is how a test fails.
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;
    use std::vec::Vec;

    /// Rotation about a unit axis by an angle (radians), rows = rotated frame.
    fn axis_angle(axis: V3, a: f64) -> [V3; 3] {
        let [x, y, z] = normalize(axis);
        let (s, c) = (libm::sin(a), libm::cos(a));
        let t = 1.0 - c;
        [
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
        ]
    }

    /// Points on an egg-shaped surface (about 60, 35, 20 mm) on a lattice symmetric in x,
    /// optionally with a bump on the +x side, rotated by `rot` and shifted.
    fn ellipsoid(rot: &[V3; 3], bump: bool) -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        let (nu, nv) = (40, 24);
        for i in 0..nu {
            // Longitude symmetric about the y-z plane (x -> -x maps i to nu - 1 - i).
            let u = (i as f64 + 0.5) / nu as f64 * 2.0 * core::f64::consts::PI;
            for j in 0..nv {
                let v = (j as f64 + 0.5) / nv as f64 * core::f64::consts::PI;
                // Egg-shaped in y and z (no mirror there), mirror-symmetric in x only.
                let (cu, cv) = (libm::cos(u), libm::cos(v));
                let mut p = [
                    60.0 * libm::sin(v) * libm::sin(u),
                    35.0 * libm::sin(v) * cu * (1.0 + 0.3 * cu),
                    20.0 * cv + 6.0 * cv * cv,
                ];
                if bump {
                    let d = (p[0] - 45.0) * (p[0] - 45.0) + p[1] * p[1];
                    if d < 400.0 && p[2] > 0.0 {
                        p[2] += 12.0 * (1.0 - d / 400.0);
                    }
                }
                // x_model = R^T p + t, so that R maps the model back into the symmetric frame.
                let x = [0, 1, 2].map(|k| rot[0][k] * p[0] + rot[1][k] * p[1] + rot[2][k] * p[2]);
                pts.push([
                    (x[0] + 5.0) as f32,
                    (x[1] - 7.0) as f32,
                    (x[2] + 3.0) as f32,
                ]);
            }
        }
        pts
    }

    #[test]
    fn finds_a_rotated_mirror_plane() {
        let rot = axis_angle([0.3, -0.5, 0.8], 0.7);
        let pts = ellipsoid(&rot, false);
        let fit = fit_mirror_symmetry(&pts, &MirrorFitParams::default()).expect("fit");
        // The mirror normal is the rotated x axis (row 0 of rot), up to sign.
        let n = to_v3(&fit.r_sym[fit.axis]);
        let c = libm::fabs(dot(normalize(n), rot[0]));
        assert!(c > 0.9999, "normal {n:?} vs {:?} (cos {c})", rot[0]);
        assert!(fit.rms_mm < 0.05, "{fit:?}");
        assert!(is_mirror_symmetric(&fit, 1.0));
        assert!(fit.from_principal_axes);
        // The frame is a proper rotation.
        let r = fit.r_sym.map(|row| to_v3(&row));
        assert!((dot(cross(r[0], r[1]), r[2]) - 1.0).abs() < 1e-5);
        for i in 0..3 {
            for j in 0..3 {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((dot(r[i], r[j]) - want).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn sorted_search_gives_the_same_bits() {
        let rot = axis_angle([0.3, -0.5, 0.8], 0.7);
        for bump in [false, true] {
            let pts = ellipsoid(&rot, bump);
            let p = MirrorFitParams::default();
            let mut scratch = std::vec![[0f32; 3]; pts.len()];
            let a = fit_mirror_symmetry(&pts, &p).expect("fit");
            let b = fit_mirror_symmetry_with_scratch(&pts, &p, &mut scratch).expect("fit");
            assert_eq!(a, b);
            assert_eq!(
                fit_mirror_symmetry_with_scratch(&pts, &p, &mut scratch[..3]).err(),
                Some(SymmetryError::ScratchTooSmall {
                    len: 3,
                    needed: pts.len()
                })
            );
        }
    }

    #[test]
    fn identity_frame_wins_when_aligned() {
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let fit =
            fit_mirror_symmetry(&ellipsoid(&id, false), &MirrorFitParams::default()).expect("fit");
        assert!(!fit.from_principal_axes);
        assert_eq!(fit.axis, 0);
        assert!((fit.plane_mm - 5.0).abs() < 1e-3, "{fit:?}");
        assert!(fit.rms_mm < 1e-3);
    }

    #[test]
    fn a_bump_breaks_the_symmetry() {
        let rot = axis_angle([0.3, -0.5, 0.8], 0.7);
        let fit =
            fit_mirror_symmetry(&ellipsoid(&rot, true), &MirrorFitParams::default()).expect("fit");
        // The y and z planes are no symmetry of the ellipsoid with a bump either: every plane
        // leaves mm-level residuals.
        assert!(!is_mirror_symmetric(&fit, 1.0), "{fit:?}");
        assert!(fit.max_mm > 3.0);
    }

    #[test]
    fn jacobi_diagonalises() {
        let m = [[4.0, 1.0, 0.5], [1.0, 3.0, -0.2], [0.5, -0.2, 1.0]];
        let (vals, vecs) = jacobi_eigen_symmetric(m);
        for i in 0..3 {
            let v = vecs[i];
            let mv = [0, 1, 2].map(|r| dot(m[r], v));
            for k in 0..3 {
                assert!((mv[k] - vals[i] * v[k]).abs() < 1e-12);
            }
        }
        assert!((vals.iter().sum::<f64>() - 8.0).abs() < 1e-12);
    }

    #[test]
    fn bad_input() {
        let p = MirrorFitParams::default();
        assert_eq!(
            fit_mirror_symmetry(&[[0.0; 3]; 3], &p).err(),
            Some(SymmetryError::TooFewPoints { n: 3 })
        );
        let mut pts = [[1.0f32, 2.0, 3.0]; 5];
        pts[2][1] = f32::INFINITY;
        assert_eq!(
            fit_mirror_symmetry(&pts, &p).err(),
            Some(SymmetryError::NonFinite)
        );
        let z = MirrorFitParams {
            search_queries: 0,
            ..p
        };
        assert_eq!(
            fit_mirror_symmetry(&[[0.0; 3]; 5], &z).err(),
            Some(SymmetryError::InvalidParams)
        );
        // Degenerate but valid: all points equal -> a perfect (trivial) fit, no panic.
        let f = fit_mirror_symmetry(&[[1.0; 3]; 5], &p).expect("fit");
        assert_eq!(f.rms_mm, 0.0);
    }
}
