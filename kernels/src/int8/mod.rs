//! int8 convolution kernels: 1x1 pointwise ([`pointwise`]), depthwise and the dense stem
//! ([`conv`]), on per-channel symmetric int8 weights and int8 activations (zero point 0), the
//! arithmetic of a QDQ net once its QuantizeLinear / DequantizeLinear pairs are folded away.
//!
//! # Arithmetic (the same on every path)
//!
//! Each output is `acc = bias + sum(w * x)` in i32: int8 x int8 products summed in i32 are
//! exact, so the order of the sum does not matter and every path (plain Rust, AVX2, AVX-VNNI,
//! AVX-512 VNNI) gives the same bits. The ops refuse sizes where the sum could leave i32 (more
//! than 2^16 products per output). No path saturates on the way: AVX2 widens to i16 and uses
//! `vpmaddwd` (two products of at most 2^14 each, summed in i32), the VNNI paths use
//! `vpdpbusd` on `x + 128` as u8 (four products into i32 without an intermediate i16) with
//! `128 * sum(w)` taken off the bias beforehand.
//!
//! The accumulator is then requantised with a per-channel fixed-point multiplier `m` in
//! `[2^30, 2^31)` and a right shift `s = 31 + shift` ([`Requant`]):
//!
//! `q = floor((acc * m + 2^(s - 1)) / 2^s)`, computed exactly in i64,
//!
//! that is `acc * m / 2^s` rounded to the nearest integer, ties toward +infinity (TFLite's
//! single-rounding `MultiplyByQuantizedMultiplier`), then clamped to `[lo, hi]` ([`Clamp`]:
//! `[-128, 127]`, or the int8 form of a fused ReLU / ReLU6). The effective scale is
//! `m / 2^s`, within 2^-31 (relative) of the float scale it was made from
//! ([`Requant::from_scale`]).
//!
//! This is not bit-identical to tract's float emulation of a QDQ graph (f32 sums, a float bias,
//! rounding half to even): results can differ by one step where the float sum lands near a tie.
//! It is bit-identical across CPUs and paths, which the float path is only by construction.

pub mod conv;
pub mod pointwise;

#[cfg(target_arch = "x86_64")]
// The SIMD kernels load and store through raw pointers; each unsafe block says why it is sound.
#[allow(unsafe_code)]
mod x86;

/// Most products one output may sum (keeps `|acc| < 2^31`: 2^16 products of at most 2^14, plus
/// the bias and the VNNI offset).
pub const MAX_PRODUCTS: usize = 1 << 16;

/// Largest |bias| the ops take (so that `bias + sum` stays in i32, see [`MAX_PRODUCTS`]).
pub const MAX_BIAS: i32 = 1 << 29;

/// A fixed-point requantisation: `q = floor((acc * multiplier + 2^(s-1)) / 2^s)` with
/// `s = 31 + shift` (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Requant {
    /// In `[2^30, 2^31)`.
    pub multiplier: i32,
    /// In `0..=31`.
    pub shift: u32,
}

impl Requant {
    /// The multiplier and shift closest to a float `scale` in `(0, 1)`: `multiplier =
    /// round(scale * 2^(31 + shift))` with the smallest shift that puts it in `[2^30, 2^31)`.
    /// `None` for a scale that is not finite, not positive, too close to 1 (rounds to 2^31 at
    /// shift 0) or under about 2^-32.
    pub fn from_scale(scale: f64) -> Option<Self> {
        if !scale.is_finite() || scale <= 0.0 {
            return None;
        }
        for shift in 0..=31u32 {
            let m = (scale * f64::powi(2.0, 31 + shift as i32)).round();
            if m >= f64::from(1u32 << 31) {
                return None;
            }
            if m >= f64::from(1u32 << 30) {
                return Some(Self {
                    multiplier: m as i32,
                    shift,
                });
            }
        }
        None
    }

