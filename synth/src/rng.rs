//! Seeded pseudo-random numbers: xoshiro256** seeded by SplitMix64.
//!
//! Own implementation (no `rand`) so that the stream is fixed by this file alone: the same seed
//! gives the same numbers on every machine and in every version of the crate's dependencies.
//! Transcendental functions come from `libm` (pure Rust), never the platform's maths library.

/// SplitMix64 step: a good 64-bit mixer, used to seed and to derive per-image seeds.
#[inline]
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Mixes several 64-bit words into one seed (order matters), e.g. (seed, split, scene, image).
///
/// Each word is folded into the previous *hash* (h = mix(h ^ w)), never into SplitMix64's
/// counter: the counter only moves by additions and xors, so folding words into it makes
/// different (scene, image) pairs land on the same counter and the same image (synth/README.md,
/// "Determinism").
pub fn mix_seed(words: &[u64]) -> u64 {
    let mut h = 0x5CC0_5EED_0000_0001_u64;
    for &w in words {
        let mut state = h ^ w;
        h = splitmix64(&mut state);
    }
    h
}

/// FNV-1a hash of a string, for mixing names (split names) into seeds.
pub fn hash_str(s: &str) -> u64 {
    let mut h = 0xCBF2_9CE4_8422_2325_u64;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01B3);
    }
    h
}

/// xoshiro256** generator.
#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// A generator whose whole stream is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        let mut st = seed;
        let s = [
            splitmix64(&mut st),
            splitmix64(&mut st),
            splitmix64(&mut st),
            splitmix64(&mut st),
        ];
        Self { s }
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let result = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    #[inline]
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [0, 1) as f32 (24 random bits).
    #[inline]
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u32 << 24) as f32)
    }

    /// Uniform in [lo, hi).
    #[inline]
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }

    /// Uniform in [lo, hi) as f32.
    #[inline]
    pub fn range_f32(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }

    /// Uniform integer in [0, n); 0 when n == 0.
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        // Multiply-shift: negligible bias for the small n used here, and branch-free.
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// True with probability p.
    #[inline]
    pub fn chance(&mut self, p: f64) -> bool {
        self.f64() < p
    }

    /// Standard normal sample (Box-Muller, libm maths).
    pub fn gaussian(&mut self) -> f64 {
        let u1 = 1.0 - self.f64(); // (0, 1]
        let u2 = self.f64();
        libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(core::f64::consts::TAU * u2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_and_ranges() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let mut c = Rng::new(8);
        let xa: Vec<u64> = (0..16).map(|_| a.next_u64()).collect();
        let xb: Vec<u64> = (0..16).map(|_| b.next_u64()).collect();
        let xc: Vec<u64> = (0..16).map(|_| c.next_u64()).collect();
        assert_eq!(xa, xb);
        assert_ne!(xa, xc);
        let mut r = Rng::new(1);
        let mut sum = 0.0;
        for _ in 0..10_000 {
            let x = r.f64();
            assert!((0.0..1.0).contains(&x));
            sum += x;
            assert!(r.below(5) < 5);
        }
        assert!((sum / 10_000.0 - 0.5).abs() < 0.02);
        let g: f64 = (0..10_000).map(|_| r.gaussian()).sum::<f64>() / 10_000.0;
        assert!(g.abs() < 0.05);
        assert_ne!(mix_seed(&[1, 2]), mix_seed(&[2, 1]));
    }

    #[test]
    fn image_seeds_of_a_dataset_are_all_distinct() {
        // (seed, split, scene, image) as the dataset writer mixes them: 100 scenes x 1000
        // images of two splits and two master seeds, no two equal. The old counter-folding mix
        // repeated a seed every few images (scene 0 image 3 = scene 1 image 4).
        let mut seen = std::collections::HashSet::new();
        for seed in [1u64, 2] {
            for split in [hash_str("train_synth"), hash_str("test_synth")] {
                for scene in 0..100u64 {
                    for im in 0..1000u64 {
                        assert!(
                            seen.insert(mix_seed(&[seed, split, scene, im])),
                            "seed collision at seed {seed} scene {scene} image {im}"
                        );
                    }
                }
            }
        }
        assert_eq!(seen.len(), 400_000);
    }
}
