//! The normal-equations pass of the LM (JᵀWJ, JᵀWr and the robust cost), two points at a time.
//!
//! Every sum is kept per lane (lane 0 takes the points 0, 2, 4, ..., lane 1 the points 1, 3, 5,
//! ...) and the two lanes are added at the end: a fixed order of operations that maps onto one
//! 128-bit register per quantity. On x86_64 the pass runs on SSE2 (part of every x86_64 target),
//! on aarch64 on NEON (likewise), elsewhere on plain f64 pairs; all do the same IEEE operations
//! in the same order per lane (no fused multiply-add), so the bits are the same on every machine
//! (tested below on each, and the committed goldens pass on x86_64 and, under qemu, aarch64). A point behind
//! the camera or at or beyond the cutoff has its inputs masked to zero, never multiplied by
//! zero, so no inf or NaN of its reaches a sum. Why vectorised: this pass is a large share of a
//! RANSAC call (time per point: `cargo run --release -p sccn-benches --example lm_min`;
//! measurements in benches/LOG.md, PnP). The scoring passes ([`crate::pnp::score`]) project
//! their points with this module's per-architecture `frame` and `project`.
//!
//! On x86_64 CPUs with AVX2 (run-time detection, [`crate::pnp::cpu`]) the passes do their
//! per-point work four points wide and add into the same two lane sums in the same order, so
//! they give the SSE2 bits (tested); `pnp-cases --no-avx2` runs the SSE2 passes for comparison
//! (benches/README.md, PnP; the measured gain: benches/LOG.md).
//!
//! Length: the one pass written for every architecture (plain, SSE2, AVX2, NEON) with the
//! macros they share, so that their order of operations is visibly the same; the rest is the
//! tests that compare their bits.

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

#[cfg(target_arch = "aarch64")]
pub(super) use neon as simd;
/// The vector passes of this target: SSE2 on x86_64, NEON on aarch64, both part of their
/// architecture's baseline (every CPU of the target has them).
#[cfg(target_arch = "x86_64")]
pub(super) use sse2 as simd;

#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
fn lane_sums(
    model: &[[f64; 3]],
    image: &[[f64; 2]],
    k: &CameraIntrinsics,
    pose: &Pose,
    loss: &Loss,
    acc: &mut CostSum,
) -> (LaneSums, usize) {
    #[cfg(target_arch = "x86_64")]
    if crate::pnp::cpu::avx2_active() {
        // SAFETY: the CPU has AVX2 (run-time detection).
        #[allow(unsafe_code)]
        return unsafe { avx2::lane_sums(model, image, k, pose, loss, acc) };
    }
    // SAFETY: the target feature of `simd` is in the target's baseline (see there); the call is
    // `unsafe` only because the callee is a `target_feature` function.
    #[allow(unsafe_code)]
    unsafe {
        simd::lane_sums(model, image, k, pose, loss, acc)
    }
}

#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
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
#[cfg_attr(any(target_arch = "x86_64", target_arch = "aarch64"), allow(dead_code))]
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

/// The pose and intrinsics splat into every lane of the module's vector type `V` (with its
/// `splat`): the `Frame` and `frame` of the vector passes, `$feature` the module's target feature.
macro_rules! pose_frame {
    ($feature:literal) => {
        /// The pose and intrinsics, splat into every lane.
        pub(in crate::pnp) struct Frame {
            rr: [[V; 3]; 3],
            tt: [V; 3],
            fx: V,
            fy: V,
            cx: V,
            cy: V,
            one: V,
        }

        #[inline]
        #[target_feature(enable = $feature)]
        pub(in crate::pnp) fn frame(pose: &Pose, k: &CameraIntrinsics) -> Frame {
            let r = &pose.rotation;
            let t = &pose.translation_mm;
            Frame {
                rr: [
                    [splat(r[0][0]), splat(r[0][1]), splat(r[0][2])],
                    [splat(r[1][0]), splat(r[1][1]), splat(r[1][2])],
                    [splat(r[2][0]), splat(r[2][1]), splat(r[2][2])],
                ],
                tt: [splat(t[0]), splat(t[1]), splat(t[2])],
                fx: splat(k.fx),
                fy: splat(k.fy),
                cx: splat(k.cx),
                cy: splat(k.cy),
                one: splat(1.0),
            }
        }
    };
}

