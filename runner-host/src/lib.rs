//! `sccn-host`: the host runner of sccn. [`tract_backend`] implements the core's backend trait
//! with tract; the `sccn` binary is the shared CLI of `sccn-app` over it.
#![deny(missing_docs)]

pub mod dense;
pub mod depthwise;
pub mod memory;
pub mod pointwise;
pub mod quantize;
pub mod tract_backend;

pub use memory::keep_freed_memory;

pub use tract_backend::{
    DepthwiseImpl, KernelSet, OpChoice, PointwiseImpl, Precision, QuantizeImpl, TractBackend,
    TractBackendError, TractOptions, TractProvider,
};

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
