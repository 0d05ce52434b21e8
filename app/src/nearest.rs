//! Nearest-point queries for the ADD-S metric (SPEC 9): a kd-tree over the estimate-transformed
//! model points, so one ADD-S costs O(n log n) instead of the core's O(n²) brute force
//! ([`sccn_core::metrics::adds_mm`]), with the same number bit for bit.
//!
//! Why the numbers are identical: every candidate distance is computed exactly as the brute
//! force computes it (query minus point, squares summed x + y + z, in f64), and a subtree is
//! skipped only when a lower bound of the distance to its points is at least the best distance
//! so far. The bound is the query's per-axis gap to the subtree's bounding box (0 inside it),
//! squared and summed in the same x + y + z order. Float subtraction and squaring are monotone,
//! and so is float addition in each argument, so every point in the box has a computed squared
//! distance at least that bound: skipping it cannot change the minimum. The sum over the
//! ground-truth points runs in the same order.

use sccn_core::metrics::{MetricError, Pose};

/// Ranges of at most this many points are scanned without further splits.
const LEAF_POINTS: usize = 8;

/// A kd-tree over a fixed set of 3D points (mm), stored in place: the median of each range is
/// the node of that range, the points below it on its axis are in the lower half.
#[derive(Debug, Clone)]
pub struct PointIndex {
    /// The points, reordered into the tree layout.
    points: Vec<[f64; 3]>,
    /// Splitting axis of the node at the same index (unused for points in leaf ranges).
    axis: Vec<u8>,
    /// Bounding box (min, max) of the range whose node is at the same index.
    bounds: Vec<([f64; 3], [f64; 3])>,
}

