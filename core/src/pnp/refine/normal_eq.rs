//! The normal-equations pass of the LM (JᵀWJ, JᵀWr and the robust cost), two points at a time.
//!
//! Every sum is kept per lane (lane 0 takes the points 0, 2, 4, ..., lane 1 the points 1, 3, 5,
//! ...) and the two lanes are added at the end: a fixed order of operations that maps onto one
//! 128-bit register per quantity. On x86_64 the pass runs on SSE2 (part of every x86_64 target),
//! elsewhere on plain f64 pairs; both do the same IEEE operations in the same order per lane (no
//! fused multiply-add), so the bits are the same on every machine (tested below). A point behind
//! the camera or at or beyond the cutoff has its inputs masked to zero, never multiplied by
//! zero, so no inf or NaN of its reaches a sum. This pass was 35-55% of a RANSAC call; on SSE2
//! it takes ~15 ns per point instead of ~25 (`cargo run --release -p sccn-benches --example
//! lm_min`). The scoring passes' residual loop (`for_each_residual`) lives here too.

use super::{CostSum, Evaluation, Loss, MIN_DEPTH_MM};
use crate::pnp::{CameraIntrinsics, Pose};

/// Per-lane sums: 0..6 rotation block r00 r01 r02 r11 r12 r22; 6..15 rotation x translation
/// rt[m][j] at 6 + 3m + j; 15..20 translation t00 t02 t11 t12 t22 (t01 is structurally 0); 20..26
/// the gradient.
type LaneSums = [[f64; 2]; 26];

/// The normal equations and the robust cost of `pose` over the points (see the module docs).
pub(super) fn normal_equations(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    loss: &Loss,
) -> Evaluation {
    let mut acc = CostSum::new(loss);
    let (s, used) = lane_sums(model, image, k, pose, loss, &mut acc);
    let v: [f64; 26] = core::array::from_fn(|j| s[j][0] + s[j][1]);
    let rt = |m: usize, j: usize| v[6 + 3 * m + j];
    let h = [
        [v[0], v[1], v[2], rt(0, 0), rt(0, 1), rt(0, 2)],
        [v[1], v[3], v[4], rt(1, 0), rt(1, 1), rt(1, 2)],
        [v[2], v[4], v[5], rt(2, 0), rt(2, 1), rt(2, 2)],
        [rt(0, 0), rt(1, 0), rt(2, 0), v[15], 0.0, v[16]],
        [rt(0, 1), rt(1, 1), rt(2, 1), 0.0, v[17], v[18]],
        [rt(0, 2), rt(1, 2), rt(2, 2), v[16], v[18], v[19]],
    ];
    Evaluation {
        h,
        g: [v[20], v[21], v[22], v[23], v[24], v[25]],
        used,
        cost: acc.total(loss),
        inliers: acc.inliers,
    }
}

