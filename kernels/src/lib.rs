//! `sccn-kernels`: sccn's own tract ops, swapped into a decluttered tract model in place of
//! tract's where they are faster on CPUs without a tuned path: fp32 depthwise ([`depthwise`]), 1x1
//! pointwise ([`pointwise`]) and dense-stem ([`dense`]) convolutions, QuantizeLinear
//! ([`quantize`]), and the int8 kernels ([`int8`]). Every op gives the same bits on every CPU path.
//! The host runner (`sccn-host`) chooses which ops to swap in; this crate only holds the kernels.
#![deny(missing_docs)]

/// Defines `fn $dispatch(args)`, which runs `$body(args)` compiled for AVX2 (as `fn $avx2`) where
/// the CPU has it, else for the baseline target. The bodies use no FMA, so every product and sum
/// is rounded alike and the bits do not depend on the path.
// The unsafe call enters a `target_feature` function, which is sound once the feature is
// detected at run time (the crate's other unsafe code is the int8 kernels' SIMD intrinsics).
macro_rules! avx2_dispatch {
    ($(#[$meta:meta])* $vis:vis fn $dispatch:ident, $avx2:ident => $body:ident($($arg:ident: $ty:ty),* $(,)?)) => {
        $(#[$meta])*
        #[allow(unsafe_code, clippy::too_many_arguments)]
        $vis fn $dispatch($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2 (checked just above).
                    unsafe { $avx2($($arg),*) };
                    return;
                }
            }
            $body($($arg),*);
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        #[allow(clippy::too_many_arguments)]
        fn $avx2($($arg: $ty),*) {
            $body($($arg),*);
        }
    };
}

pub mod dense;
pub mod depthwise;
pub mod int8;
pub mod pointwise;
pub mod quantize;

/// Helpers shared by the ops' unit tests.
#[cfg(test)]
pub(crate) mod test_util {
    /// Test data in [-1, 1] (xorshift32).
    pub(crate) fn values(len: usize, seed: u32) -> Vec<f32> {
        let mut s = seed.wrapping_mul(2_654_435_761).wrapping_add(12345);
        (0..len)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s % 20_001) as f32 / 10_000.0 - 1.0
            })
            .collect()
    }

    /// Whether two outputs have the same length and the same bits.
    pub(crate) fn same_bits(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }
}