/// The normal-equation terms of the points of a [`Projected`] `$pr` seen through the `Frame`
/// `$fr`, handed to `$put(sum index, term)` in the order of [`portable_lane_sums`]: the IRLS
/// weight (`$ic2`: 1 / c² splat, or `None`), the inputs of the lanes not in `$take` masked to
/// zero, the Jacobian rows and the 26 products. Written once for the two-lane passes and the
/// AVX2 one (the module's `V` and its helpers), so that both compute the same operations.
macro_rules! normal_terms {
    ($fr:ident, $pr:ident, $take:ident, $ic2:ident, $put:ident) => {{
        let (q, e, one) = ($pr.q, $pr.e, $fr.one);
        let w = match $ic2 {
            None => one,
            Some(ic2) => div(one, add(one, mul(e, ic2))),
        };
        let w = keep(w, $take);
        let iz = keep($pr.iz, $take);
        let ru = keep($pr.ru, $take);
        let rv = keep($pr.rv, $take);
        let x = keep($pr.x, $take);
        let y = keep($pr.y, $take);
        let a = mul($fr.fx, iz);
        let b = mul($fr.fy, iz);
        let c = mul(neg(a), mul(x, iz));
        let d = mul(neg(b), mul(y, iz));
        let wu = [
            mul(q[1], c),
            sub(mul(q[2], a), mul(q[0], c)),
            mul(neg(q[1]), a),
        ];
        let wv = [
            sub(mul(q[1], d), mul(q[2], b)),
            mul(neg(q[0]), d),
            mul(q[0], b),
        ];
        let (wru, wrv) = (mul(w, ru), mul(w, rv));
        let (wa, wb) = (mul(w, a), mul(w, b));
        let (wc, wd) = (mul(w, c), mul(w, d));
        let wwu = [mul(w, wu[0]), mul(w, wu[1]), mul(w, wu[2])];
        let wwv = [mul(w, wv[0]), mul(w, wv[1]), mul(w, wv[2])];
        let two = |a1: V, b1: V, a2: V, b2: V| add(mul(a1, b1), mul(a2, b2));
        $put(0, two(wwu[0], wu[0], wwv[0], wv[0]));
        $put(1, two(wwu[0], wu[1], wwv[0], wv[1]));
        $put(2, two(wwu[0], wu[2], wwv[0], wv[2]));
        $put(3, two(wwu[1], wu[1], wwv[1], wv[1]));
        $put(4, two(wwu[1], wu[2], wwv[1], wv[2]));
        $put(5, two(wwu[2], wu[2], wwv[2], wv[2]));
        for m in 0..3 {
            $put(6 + 3 * m, mul(wwu[m], a));
            $put(7 + 3 * m, mul(wwv[m], b));
            $put(8 + 3 * m, two(wwu[m], c, wwv[m], d));
        }
        $put(15, mul(wa, a));
        $put(16, mul(wa, c));
        $put(17, mul(wb, b));
        $put(18, mul(wb, d));
        $put(19, two(wc, c, wd, d));
        for m in 0..3 {
            $put(20 + m, two(wu[m], wru, wv[m], wrv));
        }
        $put(23, mul(a, wru));
        $put(24, mul(b, wrv));
        $put(25, two(c, wru, d, wrv));
    }};
}

