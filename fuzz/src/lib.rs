//! sccn's fuzz targets: one function per input surface, each asserting what must hold for any
//! input. `fuzz_targets/` wraps each in a libFuzzer entry point.

pub mod app_targets;
pub mod obj_target;
