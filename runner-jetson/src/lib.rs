//! Jetson runner of sccn: ONNX Runtime (TensorRT, CUDA, CPU execution providers) backend.
//!
//! [`OrtBackend`] implements the core's [`sccn_core::network::Network`] on ONNX Runtime, loaded
//! at run time ([`OrtRuntime::load`]: `--ort-lib`, `ORT_DYLIB_PATH`, or the system's
//! `libonnxruntime.so`). Providers are tried in order TensorRT, CUDA, CPU; the
//! [`ProviderReport`] of every backend says which registered and which ran the net, and
//! [`OrtParams::require`] turns a missing provider into an error.

pub mod backend;
pub mod cli;
pub mod profile;
pub mod provider;

pub use backend::{
    EngineCache, ORT_DYLIB_PATH_ENV, OrtBackend, OrtBackendError, OrtParams, OrtRuntime,
    TRT_CACHE_ENV, TensorRtParams, configured_library, default_engine_cache_dir,
};
pub use provider::{
    ExecutionProviderKind, NodePlacement, ParseProviderError, ProviderFailure, ProviderReport,
};
