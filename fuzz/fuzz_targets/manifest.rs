//! libFuzzer entry of [`sccn_fuzz::app_targets::manifest`].
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| sccn_fuzz::app_targets::manifest(data));