    /// The multiplier and shift as given, when they are in range.
    pub fn new(multiplier: i32, shift: u32) -> Option<Self> {
        (multiplier >= 1 << 30 && shift <= 31).then_some(Self { multiplier, shift })
    }

    /// The scale this applies: `multiplier / 2^(31 + shift)`.
    pub fn scale(self) -> f64 {
        f64::from(self.multiplier) / f64::powi(2.0, 31 + self.shift as i32)
    }

    /// `floor((acc * multiplier + 2^(s-1)) / 2^s)`, unclamped (it fits in i32 for every i32
    /// `acc`; returned as i64 so the clamp needs no care).
    #[inline(always)]
    pub fn apply(self, acc: i32) -> i64 {
        let s = 31 + self.shift;
        // |acc * m| < 2^62 and 2^(s-1) <= 2^61: no overflow; >> on i64 is a floor
        (i64::from(acc) * i64::from(self.multiplier) + (1i64 << (s - 1))) >> s
    }
}

/// The output range in the int8 domain: `[-128, 127]` for no activation, `[0, 127]` for ReLU,
/// `[0, q(6)]` for ReLU6 (a fused activation is a clamp of the requantised value, as rounding is
/// monotonic: `round(clip(x, 0, 6) / s) = clamp(round(x / s), 0, round(6 / s))`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Clamp {
    /// Smallest output.
    pub lo: i8,
    /// Largest output (>= `lo`).
    pub hi: i8,
}

impl Clamp {
    /// No activation.
    pub const NONE: Self = Self { lo: -128, hi: 127 };
    /// ReLU.
    pub const RELU: Self = Self { lo: 0, hi: 127 };

    /// `[lo, hi]`, or `None` when `lo > hi`.
    pub fn new(lo: i8, hi: i8) -> Option<Self> {
        (lo <= hi).then_some(Self { lo, hi })
    }

    /// ReLU6 for an output quantised with `scale` (value = q * scale): `[0, round(6 / scale)]`
    /// (half to even, as QuantizeLinear), the top at most 127; `None` for a scale that is not
    /// finite and positive.
    pub fn relu6(scale: f32) -> Option<Self> {
        if !scale.is_finite() || scale <= 0.0 {
            return None;
        }
        let top = (6.0 / f64::from(scale)).round_ties_even().min(127.0);
        Some(Self {
            lo: 0,
            hi: top as i8,
        })
    }
}

/// The requantised, clamped output of one accumulator (every path's tail and the reference).
#[inline(always)]
pub(crate) fn finish(acc: i32, r: Requant, c: Clamp) -> i8 {
    r.apply(acc).clamp(i64::from(c.lo), i64::from(c.hi)) as i8
}

/// Which code computes the sums. Every path gives the same bits; [`Path::best`] is the one the
/// ops use unless told otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Path {
    /// Plain Rust, any CPU.
    Reference,
    /// x86_64 AVX2 (widened to i16, `vpmaddwd`).
    Avx2,
    /// x86_64 AVX-VNNI (256-bit `vpdpbusd`).
    AvxVnni,
    /// x86_64 AVX-512 with VNNI (512-bit `vpdpbusd`).
    Avx512Vnni,
}

impl Path {
    /// Every path, slowest first.
    pub const ALL: [Path; 4] = [Path::Reference, Path::Avx2, Path::AvxVnni, Path::Avx512Vnni];

