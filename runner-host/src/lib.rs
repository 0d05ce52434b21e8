//! `sccn-host`: the host runner of sccn. [`tract_backend`] implements the core's backend trait
//! with tract (and swaps in the ops of `sccn-kernels`); the `sccn` binary is the shared CLI of
//! `sccn-app` over it.
#![deny(missing_docs)]

pub mod memory;
pub mod tract_backend;

pub use memory::keep_freed_memory;

pub use tract_backend::{
    DepthwiseImpl, KernelSet, OpChoice, PointwiseImpl, Precision, QuantizeImpl, TractBackend,
    TractBackendError, TractOptions, TractProvider,
};
