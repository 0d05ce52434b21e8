//! Sets `cfg(sccn_cpu_avx2)`, `cfg(sccn_cpu_avxvnni)` and `cfg(sccn_cpu_avx512vnni)` when the
//! building CPU has those x86_64 features and builds for itself, so that the int8 tests of a
//! SIMD path the CPU lacks are `#[ignore]`d (shown as skipped) instead of passing untested.

fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    for f in ["avx2", "avxvnni", "avx512vnni"] {
        println!("cargo::rustc-check-cfg=cfg(sccn_cpu_{f})");
    }
    let native = std::env::var("HOST").ok() == std::env::var("TARGET").ok();
    #[cfg(target_arch = "x86_64")]
    if native {
        let avx2 = std::arch::is_x86_feature_detected!("avx2");
        if avx2 {
            println!("cargo::rustc-cfg=sccn_cpu_avx2");
        }
        if avx2 && std::arch::is_x86_feature_detected!("avxvnni") {
            println!("cargo::rustc-cfg=sccn_cpu_avxvnni");
        }
        if avx2
            && std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512vnni")
        {
            println!("cargo::rustc-cfg=sccn_cpu_avx512vnni");
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = native;
}
