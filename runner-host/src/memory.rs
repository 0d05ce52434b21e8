//! Process-wide allocator setting for the host runner.
//!
//! Every net run allocates its intermediate tensors afresh (tract's ops and sccn's return new
//! tensors), up to 2.4 MB each on the 160 x 120 segmentation net. With glibc's defaults the
//! freed heap top is given back to the kernel (`brk` trim) and large blocks are `mmap`ed, so the
//! next frame faults in and zeroes fresh pages: a `perf` profile of the segmentation net had
//! page faults and the kernel's page clearing at a fifth of its time. [`keep_freed_memory`]
//! raises glibc's trim and mmap thresholds so freed memory stays in the process and is reused.

use std::sync::Once;

/// Keeps freed memory in the process (glibc: `M_TRIM_THRESHOLD` 256 MiB, `M_MMAP_THRESHOLD` 32 MiB,
/// its maximum); once per process, a no-op elsewhere. Called by [`crate::TractProvider::new`]; the
/// cost is a process that keeps the peak of its tensors' memory (tens of MB for the shipped nets)
/// instead of returning it between frames. With the environment variable `SCCN_MALLOC_DEFAULTS`
/// set (to anything), glibc's defaults stay (for before / after measurements).
pub fn keep_freed_memory() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("SCCN_MALLOC_DEFAULTS").is_some() {
            return;
        }
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        set_glibc_thresholds();
    });
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
// An FFI call into the C library; mallopt only changes allocator parameters.
#[allow(unsafe_code)]
fn set_glibc_thresholds() {
    // SAFETY: mallopt takes two ints and changes glibc's allocator parameters; it is safe to call
    // at any time from any thread (glibc serialises it with the arena lock).
    unsafe {
        libc::mallopt(libc::M_TRIM_THRESHOLD, 256 << 20);
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
    }
}
