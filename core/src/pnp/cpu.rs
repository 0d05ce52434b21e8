//! Which vector passes the PnP scoring and normal equations run on.
//!
//! The baseline passes (SSE2 on x86_64, NEON on aarch64) work two points at a time; on x86_64
//! CPUs with AVX2 (detected at run time with `cpuid`, no std needed) the same passes run four
//! points at a time. Both give the same bits (the AVX2 pass computes each point with the same
//! IEEE operations and adds its terms into the baseline's two lane sums in the baseline's order;
//! tested), so the choice changes speed only, never a pose.

#[cfg(target_arch = "x86_64")]
use core::sync::atomic::{AtomicU8, Ordering};

/// Not looked at yet.
#[cfg(target_arch = "x86_64")]
const UNKNOWN: u8 = 0;
/// Looked at: the CPU has no AVX2 (or the OS does not save its registers).
#[cfg(target_arch = "x86_64")]
const ABSENT: u8 = 1;
/// Looked at: AVX2 is there and used.
#[cfg(target_arch = "x86_64")]
const ACTIVE: u8 = 2;
/// Turned off by [`allow_avx2`].
#[cfg(target_arch = "x86_64")]
const DISABLED: u8 = 3;

#[cfg(target_arch = "x86_64")]
static AVX2_STATE: AtomicU8 = AtomicU8::new(UNKNOWN);

/// Whether the AVX2 passes run (x86_64 CPUs with AVX2, unless turned off with [`allow_avx2`]).
/// Always false on other architectures.
#[cfg(target_arch = "x86_64")]
#[inline]
pub fn avx2_active() -> bool {
    match AVX2_STATE.load(Ordering::Relaxed) {
        ACTIVE => true,
        ABSENT | DISABLED => false,
        _ => {
            let found = detect_avx2();
            // a concurrent `allow_avx2(false)` wins over the detection's store
            let _ = AVX2_STATE.compare_exchange(
                UNKNOWN,
                if found { ACTIVE } else { ABSENT },
                Ordering::Relaxed,
                Ordering::Relaxed,
            );
            AVX2_STATE.load(Ordering::Relaxed) == ACTIVE
        }
    }
}

/// Turns the AVX2 passes off (`false`) or lets them run again where the CPU has AVX2 (`true`).
/// Results are the same bits either way; this is for benchmarks and for tests that compare
/// the two paths. Process-wide.
#[cfg(target_arch = "x86_64")]
pub fn allow_avx2(allowed: bool) {
    AVX2_STATE.store(if allowed { UNKNOWN } else { DISABLED }, Ordering::Relaxed);
}

/// Whether the AVX2 passes run: never on this architecture.
#[cfg(not(target_arch = "x86_64"))]
#[inline]
pub fn avx2_active() -> bool {
    false
}

/// Has no effect on this architecture (there are no AVX2 passes).
#[cfg(not(target_arch = "x86_64"))]
pub fn allow_avx2(_allowed: bool) {}

/// The passes in use, for benchmark and log lines: "AVX2", "SSE2", "NEON" or "plain f64".
pub fn active_passes() -> &'static str {
    if avx2_active() {
        "AVX2"
    } else if cfg!(target_arch = "x86_64") {
        "SSE2"
    } else if cfg!(target_arch = "aarch64") {
        "NEON"
    } else {
        "plain f64"
    }
}

#[cfg(target_arch = "x86_64")]
fn detect_avx2() -> bool {
    if cfg!(target_feature = "avx2") {
        return true;
    }
    use core::arch::x86_64::{__cpuid, __cpuid_count, _xgetbv};
    // SAFETY: `cpuid` exists on every x86_64 CPU; `xgetbv` is executed only when CPUID.1:ECX
    // reports OSXSAVE (the OS enabled XSAVE, which makes the instruction available).
    #[allow(unsafe_code, unused_unsafe)]
    unsafe {
        let max_leaf = __cpuid(0).eax;
        let l1 = __cpuid(1);
        let osxsave = (l1.ecx >> 27) & 1 == 1;
        let avx = (l1.ecx >> 28) & 1 == 1;
        if !(osxsave && avx) || max_leaf < 7 {
            return false;
        }
        // the OS saves the SSE (bit 1) and AVX (bit 2) register state
        if _xgetbv(0) & 0b110 != 0b110 {
            return false;
        }
        (__cpuid_count(7, 0).ebx >> 5) & 1 == 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn detection_agrees_with_std() {
        assert_eq!(detect_avx2(), std::is_x86_feature_detected!("avx2"));
    }

    #[test]
    #[cfg(not(target_arch = "x86_64"))]
    fn no_avx2_elsewhere() {
        assert!(!avx2_active());
    }
}
