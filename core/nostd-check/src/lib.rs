//! Proof that `sccn-core` needs neither `std` nor `alloc`.
//!
//! This crate is `#![no_std]`, defines its own panic handler and has no global allocator. Built as a
//! static library with `panic = "abort"` (see `.ci/run`), it fails to compile if anything in the
//! core's dependency graph links `std` (duplicate `panic_impl` lang item) or needs `alloc` ("no
//! global memory allocator found").
#![no_std]

use sccn_core::image::Rgb8View;

/// Touches the core's public API so that it is compiled into the artefact.
#[unsafe(no_mangle)]
pub extern "C" fn sccn_nostd_check() -> u32 {
    let data = [0u8; 3 * 8 * 8];
    match Rgb8View::new(&data, 8, 8, 24) {
        Ok(v) => v.width() as u32,
        Err(_) => 0,
    }
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

// With the `defmt` feature on, a final artefact needs a global logger; a no-op one shows that the
// feature compiles and links without std.
#[defmt::global_logger]
struct NoLogger;

#[allow(unsafe_code)]
// SAFETY: the logger does nothing, so it has no state to protect.
unsafe impl defmt::Logger for NoLogger {
    fn acquire() {}
    unsafe fn flush() {}
    unsafe fn release() {}
    unsafe fn write(_bytes: &[u8]) {}
}