#[cfg(target_arch = "x86_64")]
fn lane_sums(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    loss: &Loss,
    acc: &mut CostSum,
) -> (LaneSums, usize) {
    // SAFETY: SSE2 is part of the x86_64 baseline, so every x86_64 CPU that runs this code has
    // it; the function is `unsafe` to call only because it is a `target_feature` function.
    #[allow(unsafe_code)]
    unsafe {
        sse2::lane_sums(model, image, k, pose, loss, acc)
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn lane_sums(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    loss: &Loss,
    acc: &mut CostSum,
) -> (LaneSums, usize) {
    portable_lane_sums(model, image, k, pose, loss, acc)
}

/// Adds the cost terms of one point pair in point order and tells which lanes take part in the
/// normal equations (in front of the camera, under the cutoff, and a real point: the odd point
/// out pairs with a copy of itself in lane 1, which is masked off and not counted).
#[inline(always)]
fn lane_mask(z: [f64; 2], e: [f64; 2], real1: bool, loss: &Loss, acc: &mut CostSum) -> [bool; 2] {
    let mut take = [false; 2];
    for l in 0..2 {
        if l == 1 && !real1 {
            break;
        }
        let front = z[l] > MIN_DEPTH_MM;
        let el = if front { e[l] } else { f64::INFINITY };
        acc.add(el);
        take[l] = front && el < loss.cutoff2;
    }
    take
}

/// The plain-f64 pass: per lane the operations of the SSE2 pass, in the same order.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
fn portable_lane_sums(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    loss: &Loss,
    acc: &mut CostSum,
) -> (LaneSums, usize) {
    let r = &pose.rotation;
    let t = &pose.translation_mm;
    let ic2 = loss.cauchy_c2.map(|c2| 1.0 / c2);
    let mut s: LaneSums = [[0.0; 2]; 26];
    let mut used = 0usize;
    let n = model.len().min(image.len());
    let mut i = 0;
    while i < n {
        let real1 = i + 1 < n;
        let pts = [i, if real1 { i + 1 } else { i }];
        let mut q = [[0.0f64; 3]; 2];
        let (mut x, mut y, mut z) = ([0.0f64; 2], [0.0f64; 2], [0.0f64; 2]);
        let (mut iz, mut ru, mut rv, mut e) = ([0.0f64; 2], [0.0f64; 2], [0.0f64; 2], [0.0f64; 2]);
        for l in 0..2 {
            let (p, u) = (&model[pts[l]], &image[pts[l]]);
            q[l] = [
                r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2],
                r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2],
                r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2],
            ];
            x[l] = q[l][0] + t[0];
            y[l] = q[l][1] + t[1];
            z[l] = q[l][2] + t[2];
            iz[l] = 1.0 / z[l];
            ru[l] = k.fx * x[l] * iz[l] + k.cx - u[0];
            rv[l] = k.fy * y[l] * iz[l] + k.cy - u[1];
            e[l] = ru[l] * ru[l] + rv[l] * rv[l];
        }
        let take = lane_mask(z, e, real1, loss, acc);
        for l in 0..2 {
            used += take[l] as usize;
            let q = q[l];
            let w = match ic2 {
                None => 1.0,
                Some(ic2) => 1.0 / (1.0 + e[l] * ic2),
            };
            let (w, iz, ru, rv, x, y) = if take[l] {
                (w, iz[l], ru[l], rv[l], x[l], y[l])
            } else {
                (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            };
            let a = k.fx * iz;
            let b = k.fy * iz;
            let c = -a * (x * iz);
            let d = -b * (y * iz);
            let wu = [q[1] * c, q[2] * a - q[0] * c, -q[1] * a];
            let wv = [q[1] * d - q[2] * b, -q[0] * d, q[0] * b];
            let (wru, wrv) = (w * ru, w * rv);
            let (wa, wb, wc, wd) = (w * a, w * b, w * c, w * d);
            let wwu = [w * wu[0], w * wu[1], w * wu[2]];
            let wwv = [w * wv[0], w * wv[1], w * wv[2]];
            s[0][l] += wwu[0] * wu[0] + wwv[0] * wv[0];
            s[1][l] += wwu[0] * wu[1] + wwv[0] * wv[1];
            s[2][l] += wwu[0] * wu[2] + wwv[0] * wv[2];
            s[3][l] += wwu[1] * wu[1] + wwv[1] * wv[1];
            s[4][l] += wwu[1] * wu[2] + wwv[1] * wv[2];
            s[5][l] += wwu[2] * wu[2] + wwv[2] * wv[2];
            for m in 0..3 {
                s[6 + 3 * m][l] += wwu[m] * a;
                s[7 + 3 * m][l] += wwv[m] * b;
                s[8 + 3 * m][l] += wwu[m] * c + wwv[m] * d;
            }
            s[15][l] += wa * a;
            s[16][l] += wa * c;
            s[17][l] += wb * b;
            s[18][l] += wb * d;
            s[19][l] += wc * c + wd * d;
            for m in 0..3 {
                s[20 + m][l] += wu[m] * wru + wv[m] * wrv;
            }
            s[23][l] += a * wru;
            s[24][l] += b * wrv;
            s[25][l] += c * wru + d * wrv;
        }
        i += 2;
    }
    (s, used)
}

#[cfg(target_arch = "x86_64")]
pub(super) mod sse2 {
    use super::super::MIN_DEPTH_MM;
    use super::{CostSum, LaneSums, Loss, lane_mask};
    use crate::pnp::{CameraIntrinsics, Pose};
    use core::arch::x86_64::{
        __m128d, _mm_add_pd, _mm_and_pd, _mm_castsi128_pd, _mm_cvtsd_f64, _mm_div_pd, _mm_mul_pd,
        _mm_set_epi64x, _mm_set_pd, _mm_set1_pd, _mm_setzero_pd, _mm_sub_pd, _mm_unpackhi_pd,
        _mm_xor_pd,
    };