/// The two passes on a 2 x f64 vector type, written once against the helpers `splat`, `pair`
/// (lane 0, lane 1), `add`, `sub`, `mul`, `div`, `neg`, `keep` (zero the lanes not taken),
/// `lanes` and `zero` that each architecture module defines; `$feature` is the module's
/// target feature. Per lane the operations and their order are those of
/// [`portable_lane_sums`] and `scoring_residual_sq`.
macro_rules! two_lane_passes {
    ($feature:literal) => {
        pose_frame!($feature);

        /// Two points seen through a [`Frame`]: q = R·p, the camera-frame x, y, z, 1/z, the
        /// residuals and r², with the operations of `scoring_residual_sq` per lane (x = q + t is
        /// its r00 p0 + r01 p1 + r02 p2 + t0, left to right).
        pub(in crate::pnp) struct Projected {
            q: [V; 3],
            x: V,
            y: V,
            pub(in crate::pnp) z: V,
            iz: V,
            ru: V,
            rv: V,
            pub(in crate::pnp) e: V,
        }

        #[inline]
        #[target_feature(enable = $feature)]
        pub(in crate::pnp) fn project(
            f: &Frame,
            (p0, p1): (&[f64; 3], &[f64; 3]),
            (u0, u1): (&[f64; 2], &[f64; 2]),
        ) -> Projected {
            let px = pair(p0[0], p1[0]);
            let py = pair(p0[1], p1[1]);
            let pz = pair(p0[2], p1[2]);
            let mut q = [zero(); 3];
            for (m, qm) in q.iter_mut().enumerate() {
                *qm = add(
                    add(mul(f.rr[m][0], px), mul(f.rr[m][1], py)),
                    mul(f.rr[m][2], pz),
                );
            }
            let x = add(q[0], f.tt[0]);
            let y = add(q[1], f.tt[1]);
            let z = add(q[2], f.tt[2]);
            let iz = div(f.one, z);
            let ru = sub(add(mul(mul(f.fx, x), iz), f.cx), pair(u0[0], u1[0]));
            let rv = sub(add(mul(mul(f.fy, y), iz), f.cy), pair(u0[1], u1[1]));
            let e = add(mul(ru, ru), mul(rv, rv));
            Projected {
                q,
                x,
                y,
                z,
                iz,
                ru,
                rv,
                e,
            }
        }

        /// [`super::portable_lane_sums`] on vector registers, lane for lane the same
        /// operations.
        #[target_feature(enable = $feature)]
        pub(super) fn lane_sums(
            model: &[[f64; 3]],
            image: &[[f64; 2]],
            k: &CameraIntrinsics,
            pose: &Pose,
            loss: &Loss,
            acc: &mut CostSum,
        ) -> (LaneSums, usize) {
            let fr = frame(pose, k);
            let ic2 = loss.cauchy_c2.map(|c2| splat(1.0 / c2));
            let mut s = [zero(); 26];
            let mut used = 0usize;
            let n = model.len().min(image.len());
            let mut i = 0;
            while i < n {
                let real1 = i + 1 < n;
                let j = if real1 { i + 1 } else { i };
                let pr = project(&fr, (&model[i], &model[j]), (&image[i], &image[j]));
                let take = lane_mask(lanes(pr.z), lanes(pr.e), real1, loss, acc);
                used += take[0] as usize + take[1] as usize;
                let mut put = |m: usize, t: V| s[m] = add(s[m], t);
                normal_terms!(fr, pr, take, ic2, put);
                i += 2;
            }
            let mut out: LaneSums = [[0.0; 2]; 26];
            for (o, v) in out.iter_mut().zip(s.iter()) {
                *o = lanes(*v);
            }
            (out, used)
        }
    };
}

/// The passes on SSE2 (x86_64 baseline).
#[cfg(target_arch = "x86_64")]
pub(in crate::pnp) mod sse2 {
    use super::{CostSum, LaneSums, Loss, lane_mask};
    use crate::pnp::{CameraIntrinsics, Pose};
    use core::arch::x86_64::{
        __m128d, _mm_add_pd, _mm_and_pd, _mm_castsi128_pd, _mm_cvtsd_f64, _mm_div_pd, _mm_mul_pd,
        _mm_set_epi64x, _mm_set_pd, _mm_set1_pd, _mm_setzero_pd, _mm_sub_pd, _mm_unpackhi_pd,
        _mm_xor_pd,
    };

