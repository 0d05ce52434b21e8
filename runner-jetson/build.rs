//! Sets `cfg(have_ort)` when ORT_DYLIB_PATH names an ONNX Runtime library at build time, so that
//! the tests that need the library are `#[ignore]`d (shown as skipped, not as passed) in a build
//! without it. `scripts/test-all.sh` exports the variable before it builds, so they run there.

fn main() {
    println!("cargo::rerun-if-env-changed=ORT_DYLIB_PATH");
    println!("cargo::rustc-check-cfg=cfg(have_ort)");
    if std::env::var_os("ORT_DYLIB_PATH").is_some_and(|v| !v.is_empty()) {
        println!("cargo::rustc-cfg=have_ort");
    }
}