    /// `super::super::for_each_residual` two points at a time: per lane the operations of
    /// `scoring_residual_sq` (1/z is computed for a point behind the camera too, and replaced by
    /// infinity), and `f` is called in point order.
    #[target_feature(enable = "sse2")]
    pub(in crate::pnp::refine) fn for_each_residual<F: FnMut(usize, f64) -> bool>(
        model: &[[f64; 3]],
        image: &[[f64; 2]],
        k: &CameraIntrinsics,
        pose: &Pose,
        mut f: F,
    ) {
        let r = &pose.rotation;
        let t = &pose.translation_mm;
        let rr: [[__m128d; 3]; 3] = [
            [
                _mm_set1_pd(r[0][0]),
                _mm_set1_pd(r[0][1]),
                _mm_set1_pd(r[0][2]),
            ],
            [
                _mm_set1_pd(r[1][0]),
                _mm_set1_pd(r[1][1]),
                _mm_set1_pd(r[1][2]),
            ],
            [
                _mm_set1_pd(r[2][0]),
                _mm_set1_pd(r[2][1]),
                _mm_set1_pd(r[2][2]),
            ],
        ];
        let (t0, t1, t2) = (_mm_set1_pd(t[0]), _mm_set1_pd(t[1]), _mm_set1_pd(t[2]));
        let (fx, fy) = (_mm_set1_pd(k.fx), _mm_set1_pd(k.fy));
        let (cx, cy) = (_mm_set1_pd(k.cx), _mm_set1_pd(k.cy));
        let one = _mm_set1_pd(1.0);
        let n = model.len().min(image.len());
        let mut i = 0;
        while i + 1 < n {
            let (p0, p1) = (&model[i], &model[i + 1]);
            let (u0, u1) = (&image[i], &image[i + 1]);
            let px = _mm_set_pd(p1[0], p0[0]);
            let py = _mm_set_pd(p1[1], p0[1]);
            let pz = _mm_set_pd(p1[2], p0[2]);
            // x = r00 p0 + r01 p1 + r02 p2 + t0, left to right as in the scalar code
            let row = |m: usize, tm: __m128d| {
                _mm_add_pd(
                    _mm_add_pd(
                        _mm_add_pd(_mm_mul_pd(rr[m][0], px), _mm_mul_pd(rr[m][1], py)),
                        _mm_mul_pd(rr[m][2], pz),
                    ),
                    tm,
                )
            };
            let x = row(0, t0);
            let y = row(1, t1);
            let z = row(2, t2);
            let iz = _mm_div_pd(one, z);
            let du = _mm_sub_pd(
                _mm_add_pd(_mm_mul_pd(_mm_mul_pd(fx, x), iz), cx),
                _mm_set_pd(u1[0], u0[0]),
            );
            let dv = _mm_sub_pd(
                _mm_add_pd(_mm_mul_pd(_mm_mul_pd(fy, y), iz), cy),
                _mm_set_pd(u1[1], u0[1]),
            );
            let e = lanes(_mm_add_pd(_mm_mul_pd(du, du), _mm_mul_pd(dv, dv)));
            let z = lanes(z);
            for l in 0..2 {
                let el = if z[l] > MIN_DEPTH_MM {
                    e[l]
                } else {
                    f64::INFINITY
                };
                if !f(i + l, el) {
                    return;
                }
            }
            i += 2;
        }
        if i < n {
            f(
                i,
                super::super::scoring_residual_sq(pose, k, &model[i], &image[i]),
            );
        }
    }

    #[inline]
    #[target_feature(enable = "sse2")]
    fn lanes(v: __m128d) -> [f64; 2] {
        [_mm_cvtsd_f64(v), _mm_cvtsd_f64(_mm_unpackhi_pd(v, v))]
    }