    type V = __m128d;

    #[inline]
    #[target_feature(enable = "sse2")]
    fn splat(x: f64) -> V {
        _mm_set1_pd(x)
    }
    #[inline]
    #[target_feature(enable = "sse2")]
    fn pair(lane0: f64, lane1: f64) -> V {
        _mm_set_pd(lane1, lane0)
    }
    #[inline]
    #[target_feature(enable = "sse2")]
    fn zero() -> V {
        _mm_setzero_pd()
    }
    #[inline]
    #[target_feature(enable = "sse2")]
    fn add(a: V, b: V) -> V {
        _mm_add_pd(a, b)
    }
    #[inline]
    #[target_feature(enable = "sse2")]
    fn sub(a: V, b: V) -> V {
        _mm_sub_pd(a, b)
    }
    #[inline]
    #[target_feature(enable = "sse2")]
    fn mul(a: V, b: V) -> V {
        _mm_mul_pd(a, b)
    }
    #[inline]
    #[target_feature(enable = "sse2")]
    fn div(a: V, b: V) -> V {
        _mm_div_pd(a, b)
    }
    /// Sign flip (what `-x` does in f64).
    #[inline]
    #[target_feature(enable = "sse2")]
    fn neg(a: V) -> V {
        _mm_xor_pd(a, _mm_set1_pd(-0.0))
    }
    /// The lanes not taken become +0.0.
    #[inline]
    #[target_feature(enable = "sse2")]
    fn keep(a: V, take: [bool; 2]) -> V {
        _mm_and_pd(
            a,
            _mm_castsi128_pd(_mm_set_epi64x(-(take[1] as i64), -(take[0] as i64))),
        )
    }
    #[inline]
    #[target_feature(enable = "sse2")]
    pub(in crate::pnp) fn lanes(v: V) -> [f64; 2] {
        [_mm_cvtsd_f64(v), _mm_cvtsd_f64(_mm_unpackhi_pd(v, v))]
    }

    two_lane_passes!("sse2");
}

/// The passes on AVX2, four points at a time, for x86_64 CPUs that have it (run-time
/// detection: [`crate::pnp::cpu`]). The bits are those of the SSE2 passes: every per-point
/// quantity is computed with the same IEEE operations in the same order (a lane of a 256-bit
/// register is a lane of a 128-bit one; no fused multiply-add), and the 26 sums stay the SSE2
/// pass's two lane sums: the terms of points (i, i + 1) are added into them first, then those
/// of (i + 2, i + 3), as the SSE2 loop does. Only the per-point work runs four wide.
#[cfg(target_arch = "x86_64")]
pub(in crate::pnp) mod avx2 {
    use super::{CostSum, LaneSums, Loss, lane_mask};
    use crate::pnp::{CameraIntrinsics, Pose};
    use core::arch::x86_64::{
        __m128d, __m256d, _mm_add_pd, _mm_cvtsd_f64, _mm_setzero_pd, _mm_unpackhi_pd,
        _mm256_add_pd, _mm256_and_pd, _mm256_castpd256_pd128, _mm256_castsi256_pd, _mm256_div_pd,
        _mm256_extractf128_pd, _mm256_mul_pd, _mm256_set_epi64x, _mm256_set_pd, _mm256_set1_pd,
        _mm256_storeu_pd, _mm256_sub_pd, _mm256_xor_pd,
    };

    type V = __m256d;

