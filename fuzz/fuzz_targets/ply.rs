//! libFuzzer entry of [`sccn_fuzz::app_targets::ply`].
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| sccn_fuzz::app_targets::ply(data));
