//! Proof that `sccn-core` needs neither `std` nor `alloc`.
//!
//! This crate is `#![no_std]`, defines its own panic handler and has no global allocator. Built as a
//! static library with `panic = "abort"` (see `.ci/run`), it fails to compile if anything in the
//! core's dependency graph links `std` (duplicate `panic_impl` lang item) or needs `alloc` ("no
//! global memory allocator found"). Build it on its own (`-p`), so that no other member's features
//! leak into the core's dependency graph.
#![no_std]

use sccn_core::contour::{ContourParams, contour_map};
use sccn_core::image::{GrayView, GrayViewMut, Rgb8View};
use sccn_core::pnp::{CameraIntrinsics, RansacParams, solve_pnp_ransac};
use sccn_core::sampling::sample_sparse;

/// Runs contours, sampling and RANSAC-PnP on stack buffers, so their code (and the generic
/// instantiations a firmware would use) is compiled and linked into the artefact.
#[unsafe(no_mangle)]
pub extern "C" fn sccn_nostd_check() -> u32 {
    let mut rgb = [0u8; 3 * 16 * 16];
    for (i, v) in rgb.iter_mut().enumerate() {
        *v = if (i / 3) % 16 < 8 { 20 } else { 220 };
    }
    let mut map = [0u8; 16 * 16];
    let on_object = [1u8; 16 * 16];
    let Ok(view) = Rgb8View::packed(&rgb, 16, 16) else {
        return 0;
    };
    let Ok(mut out) = GrayViewMut::packed(&mut map, 16, 16) else {
        return 0;
    };
    let count = contour_map(&view, &ContourParams::default(), &mut out).unwrap_or(0) as u32;
    let (Ok(c), Ok(o)) = (
        GrayView::packed(&map, 16, 16),
        GrayView::packed(&on_object, 16, 16),
    ) else {
        return 0;
    };
    let samples = sample_sparse::<64>(&c, &o).map(|s| s.len()).unwrap_or(0) as u32;
    let model = [
        [0.0, 0.0, 0.0],
        [50.0, 0.0, 0.0],
        [0.0, 50.0, 0.0],
        [0.0, 0.0, 50.0],
        [50.0, 50.0, 10.0],
    ];
    let camera = CameraIntrinsics::new(572.4, 573.6, 325.3, 242.0);
    let mut image = [[0.0f64; 2]; 5];
    for (p, m) in image.iter_mut().zip(model.iter()) {
        let z = m[2] + 800.0;
        *p = [572.4 * m[0] / z + 325.3, 573.6 * m[1] / z + 242.0];
    }
    let inliers = solve_pnp_ransac(&model, &image, &camera, &RansacParams::default(), None)
        .map(|p| p.inliers as u32)
        .unwrap_or(0);
    count + samples + inliers
}

// The panic handler and logger exist only in the canary build (`--features canary`): in a
// workspace-wide build (clippy, tests) Cargo unifies features across members, and other members
// turn on `std` in shared dependencies, so a panic handler there would clash with std's.
#[cfg(feature = "canary")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

// With the `defmt` feature on, a final artefact needs a global logger; a no-op one shows that the
// feature compiles and links without std.
#[cfg(feature = "canary")]
#[defmt::global_logger]
struct NoLogger;

#[cfg(feature = "canary")]
#[allow(unsafe_code)]
// SAFETY: the logger does nothing, so it has no state to protect.
unsafe impl defmt::Logger for NoLogger {
    fn acquire() {}
    unsafe fn flush() {}
    unsafe fn release() {}
    unsafe fn write(_bytes: &[u8]) {}
}
