//! libFuzzer entry of [`sccn_fuzz::obj_target::obj`].
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| sccn_fuzz::obj_target::obj(data));