    /// [`super::portable_lane_sums`] on SSE2 registers, lane for lane the same operations.
    #[target_feature(enable = "sse2")]
    pub(super) fn lane_sums(
        model: &[[f64; 3]],
        image: &[[f64; 2]],
        k: &CameraIntrinsics,
        pose: &Pose,
        loss: &Loss,
        acc: &mut CostSum,
    ) -> (LaneSums, usize) {
        let r = &pose.rotation;
        let t = &pose.translation_mm;
        let rr: [[__m128d; 3]; 3] = [
            [
                _mm_set1_pd(r[0][0]),
                _mm_set1_pd(r[0][1]),
                _mm_set1_pd(r[0][2]),
            ],
            [
                _mm_set1_pd(r[1][0]),
                _mm_set1_pd(r[1][1]),
                _mm_set1_pd(r[1][2]),
            ],
            [
                _mm_set1_pd(r[2][0]),
                _mm_set1_pd(r[2][1]),
                _mm_set1_pd(r[2][2]),
            ],
        ];
        let (t0, t1, t2) = (_mm_set1_pd(t[0]), _mm_set1_pd(t[1]), _mm_set1_pd(t[2]));
        let (fx, fy) = (_mm_set1_pd(k.fx), _mm_set1_pd(k.fy));
        let (cx, cy) = (_mm_set1_pd(k.cx), _mm_set1_pd(k.cy));
        let one = _mm_set1_pd(1.0);
        let sign = _mm_set1_pd(-0.0);
        let ic2 = loss.cauchy_c2.map(|c2| _mm_set1_pd(1.0 / c2));
        let mut s = [_mm_setzero_pd(); 26];
        let mut used = 0usize;
        let n = model.len().min(image.len());
        let mut i = 0;
        while i < n {
            let real1 = i + 1 < n;
            let j = if real1 { i + 1 } else { i };
            let (p0, p1) = (&model[i], &model[j]);
            let (u0, u1) = (&image[i], &image[j]);
            // _mm_set_pd(hi, lo): lane 0 is point i
            let px = _mm_set_pd(p1[0], p0[0]);
            let py = _mm_set_pd(p1[1], p0[1]);
            let pz = _mm_set_pd(p1[2], p0[2]);
            let ux = _mm_set_pd(u1[0], u0[0]);
            let uy = _mm_set_pd(u1[1], u0[1]);
            let mut q = [_mm_setzero_pd(); 3];
            for (row, qr) in q.iter_mut().enumerate() {
                *qr = _mm_add_pd(
                    _mm_add_pd(_mm_mul_pd(rr[row][0], px), _mm_mul_pd(rr[row][1], py)),
                    _mm_mul_pd(rr[row][2], pz),
                );
            }
            let x = _mm_add_pd(q[0], t0);
            let y = _mm_add_pd(q[1], t1);
            let z = _mm_add_pd(q[2], t2);
            let iz = _mm_div_pd(one, z);
            let ru = _mm_sub_pd(_mm_add_pd(_mm_mul_pd(_mm_mul_pd(fx, x), iz), cx), ux);
            let rv = _mm_sub_pd(_mm_add_pd(_mm_mul_pd(_mm_mul_pd(fy, y), iz), cy), uy);
            let e = _mm_add_pd(_mm_mul_pd(ru, ru), _mm_mul_pd(rv, rv));
            let take = lane_mask(lanes(z), lanes(e), real1, loss, acc);
            used += take[0] as usize + take[1] as usize;
            let mask = _mm_castsi128_pd(_mm_set_epi64x(-(take[1] as i64), -(take[0] as i64)));
            let w = match ic2 {
                None => one,
                Some(ic2) => _mm_div_pd(one, _mm_add_pd(one, _mm_mul_pd(e, ic2))),
            };
            let w = _mm_and_pd(w, mask);
            let iz = _mm_and_pd(iz, mask);
            let ru = _mm_and_pd(ru, mask);
            let rv = _mm_and_pd(rv, mask);
            let x = _mm_and_pd(x, mask);
            let y = _mm_and_pd(y, mask);
            let a = _mm_mul_pd(fx, iz);
            let b = _mm_mul_pd(fy, iz);
            let c = _mm_mul_pd(_mm_xor_pd(a, sign), _mm_mul_pd(x, iz));
            let d = _mm_mul_pd(_mm_xor_pd(b, sign), _mm_mul_pd(y, iz));
            let wu = [
                _mm_mul_pd(q[1], c),
                _mm_sub_pd(_mm_mul_pd(q[2], a), _mm_mul_pd(q[0], c)),
                _mm_mul_pd(_mm_xor_pd(q[1], sign), a),
            ];
            let wv = [
                _mm_sub_pd(_mm_mul_pd(q[1], d), _mm_mul_pd(q[2], b)),
                _mm_mul_pd(_mm_xor_pd(q[0], sign), d),
                _mm_mul_pd(q[0], b),
            ];
            let (wru, wrv) = (_mm_mul_pd(w, ru), _mm_mul_pd(w, rv));
            let (wa, wb) = (_mm_mul_pd(w, a), _mm_mul_pd(w, b));
            let (wc, wd) = (_mm_mul_pd(w, c), _mm_mul_pd(w, d));
            let wwu = [
                _mm_mul_pd(w, wu[0]),
                _mm_mul_pd(w, wu[1]),
                _mm_mul_pd(w, wu[2]),
            ];
            let wwv = [
                _mm_mul_pd(w, wv[0]),
                _mm_mul_pd(w, wv[1]),
                _mm_mul_pd(w, wv[2]),
            ];
            let two = |a1: __m128d, b1: __m128d, a2: __m128d, b2: __m128d| {
                _mm_add_pd(_mm_mul_pd(a1, b1), _mm_mul_pd(a2, b2))
            };
            s[0] = _mm_add_pd(s[0], two(wwu[0], wu[0], wwv[0], wv[0]));
            s[1] = _mm_add_pd(s[1], two(wwu[0], wu[1], wwv[0], wv[1]));
            s[2] = _mm_add_pd(s[2], two(wwu[0], wu[2], wwv[0], wv[2]));
            s[3] = _mm_add_pd(s[3], two(wwu[1], wu[1], wwv[1], wv[1]));
            s[4] = _mm_add_pd(s[4], two(wwu[1], wu[2], wwv[1], wv[2]));
            s[5] = _mm_add_pd(s[5], two(wwu[2], wu[2], wwv[2], wv[2]));
            for m in 0..3 {
                s[6 + 3 * m] = _mm_add_pd(s[6 + 3 * m], _mm_mul_pd(wwu[m], a));
                s[7 + 3 * m] = _mm_add_pd(s[7 + 3 * m], _mm_mul_pd(wwv[m], b));
                s[8 + 3 * m] = _mm_add_pd(s[8 + 3 * m], two(wwu[m], c, wwv[m], d));
            }
            s[15] = _mm_add_pd(s[15], _mm_mul_pd(wa, a));
            s[16] = _mm_add_pd(s[16], _mm_mul_pd(wa, c));
            s[17] = _mm_add_pd(s[17], _mm_mul_pd(wb, b));
            s[18] = _mm_add_pd(s[18], _mm_mul_pd(wb, d));
            s[19] = _mm_add_pd(s[19], two(wc, c, wd, d));
            for m in 0..3 {
                s[20 + m] = _mm_add_pd(s[20 + m], two(wu[m], wru, wv[m], wrv));
            }
            s[23] = _mm_add_pd(s[23], _mm_mul_pd(a, wru));
            s[24] = _mm_add_pd(s[24], _mm_mul_pd(b, wrv));
            s[25] = _mm_add_pd(s[25], two(c, wru, d, wrv));
            i += 2;
        }
        let mut out: LaneSums = [[0.0; 2]; 26];
        for (o, v) in out.iter_mut().zip(s.iter()) {
            *o = lanes(*v);
        }
        (out, used)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Random points around a pose, some behind the camera, some far off (beyond the cutoff).
    fn data(n: usize, seed: u64) -> (std::vec::Vec<[f64; 3]>, std::vec::Vec<[f64; 2]>) {
        let mut rng = crate::pnp::SplitMix64::new(seed);
        let mut u = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        let mut model = std::vec::Vec::new();
        let mut image = std::vec::Vec::new();
        for i in 0..n {
            let mut p = [u() * 200.0, u() * 200.0, u() * 200.0];
            if i % 13 == 5 {
                p[2] = -2000.0; // behind the camera at t_z = 800 mm
            }
            model.push(p);
            let far = if i % 7 == 3 { 40.0 } else { 1.0 };
            image.push([320.0 + u() * 300.0 * far, 240.0 + u() * 200.0 * far]);
        }
        (model, image)
    }

    #[test]
    fn sse2_and_portable_passes_give_the_same_bits() {
        let k = CameraIntrinsics::new(572.4, 573.6, 325.3, 242.0);
        let pose = Pose {
            rotation: crate::pnp::linalg::exp_so3([0.3, -0.2, 0.1]),
            translation_mm: [10.0, -20.0, 800.0],
        };
        for (n, seed) in [
            (0usize, 1u64),
            (1, 2),
            (2, 3),
            (7, 4),
            (64, 5),
            (101, 6),
            (1000, 7),
        ] {
            let (model, image) = data(n, seed);
            for loss in [
                Loss::truncated(9.0),
                Loss {
                    cutoff2: 81.0,
                    cauchy_c2: Some(9.0),
                },
                Loss {
                    cutoff2: 1e12,
                    cauchy_c2: Some(9.0),
                },
            ] {
                let mut acc_a = CostSum::new(&loss);
                let mut acc_b = CostSum::new(&loss);
                let (sa, ua) = lane_sums(&model, &image, &k, &pose, &loss, &mut acc_a);
                let (sb, ub) = portable_lane_sums(&model, &image, &k, &pose, &loss, &mut acc_b);
                assert_eq!(ua, ub, "n {n}");
                for j in 0..26 {
                    for l in 0..2 {
                        assert_eq!(
                            sa[j][l].to_bits(),
                            sb[j][l].to_bits(),
                            "n {n} sum {j} lane {l}"
                        );
                        assert!(sa[j][l].is_finite());
                    }
                }
                assert_eq!(acc_a.total(&loss).to_bits(), acc_b.total(&loss).to_bits());
                assert_eq!(acc_a.inliers, acc_b.inliers);
            }
        }
    }

    #[test]
    fn sse2_and_portable_residual_loops_give_the_same_bits_in_order() {
        let k = CameraIntrinsics::new(572.4, 573.6, 325.3, 242.0);
        let pose = Pose {
            rotation: crate::pnp::linalg::exp_so3([-0.4, 0.2, 0.7]),
            translation_mm: [3.0, 2.0, 700.0],
        };
        for (n, seed) in [(0usize, 11u64), (1, 12), (2, 13), (9, 14), (500, 15)] {
            let (model, image) = data(n, seed);
            let mut a = std::vec::Vec::new();
            let mut b = std::vec::Vec::new();
            super::super::for_each_residual(&model, &image, &k, &pose, |i, e| {
                a.push((i, e.to_bits()));
                true
            });
            super::super::for_each_residual_portable(&model, &image, &k, &pose, |i, e| {
                b.push((i, e.to_bits()));
                true
            });
            assert_eq!(a.len(), n);
            assert_eq!(a, b, "n {n}");
            assert!(a.iter().any(|&(_, e)| f64::from_bits(e) == f64::INFINITY) || n < 13);
            // stopping early stops at the same point
            let mut c = 0;
            super::super::for_each_residual(&model, &image, &k, &pose, |_, _| {
                c += 1;
                c < 4
            });
            assert_eq!(c, n.min(4));
        }
    }

    #[test]
    fn two_lane_normal_equations_match_a_plain_sum() {
        // The lane split changes only the order of the additions: against a one-accumulator sum
        // of the same terms the entries agree to rounding.
        let k = CameraIntrinsics::new(572.4, 573.6, 325.3, 242.0);
        let pose = Pose {
            rotation: crate::pnp::linalg::exp_so3([0.1, 0.2, -0.3]),
            translation_mm: [-5.0, 8.0, 900.0],
        };
        let (model, image) = data(333, 9);
        let loss = Loss {
            cutoff2: 1e12,
            cauchy_c2: Some(9.0),
        };
        let ev = normal_equations(&model, &image, &k, &pose, &loss);
        let mut single = [0.0f64; 26];
        for i in 0..model.len() {
            let mut acc = CostSum::new(&loss);
            let (s, _) =
                portable_lane_sums(&model[i..=i], &image[i..=i], &k, &pose, &loss, &mut acc);
            for j in 0..26 {
                single[j] += s[j][0] + s[j][1];
            }
        }
        let flat = [
            ev.h[0][0], ev.h[0][1], ev.h[0][2], ev.h[1][1], ev.h[1][2], ev.h[2][2],
        ];
        for (j, f) in flat.iter().enumerate() {
            assert!(
                (f - single[j]).abs() <= 1e-9 * single[j].abs().max(1e-300),
                "entry {j}"
            );
        }
        for j in 0..6 {
            assert!((ev.g[j] - single[20 + j]).abs() <= 1e-9 * single[20 + j].abs().max(1e-12));
        }
        assert!(ev.used > 200);
    }
}