/// The squared distance exactly as the core's brute-force ADD-S computes it.
#[inline]
fn dist_sq(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

impl PointIndex {
    /// Builds the tree over `points` (any order; non-finite values make queries meaningless,
    /// see [`adds_mm`] for the checked use).
    pub fn new(points: Vec<[f64; 3]>) -> Self {
        let n = points.len();
        let mut index = Self {
            points,
            axis: vec![0; n],
            bounds: vec![([0.0; 3], [0.0; 3]); n],
        };
        index.build(0, n);
        index
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the index holds no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    fn build(&mut self, lo: usize, hi: usize) {
        if hi - lo <= LEAF_POINTS {
            return;
        }
        // Split on the axis of the widest extent of the range.
        let (mut min, mut max) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in &self.points[lo..hi] {
            for k in 0..3 {
                min[k] = min[k].min(p[k]);
                max[k] = max[k].max(p[k]);
            }
        }
        let mut a = 0;
        for k in 1..3 {
            if max[k] - min[k] > max[a] - min[a] {
                a = k;
            }
        }
        let mid = lo + (hi - lo) / 2;
        self.points[lo..hi].select_nth_unstable_by(mid - lo, |p, q| p[a].total_cmp(&q[a]));
        self.axis[mid] = a as u8;
        self.bounds[mid] = (min, max);
        self.build(lo, mid);
        self.build(mid + 1, hi);
    }

    /// The smallest squared distance from `query` to a point of the index (computed as
    /// `(q - p)` squared and summed x + y + z); infinity when the index is empty.
    pub fn nearest_dist_sq(&self, query: [f64; 3]) -> f64 {
        self.nearest_from(query, None).0
    }

    /// [`PointIndex::nearest_dist_sq`] and the position (in the index's order) of a nearest
    /// point, starting from the distance to the point at `hint` (e.g. the previous query's
    /// answer, when queries come in spatial order): a good start prunes more, and the point is
    /// one of the candidates anyway, so the minimum is the same.
    pub fn nearest_from(&self, query: [f64; 3], hint: Option<usize>) -> (f64, usize) {
        let mut best = (f64::INFINITY, 0);
        if let Some(p) = hint.and_then(|i| self.points.get(i).map(|p| (i, p))) {
            best = (dist_sq(query, *p.1), p.0);
        }
        self.search(0, self.points.len(), query, &mut best);
        best
    }

    /// Searches the range `lo..hi`; `best` is (squared distance, position).
    fn search(&self, lo: usize, hi: usize, q: [f64; 3], best: &mut (f64, usize)) {
        if hi - lo <= LEAF_POINTS {
            for (i, p) in self.points[lo..hi].iter().enumerate() {
                let d = dist_sq(q, *p);
                if d < best.0 {
                    *best = (d, lo + i);
                }
            }
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let (min, max) = self.bounds[mid];
        let gap = |k: usize| {
            if q[k] < min[k] {
                min[k] - q[k]
            } else if q[k] > max[k] {
                q[k] - max[k]
            } else {
                0.0
            }
        };
        let (gx, gy, gz) = (gap(0), gap(1), gap(2));
        if gx * gx + gy * gy + gz * gz >= best.0 {
            return;
        }
        let p = self.points[mid];
        let d = dist_sq(q, p);
        if d < best.0 {
            *best = (d, mid);
        }
        let a = usize::from(self.axis[mid]);
        let gap = q[a] - p[a];
        let ((near_lo, near_hi), (far_lo, far_hi)) = if gap < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(near_lo, near_hi, q, best);
        self.search(far_lo, far_hi, q, best);
    }
}

/// ADD-S / ADI (mm) with a kd-tree: the same value as [`sccn_core::metrics::adds_mm`], bit for
/// bit, and the same errors. Where a transformed point is not finite (a pose that overflows),
/// it falls back to the core's brute force, whose comparisons then decide.
pub fn adds_mm(estimate: &Pose, truth: &Pose, points_mm: &[[f64; 3]]) -> Result<f64, MetricError> {
    // The core's checks (empty set, non-finite pose or point) and its errors.
    sccn_core::metrics::add_mm(estimate, truth, points_mm)?;
    let moved: Vec<[f64; 3]> = points_mm.iter().map(|y| estimate.transform(*y)).collect();
    let truths: Vec<[f64; 3]> = points_mm.iter().map(|x| truth.transform(*x)).collect();
    if !moved.iter().chain(&truths).flatten().all(|v| v.is_finite()) {
        return sccn_core::metrics::adds_mm(estimate, truth, points_mm);
    }
    let index = PointIndex::new(moved);
    let mut s = 0.0;
    // Model points of neighbouring indices are mostly near each other: each query starts from
    // the previous one's nearest point.
    let mut hint = None;
    for g in truths {
        let (d, at) = index.nearest_from(g, hint);
        hint = Some(at);
        s += d.sqrt();
    }
    Ok(s / points_mm.len() as f64)
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn brute(points: &[[f64; 3]], q: [f64; 3]) -> f64 {
        let mut best = f64::INFINITY;
        for p in points {
            let d = dist_sq(q, *p);
            if d < best {
                best = d;
            }
        }
        best
    }

    fn rotation(rng: &mut Lcg) -> [[f64; 3]; 3] {
        // A random unit quaternion's matrix.
        let q: [f64; 4] = [0; 4].map(|_| rng.next() * 2.0 - 1.0);
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let [w, x, y, z] = q.map(|v| v / n);
        [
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
        ]
    }

    #[test]
    fn nearest_distances_equal_brute_force_on_random_clouds() {
        let mut rng = Lcg(7);
        for (n, spread) in [(1, 10.0), (5, 10.0), (9, 1.0), (100, 50.0), (3000, 100.0)] {
            // Clouds with duplicates and points on common planes (ties on the split axes).
            let mut pts: Vec<[f64; 3]> = (0..n)
                .map(|_| [0; 3].map(|_| (rng.next() - 0.5) * spread))
                .collect();
            for i in (0..n).step_by(7) {
                let dup = pts[i];
                pts.push(dup);
                pts.push([dup[0], dup[1], 0.0]);
            }
            let index = PointIndex::new(pts.clone());
            assert_eq!(index.len(), pts.len());
            // Queries inside and around the cloud, and far from it (where the bounds of
            // whole boxes decide).
            for i in 0..600 {
                let reach = if i % 3 == 0 { 20.0 } else { 1.5 };
                let q = [0; 3].map(|_| (rng.next() - 0.5) * spread * reach);
                let (a, b) = (index.nearest_dist_sq(q), brute(&pts, q));
                assert_eq!(a.to_bits(), b.to_bits(), "n {n}: {a} vs {b}");
            }
            // Any start gives the same minimum, and the position it returns is a nearest point.
            for h in [0, pts.len() / 2, pts.len() - 1, pts.len() + 5] {
                let q = [0; 3].map(|_| (rng.next() - 0.5) * spread * 3.0);
                let (d, at) = index.nearest_from(q, Some(h));
                assert_eq!(d.to_bits(), brute(&pts, q).to_bits());
                assert_eq!(dist_sq(q, index.points[at]).to_bits(), d.to_bits());
            }
            // Queries on the points themselves: zero.
            for p in pts.iter().step_by(13) {
                assert_eq!(index.nearest_dist_sq(*p), 0.0);
            }
        }
        assert_eq!(
            PointIndex::new(Vec::new()).nearest_dist_sq([0.0; 3]),
            f64::INFINITY
        );
    }

    #[test]
    fn adds_equals_the_core_brute_force_bit_for_bit() {
        let mut rng = Lcg(11);
        let pts: Vec<[f64; 3]> = (0..1500)
            .map(|_| {
                [
                    rng.next() * 80.0 - 40.0,
                    rng.next() * 50.0,
                    rng.next() * 20.0,
                ]
            })
            .collect();
        for k in 0..20 {
            let truth = Pose {
                rotation: rotation(&mut rng),
                translation_mm: [rng.next() * 100.0, rng.next() * 100.0, 500.0 + k as f64],
            };
            // From near-identical to far-off estimates (up to half a metre).
            let scale = [0.001, 0.1, 10.0, 1000.0][k % 4];
            let estimate = Pose {
                rotation: if k % 4 == 0 {
                    truth.rotation
                } else {
                    rotation(&mut rng)
                },
                translation_mm: truth.translation_mm.map(|t| t + (rng.next() - 0.5) * scale),
            };
            let a = adds_mm(&estimate, &truth, &pts).unwrap();
            let b = sccn_core::metrics::adds_mm(&estimate, &truth, &pts).unwrap();
            assert_eq!(a.to_bits(), b.to_bits(), "pose {k}: {a} vs {b}");
        }
    }

    #[test]
    fn adds_errors_are_the_cores() {
        let p = Pose {
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation_mm: [0.0, 0.0, 100.0],
        };
        assert_eq!(adds_mm(&p, &p, &[]), Err(MetricError::NoPoints));
        assert_eq!(
            adds_mm(&p, &p, &[[f64::NAN, 0.0, 0.0]]),
            Err(MetricError::NonFinite)
        );
        let mut bad = p;
        bad.translation_mm[0] = f64::INFINITY;
        assert_eq!(
            adds_mm(&bad, &p, &[[1.0, 0.0, 0.0]]),
            Err(MetricError::NonFinite)
        );
        // A pose that overflows on the points: the brute force's answer.
        let huge = Pose {
            rotation: [[1e308, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation_mm: [0.0; 3],
        };
        let pts = [[10.0, 0.0, 0.0], [-10.0, 1.0, 0.0]];
        let a = adds_mm(&huge, &p, &pts).unwrap();
        let b = sccn_core::metrics::adds_mm(&huge, &p, &pts).unwrap();
        assert_eq!(a.to_bits(), b.to_bits());
    }

    /// The LM-O meshes (models_eval and the full models), each against the brute force at
    /// poses near and far from the truth.
    #[test]
    fn adds_equals_brute_force_on_lmo_meshes() {
        // the project's shared data beside the checkout (`SCCN_SHARED` overrides), as CI lays it
        let shared = std::env::var_os("SCCN_SHARED")
            .map(std::path::PathBuf::from)
            .unwrap_or_else(|| {
                std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared")
            });
        let dir = shared.join("data/lmo");
        assert!(
            dir.join("models_eval/obj_000001.ply").is_file(),
            "the LM-O meshes are missing under {} (set SCCN_SHARED)",
            dir.display()
        );
        let mut rng = Lcg(3);
        for (sub, id) in [("models_eval", 1), ("models_eval", 10), ("models", 1)] {
            let m = crate::mesh::read_ply_points(&dir.join(sub).join(format!("obj_{id:06}.ply")))
                .unwrap();
            let pts: Vec<[f64; 3]> = m.points.iter().map(|p| p.map(f64::from)).collect();
            for k in 0..3 {
                let truth = Pose {
                    rotation: rotation(&mut rng),
                    translation_mm: [10.0, -20.0, 900.0],
                };
                let estimate = Pose {
                    rotation: if k == 0 {
                        truth.rotation
                    } else {
                        rotation(&mut rng)
                    },
                    translation_mm: [12.0, -20.0 + 150.0 * k as f64, 905.0],
                };
                let a = adds_mm(&estimate, &truth, &pts).unwrap();
                let b = sccn_core::metrics::adds_mm(&estimate, &truth, &pts).unwrap();
                assert_eq!(a.to_bits(), b.to_bits(), "{sub} {id} pose {k}: {a} vs {b}");
                // And every nearest distance of a sample of ground-truth points.
                let index = PointIndex::new(pts.iter().map(|y| estimate.transform(*y)).collect());
                let moved: Vec<[f64; 3]> = pts.iter().map(|y| estimate.transform(*y)).collect();
                for x in pts.iter().step_by(97) {
                    let g = truth.transform(*x);
                    assert_eq!(
                        index.nearest_dist_sq(g).to_bits(),
                        brute(&moved, g).to_bits()
                    );
                }
            }
        }
    }
}
