//! libFuzzer entry of [`sccn_fuzz::app_targets::pnp`].
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| sccn_fuzz::app_targets::pnp(data));
