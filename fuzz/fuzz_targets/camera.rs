//! libFuzzer entry of [`sccn_fuzz::app_targets::camera`].
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| sccn_fuzz::app_targets::camera(data));
