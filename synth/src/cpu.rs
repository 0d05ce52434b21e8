//! The instruction set of the vector-friendly stages (blur, JPEG model, contour map, photo
//! backgrounds), chosen at run time: AVX2 where the CPU has it, else the baseline x86-64 (SSE2)
//! build. The same source either way, compiled twice; without fused multiply-add (Rust never
//! contracts `a * b + c`) both give the same bits, which `tests/cpu_paths.rs` checks on whole
//! renders and files.

use std::sync::atomic::{AtomicBool, Ordering};

static BASELINE_ONLY: AtomicBool = AtomicBool::new(false);

/// Forces the baseline code path everywhere (`true`) or lets the CPU decide (`false`, the
/// default). For tests and for comparing speed; the output bytes are the same.
pub fn force_baseline(on: bool) {
    BASELINE_ONLY.store(on, Ordering::Relaxed);
}

/// True when the AVX2 versions run: the CPU has AVX2 and the baseline is not forced.
pub fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !BASELINE_ONLY.load(Ordering::Relaxed) && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Defines a (non-generic) function whose body is compiled twice, for AVX2 and for the
/// baseline, and runs the AVX2 copy when [`avx2`] holds. Whatever the body calls must be inlined
/// into it (`#[inline(always)]` or `#[inline]`) to be compiled for AVX2 as well.
macro_rules! avx2_or_baseline {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2")]
            fn body_avx2($($arg: $ty),*) $(-> $ret)? {
                body($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            if $crate::cpu::avx2() {
                // One of the crate's two kinds of unsafe call (the other: `prefetch`): entering a
                // `target_feature` function.
                // SAFETY: the CPU has AVX2 (`cpu::avx2` detected it at run time), the only
                // requirement of `body_avx2`.
                #[allow(unsafe_code)]
                return unsafe { body_avx2($($arg),*) };
            }
            body($($arg),*)
        }
    };
}
pub(crate) use avx2_or_baseline;

/// Asks the CPU to bring the cache line that holds `p` into its caches: a hint, with no effect
/// on any result, that never faults whatever the address (so `p` may point anywhere, e.g. from
/// `wrapping_add`). A no-op off x86_64.
#[inline(always)]
pub fn prefetch<T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: PREFETCHT0 needs SSE, part of every x86_64 CPU; it reads nothing into the
    // program's state and does not fault on any address.
    #[allow(unsafe_code)]
    unsafe {
        core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(p.cast());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}