    #[inline]
    #[target_feature(enable = "avx2")]
    pub(in crate::pnp) fn splat(x: f64) -> V {
        _mm256_set1_pd(x)
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    fn quad(l: [f64; 4]) -> V {
        _mm256_set_pd(l[3], l[2], l[1], l[0])
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    fn add(a: V, b: V) -> V {
        _mm256_add_pd(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    fn sub(a: V, b: V) -> V {
        _mm256_sub_pd(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    fn mul(a: V, b: V) -> V {
        _mm256_mul_pd(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    fn div(a: V, b: V) -> V {
        _mm256_div_pd(a, b)
    }
    /// Sign flip (what `-x` does in f64).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn neg(a: V) -> V {
        _mm256_xor_pd(a, _mm256_set1_pd(-0.0))
    }
    /// The lanes not taken become +0.0.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn keep(a: V, take: [bool; 4]) -> V {
        let m = |l: usize| -(take[l] as i64);
        _mm256_and_pd(
            a,
            _mm256_castsi256_pd(_mm256_set_epi64x(m(3), m(2), m(1), m(0))),
        )
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(in crate::pnp) fn lanes(v: V) -> [f64; 4] {
        let mut out = [0.0; 4];
        // SAFETY: `out` holds four f64 (an unaligned store).
        #[allow(unsafe_code)]
        unsafe {
            _mm256_storeu_pd(out.as_mut_ptr(), v)
        };
        out
    }
    /// `s + lanes 0, 1 of t`, then, when `upper`, `+ lanes 2, 3 of t` (two SSE2 loop steps).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn add_halves(s: __m128d, t: V, upper: bool) -> __m128d {
        let s = _mm_add_pd(s, _mm256_castpd256_pd128(t));
        if upper {
            _mm_add_pd(s, _mm256_extractf128_pd::<1>(t))
        } else {
            s
        }
    }

    pose_frame!("avx2");

    /// Four points seen through a [`Frame`], as the SSE2 `project` computes two.
    pub(in crate::pnp) struct Projected {
        q: [V; 3],
        x: V,
        y: V,
        pub(in crate::pnp) z: V,
        iz: V,
        ru: V,
        rv: V,
        pub(in crate::pnp) e: V,
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    pub(in crate::pnp) fn project(f: &Frame, p: [&[f64; 3]; 4], u: [&[f64; 2]; 4]) -> Projected {
        let px = quad([p[0][0], p[1][0], p[2][0], p[3][0]]);
        let py = quad([p[0][1], p[1][1], p[2][1], p[3][1]]);
        let pz = quad([p[0][2], p[1][2], p[2][2], p[3][2]]);
        let mut q = [splat(0.0); 3];
        for (m, qm) in q.iter_mut().enumerate() {
            *qm = add(
                add(mul(f.rr[m][0], px), mul(f.rr[m][1], py)),
                mul(f.rr[m][2], pz),
            );
        }
        let x = add(q[0], f.tt[0]);
        let y = add(q[1], f.tt[1]);
        let z = add(q[2], f.tt[2]);
        let iz = div(f.one, z);
        let uu = quad([u[0][0], u[1][0], u[2][0], u[3][0]]);
        let vv = quad([u[0][1], u[1][1], u[2][1], u[3][1]]);
        let ru = sub(add(mul(mul(f.fx, x), iz), f.cx), uu);
        let rv = sub(add(mul(mul(f.fy, y), iz), f.cy), vv);
        let e = add(mul(ru, ru), mul(rv, rv));
        Projected {
            q,
            x,
            y,
            z,
            iz,
            ru,
            rv,
            e,
        }
    }

    /// One step of the SSE2 `lane_sums` loop on two point pairs, (i0, i1) and, when `pair2`,
    /// (i2, i3); `real1` / `real3` tell whether i1 / i3 are real points or copies (masked off).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn step(
        fr: &Frame,
        model: &[[f64; 3]],
        image: &[[f64; 2]],
        pts: [usize; 4],
        (real1, pair2, real3): (bool, bool, bool),
        loss: &Loss,
        ic2: Option<V>,
        acc: &mut CostSum,
        s: &mut [__m128d; 26],
        used: &mut usize,
    ) {
        // SAFETY (for the whole body): only called from `lane_sums`, an AVX2 function. (A
        // `target_feature` function of its own instead was not inlined there: 4.8% more
        // instructions on the reference cases at N = 200 / 1000, cachegrind.)
        #[allow(unsafe_code)]
        unsafe {
            let pr = project(
                fr,
                [
                    &model[pts[0]],
                    &model[pts[1]],
                    &model[pts[2]],
                    &model[pts[3]],
                ],
                [
                    &image[pts[0]],
                    &image[pts[1]],
                    &image[pts[2]],
                    &image[pts[3]],
                ],
            );
            let (zl, el) = (lanes(pr.z), lanes(pr.e));
            let t01 = lane_mask([zl[0], zl[1]], [el[0], el[1]], real1, loss, acc);
            let t23 = if pair2 {
                lane_mask([zl[2], zl[3]], [el[2], el[3]], real3, loss, acc)
            } else {
                [false; 2]
            };
            let take = [t01[0], t01[1], t23[0], t23[1]];
            *used += take.iter().filter(|&&t| t).count();
            let mut put = |j: usize, t: V| s[j] = add_halves(s[j], t, pair2);
            normal_terms!(fr, pr, take, ic2, put);
        }
    }

    /// The SSE2 `lane_sums` (the same two lane sums, bit for bit) with the per-point work four
    /// points wide.
    #[target_feature(enable = "avx2")]
    pub(super) fn lane_sums(
        model: &[[f64; 3]],
        image: &[[f64; 2]],
        k: &CameraIntrinsics,
        pose: &Pose,
        loss: &Loss,
        acc: &mut CostSum,
    ) -> (LaneSums, usize) {
        let fr = frame(pose, k);
        let ic2 = loss.cauchy_c2.map(|c2| splat(1.0 / c2));
        let mut s = [_mm_setzero_pd(); 26];
        let mut used = 0usize;
        let n = model.len().min(image.len());
        let mut i = 0;
        while i + 4 <= n {
            let pts = [i, i + 1, i + 2, i + 3];
            step(
                &fr,
                model,
                image,
                pts,
                (true, true, true),
                loss,
                ic2,
                acc,
                &mut s,
                &mut used,
            );
            i += 4;
        }
        let rem = n - i;
        if rem > 0 {
            // the SSE2 loop's last steps: a missing partner is a copy of its pair's first point
            let i1 = if rem > 1 { i + 1 } else { i };
            let i2 = if rem > 2 { i + 2 } else { i };
            let i3 = if rem > 3 { i + 3 } else { i2 };
            step(
                &fr,
                model,
                image,
                [i, i1, i2, i3],
                (rem > 1, rem > 2, rem > 3),
                loss,
                ic2,
                acc,
                &mut s,
                &mut used,
            );
        }
        let mut out: LaneSums = [[0.0; 2]; 26];
        for (o, v) in out.iter_mut().zip(s.iter()) {
            *o = [_mm_cvtsd_f64(*v), _mm_cvtsd_f64(_mm_unpackhi_pd(*v, *v))];
        }
        (out, used)
    }
}

/// The passes on NEON (aarch64 baseline: the Jetson's CPUs).
#[cfg(target_arch = "aarch64")]
pub(in crate::pnp) mod neon {
    use super::{CostSum, LaneSums, Loss, lane_mask};
    use crate::pnp::{CameraIntrinsics, Pose};
    use core::arch::aarch64::{
        float64x2_t, vaddq_f64, vandq_u64, vcombine_f64, vcombine_u64, vdivq_f64, vdup_n_f64,
        vdup_n_u64, vdupq_n_f64, vgetq_lane_f64, vmulq_f64, vnegq_f64, vreinterpretq_f64_u64,
        vreinterpretq_u64_f64, vsubq_f64,
    };

    type V = float64x2_t;

    #[inline]
    #[target_feature(enable = "neon")]
    fn splat(x: f64) -> V {
        vdupq_n_f64(x)
    }
    #[inline]
    #[target_feature(enable = "neon")]
    fn pair(lane0: f64, lane1: f64) -> V {
        vcombine_f64(vdup_n_f64(lane0), vdup_n_f64(lane1))
    }
    #[inline]
    #[target_feature(enable = "neon")]
    fn zero() -> V {
        vdupq_n_f64(0.0)
    }
    #[inline]
    #[target_feature(enable = "neon")]
    fn add(a: V, b: V) -> V {
        vaddq_f64(a, b)
    }
    #[inline]
    #[target_feature(enable = "neon")]
    fn sub(a: V, b: V) -> V {
        vsubq_f64(a, b)
    }
    #[inline]
    #[target_feature(enable = "neon")]
    fn mul(a: V, b: V) -> V {
        vmulq_f64(a, b)
    }
    #[inline]
    #[target_feature(enable = "neon")]
    fn div(a: V, b: V) -> V {
        vdivq_f64(a, b)
    }
    /// Sign flip (what `-x` does in f64).
    #[inline]
    #[target_feature(enable = "neon")]
    fn neg(a: V) -> V {
        vnegq_f64(a)
    }
    /// The lanes not taken become +0.0.
    #[inline]
    #[target_feature(enable = "neon")]
    fn keep(a: V, take: [bool; 2]) -> V {
        let m = vcombine_u64(
            vdup_n_u64(if take[0] { u64::MAX } else { 0 }),
            vdup_n_u64(if take[1] { u64::MAX } else { 0 }),
        );
        vreinterpretq_f64_u64(vandq_u64(vreinterpretq_u64_f64(a), m))
    }
    #[inline]
    #[target_feature(enable = "neon")]
    pub(in crate::pnp) fn lanes(v: V) -> [f64; 2] {
        [vgetq_lane_f64::<0>(v), vgetq_lane_f64::<1>(v)]
    }

    two_lane_passes!("neon");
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

    type LaneSumsFn = fn(
        &[[f64; 3]],
        &[[f64; 2]],
        &CameraIntrinsics,
        &Pose,
        &Loss,
        &mut CostSum,
    ) -> (LaneSums, usize);
    type ResidualLoop =
        fn(&[[f64; 3]], &[[f64; 2]], &CameraIntrinsics, &Pose, &mut dyn FnMut(usize, f64) -> bool);

    /// Every vector normal-equations pass this machine can run, each called directly (not
    /// through the dispatch, so the baseline pass is tested on AVX2 machines too).
    fn vector_passes() -> std::vec::Vec<(&'static str, LaneSumsFn)> {
        #[allow(unused_mut)]
        let mut v: std::vec::Vec<(&'static str, LaneSumsFn)> = std::vec::Vec::new();
        #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
        v.push(("baseline", |m, i, k, p, l, a| {
            // SAFETY: SSE2 / NEON are in the target's baseline.
            #[allow(unsafe_code)]
            unsafe {
                simd::lane_sums(m, i, k, p, l, a)
            }
        }));
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            v.push(("avx2", |m, i, k, p, l, a| {
                // SAFETY: detected just above.
                #[allow(unsafe_code)]
                unsafe {
                    avx2::lane_sums(m, i, k, p, l, a)
                }
            }));
        } else {
            std::eprintln!("no AVX2 on this CPU: its pass is not tested here");
        }
        v.push(("dispatched", lane_sums));
        v
    }

    /// Every residual loop this machine can run (see [`vector_passes`]).
    fn residual_loops() -> std::vec::Vec<(&'static str, ResidualLoop)> {
        #[allow(unused_mut)]
        let mut v: std::vec::Vec<(&'static str, ResidualLoop)> = std::vec::Vec::new();
        #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
        v.push(("baseline", |m, i, k, p, f| {
            // SAFETY: SSE2 / NEON are in the target's baseline.
            #[allow(unsafe_code)]
            unsafe {
                crate::pnp::score::simd::for_each_residual(m, i, k, p, f)
            }
        }));
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            v.push(("avx2", |m, i, k, p, f| {
                // SAFETY: detected just above.
                #[allow(unsafe_code)]
                unsafe {
                    crate::pnp::score::avx2::for_each_residual(m, i, k, p, f)
                }
            }));
        }
        v.push(("dispatched", |m, i, k, p, f| {
            crate::pnp::score::for_each_residual(m, i, k, p, f)
        }));
        v
    }

    #[test]
    fn vector_and_portable_passes_give_the_same_bits() {
        let k = CameraIntrinsics::new(572.4, 573.6, 325.3, 242.0);
        let pose = Pose {
            rotation: crate::pnp::linalg::exp_so3([0.3, -0.2, 0.1]),
            translation_mm: [10.0, -20.0, 800.0],
        };
        for (n, seed) in [
            (0usize, 1u64),
            (1, 2),
            (2, 3),
            (3, 8),
            (4, 9),
            (5, 10),
            (7, 4),
            (64, 5),
            (101, 6),
            (102, 11),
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
                let mut acc_b = CostSum::new(&loss);
                let (sb, ub) = portable_lane_sums(&model, &image, &k, &pose, &loss, &mut acc_b);
                for (path, pass) in vector_passes() {
                    let mut acc_a = CostSum::new(&loss);
                    let (sa, ua) = pass(&model, &image, &k, &pose, &loss, &mut acc_a);
                    assert_eq!(ua, ub, "{path} n {n}");
                    for j in 0..26 {
                        for l in 0..2 {
                            assert_eq!(
                                sa[j][l].to_bits(),
                                sb[j][l].to_bits(),
                                "{path} n {n} sum {j} lane {l}"
                            );
                            assert!(sa[j][l].is_finite());
                        }
                    }
                    assert_eq!(acc_a.total(&loss).to_bits(), acc_b.total(&loss).to_bits());
                    assert_eq!(acc_a.inliers, acc_b.inliers);
                }
            }
        }
    }

    #[test]
    fn vector_and_portable_residual_loops_give_the_same_bits_in_order() {
        let k = CameraIntrinsics::new(572.4, 573.6, 325.3, 242.0);
        let pose = Pose {
            rotation: crate::pnp::linalg::exp_so3([-0.4, 0.2, 0.7]),
            translation_mm: [3.0, 2.0, 700.0],
        };
        for (n, seed) in [
            (0usize, 11u64),
            (1, 12),
            (2, 13),
            (3, 16),
            (4, 17),
            (9, 14),
            (10, 18),
            (500, 15),
        ] {
            let (model, image) = data(n, seed);
            let mut b = std::vec::Vec::new();
            crate::pnp::score::for_each_residual_portable(&model, &image, &k, &pose, |i, e| {
                b.push((i, e.to_bits()));
                true
            });
            for (path, pass) in residual_loops() {
                let mut a = std::vec::Vec::new();
                pass(&model, &image, &k, &pose, &mut |i, e| {
                    a.push((i, e.to_bits()));
                    true
                });
                assert_eq!(a.len(), n);
                assert_eq!(a, b, "{path} n {n}");
                assert!(a.iter().any(|&(_, e)| f64::from_bits(e) == f64::INFINITY) || n < 13);
                // stopping early stops at the same point (inside a group of four, too)
                for stop in [1, 3, 4, 6] {
                    let mut c = 0;
                    pass(&model, &image, &k, &pose, &mut |_, _| {
                        c += 1;
                        c < stop
                    });
                    assert_eq!(c, n.min(stop), "{path} n {n} stop {stop}");
                }
            }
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