    /// Whether this CPU runs the path.
    pub fn available(self) -> bool {
        match self {
            Path::Reference => true,
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Path::AvxVnni => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("avxvnni")
            }
            #[cfg(target_arch = "x86_64")]
            Path::Avx512Vnni => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512vl")
                    && std::arch::is_x86_feature_detected!("avx512vnni")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The fastest path this CPU runs (AVX-512 VNNI, then AVX-VNNI, AVX2, the reference).
    pub fn best() -> Path {
        Path::ALL
            .into_iter()
            .rev()
            .find(|p| p.available())
            .unwrap_or(Path::Reference)
    }
}

/// Test data and helpers shared by the int8 tests.
#[cfg(test)]
pub(crate) mod test_util {
    /// `len` int8 values over the whole range, -128 included (xorshift32).
    pub(crate) fn int8s(len: usize, seed: u32) -> Vec<i8> {
        let mut s = seed.wrapping_mul(2_654_435_761) | 1;
        (0..len)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s >> 24) as u8 as i8
            })
            .collect()
    }

    /// `len` i32 values in `[-limit, limit]`.
    pub(crate) fn int32s(len: usize, seed: u32, limit: i32) -> Vec<i32> {
        let mut s = seed.wrapping_mul(2_246_822_519) | 1;
        (0..len)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (i64::from(s) % (2 * i64::from(limit) + 1) - i64::from(limit)) as i32
            })
            .collect()
    }

    /// Per-channel requantisations with scales spread over `[2^-14, 2^-6)` (what a conv of int8
    /// data needs to land in int8), some at the ends of the multiplier range.
    pub(crate) fn requants(len: usize, seed: u32) -> Vec<super::Requant> {
        int32s(len, seed, 1 << 30)
            .into_iter()
            .enumerate()
            .map(|(i, v)| {
                let multiplier = match i % 7 {
                    0 => 1 << 30,
                    1 => i32::MAX,
                    _ => (1 << 30) + (v.unsigned_abs() as i32 & ((1 << 30) - 1)),
                };
                super::Requant {
                    multiplier,
                    shift: 6 + (v.unsigned_abs() % 9),
                }
            })
            .collect()
    }

    /// The paths this CPU runs, with the reference first.
    pub(crate) fn paths() -> Vec<super::Path> {
        super::Path::ALL
            .into_iter()
            .filter(|p| p.available())
            .collect()
    }

    /// Multipliers at and next to the ends of their range, for the requantisation tests.
    pub(crate) const MULTIPLIERS: [i32; 5] = [
        1 << 30,
        (1 << 30) + 1,
        1_518_500_250,
        i32::MAX - 1,
        i32::MAX,
    ];

    /// One test per path of `check(path)`: the reference, and each SIMD path `#[ignore]`d
    /// where the CPU that built the tests lacks it (see build.rs).
    macro_rules! path_tests {
        ($check:ident) => {
            #[test]
            fn reference_gives_the_bits_of_the_definition() {
                $check(Path::Reference);
            }

            #[test]
            #[cfg_attr(
                not(sccn_cpu_avx2),
                ignore = "the CPU that built the tests has no AVX2"
            )]
            fn avx2_gives_the_bits_of_the_definition() {
                $check(Path::Avx2);
            }

            #[test]
            #[cfg_attr(
                not(sccn_cpu_avxvnni),
                ignore = "the CPU that built the tests has no AVX-VNNI"
            )]
            fn avx_vnni_gives_the_bits_of_the_definition() {
                $check(Path::AvxVnni);
            }

            #[test]
            #[cfg_attr(
                not(sccn_cpu_avx512vnni),
                ignore = "the CPU that built the tests has no AVX-512 VNNI"
            )]
            fn avx512_vnni_gives_the_bits_of_the_definition() {
                $check(Path::Avx512Vnni);
            }
        };
    }
    pub(crate) use path_tests;
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// round-half-up of acc * m / 2^s with i128 and Euclidean division: a different formula for
    /// the same definition.
    fn exact(acc: i32, r: Requant) -> i64 {
        let s = 31 + r.shift;
        let num = 2 * i128::from(acc) * i128::from(r.multiplier) + (1i128 << s);
        num.div_euclid(1i128 << (s + 1)) as i64
    }

    #[test]
    fn requantisation_matches_the_exact_reference_on_edge_values() {
        let accs = [
            i32::MIN,
            i32::MIN + 1,
            -(1 << 30),
            -65_537,
            -3,
            -2,
            -1,
            0,
            1,
            2,
            3,
            65_535,
            1 << 30,
            i32::MAX - 1,
            i32::MAX,
        ];
        for shift in 0..=31 {
            for m in test_util::MULTIPLIERS {
                let r = Requant::new(m, shift).unwrap();
                for &a in &accs {
                    let got = r.apply(a);
                    assert_eq!(got, exact(a, r), "acc {a} m {m} shift {shift}");
                    assert!(i32::try_from(got).is_ok());
                }
            }
        }
    }

    #[test]
    fn ties_round_toward_plus_infinity() {
        // m = 2^30, shift 0: q = acc / 2, so odd accumulators are ties
        let r = Requant::new(1 << 30, 0).unwrap();
        assert_eq!(r.apply(3), 2);
        assert_eq!(r.apply(1), 1);
        assert_eq!(r.apply(-1), 0);
        assert_eq!(r.apply(-3), -1);
        assert_eq!(r.apply(-4), -2);
        // shift 31: q = acc / 2^32 (ties at odd multiples of 2^31)
        let r = Requant::new(1 << 30, 31).unwrap();
        assert_eq!(r.apply(i32::MIN), 0);
        assert_eq!(r.apply(i32::MIN + 1), 0);
    }

    #[test]
    fn requantisation_matches_the_exact_reference_on_random_values() {
        let accs = test_util::int32s(20_000, 3, i32::MAX);
        let rs = test_util::int32s(20_000, 4, i32::MAX);
        for (i, (&a, &v)) in accs.iter().zip(&rs).enumerate() {
            let r = Requant::new(
                (1 << 30) | (v.unsigned_abs() as i32 & ((1 << 30) - 1)),
                i as u32 % 32,
            )
            .unwrap();
            assert_eq!(r.apply(a), exact(a, r), "acc {a} {r:?}");
        }
    }

    #[test]
    fn multipliers_from_scales() {
        for scale in [0.5, 0.999, 0.25 + 1e-9, 1e-3, 3.7e-5, 2f64.powi(-31), 0.75] {
            let r = Requant::from_scale(scale).unwrap();
            assert!(r.multiplier >= 1 << 30, "{scale} {r:?}");
            assert!(
                ((r.scale() - scale) / scale).abs() <= 2f64.powi(-31),
                "{scale}"
            );
        }
        let r = Requant::from_scale(0.5).unwrap();
        assert_eq!((r.multiplier, r.shift), (1 << 30, 0));
        for bad in [0.0, -0.5, 1.0, 1.5, f64::NAN, f64::INFINITY, 1e-12] {
            assert!(Requant::from_scale(bad).is_none(), "{bad}");
        }
        assert!(Requant::new((1 << 30) - 1, 0).is_none());
        assert!(Requant::new(1 << 30, 32).is_none());
    }

    #[test]
    fn clamps() {
        assert_eq!(Clamp::relu6(6.0 / 127.0), Clamp::new(0, 127));
        assert_eq!(Clamp::relu6(0.1), Clamp::new(0, 60));
        assert_eq!(Clamp::relu6(0.01), Clamp::new(0, 127));
        // 6 / 0.048 = 125: exactly representable steps round to themselves
        assert_eq!(Clamp::relu6(0.048).map(|c| c.hi), Some(125));
        assert!(Clamp::relu6(0.0).is_none());
        assert!(Clamp::new(3, 2).is_none());
        let r = Requant::new(1 << 30, 0).unwrap();
        assert_eq!(finish(1000, r, Clamp::NONE), 127);
        assert_eq!(finish(-1000, r, Clamp::NONE), -128);
        assert_eq!(finish(-1000, r, Clamp::RELU), 0);
        assert_eq!(finish(30, r, Clamp::new(0, 10).unwrap()), 10);
        assert_eq!(finish(13, r, Clamp::new(0, 10).unwrap()), 7);
    }
}
