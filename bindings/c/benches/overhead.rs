//! Per-frame overhead of the C ABI over the Rust call, one process, frames alternating.
//!
//! ```text
//! cargo bench -p sccn-capi --bench overhead -- [--frames 1000] [--model models/lmo]
//!     [--image fixtures/lmo-sample/rgb/000038.png] [--camera fixtures/lmo-sample/camera.json]
//! ```
//!
//! The Rust call is `Session::estimate` on a session opened as `sccn estimate` opens it; the C
//! call is `sccn_estimator_estimate` (called here through its `extern "C"` symbol, the code a C
//! caller runs: the frame copied from the caller's buffer, the report turned into the caller's
//! result array) on its own estimator of the same package. Frames alternate R C C R R C ... so
//! that a slower stretch of the machine hits both alike. Printed: the wall time per frame of
//! each (median, mean, p90) and, per frame, the time outside the pipeline (wall time minus the
//! report's `total_ms`, the pipeline's own clock), which is what the wrapper adds.
#![allow(unsafe_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::time::Instant;

use sccn::{
    SccnEstimator, SccnResult, SccnStatus, sccn_estimator_estimate, sccn_estimator_free,
    sccn_estimator_last_frame_ms, sccn_estimator_max_results, sccn_estimator_new, sccn_last_error,
    sccn_options_default,
};
use sccn_app::camera::Camera;
use sccn_app::imageio::load_rgb;
use sccn_app::session::Session;
use sccn_host::{TractOptions, TractProvider};

fn arg(args: &[String], name: &str, default: &str) -> String {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .cloned()
        .unwrap_or_else(|| default.to_string())
}

fn stats(v: &[f64]) -> (f64, f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
    (q(0.5), s.iter().sum::<f64>() / s.len() as f64, q(0.9))
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let model = root.join(arg(&args, "--model", "models/lmo"));
    let image = root.join(arg(&args, "--image", "fixtures/lmo-sample/rgb/000038.png"));
    let camera_path = root.join(arg(&args, "--camera", "fixtures/lmo-sample/camera.json"));
    let frames: usize = arg(&args, "--frames", "1000").parse().expect("--frames N");
    let warmup: usize = arg(&args, "--warmup", "10").parse().expect("--warmup N");

    let rgb = load_rgb(&image).expect("image");
    let camera = Camera::from_file(&camera_path).expect("camera");
    let provider = TractProvider::new(&TractOptions::default());
    let mut session = Session::open(&provider, &model).expect("package");

    let model_c = std::ffi::CString::new(model.to_str().expect("utf-8 path")).unwrap();
    let camera_c = std::ffi::CString::new(camera_path.to_str().expect("utf-8 path")).unwrap();
    let opts = sccn_options_default();
    let mut est: *mut SccnEstimator = std::ptr::null_mut();
    // SAFETY: valid C strings, options and out pointer.
    let s = unsafe {
        sccn_estimator_new(
            model_c.as_ptr(),
            camera_c.as_ptr(),
            std::ptr::null(),
            &opts,
            &mut est,
        )
    };
    assert_eq!(s, SccnStatus::Ok, "{:?}", unsafe {
        std::ffi::CStr::from_ptr(sccn_last_error())
    });
    // SAFETY: `est` is live.
    let cap = unsafe { sccn_estimator_max_results(est) };
    let mut results: Vec<SccnResult> = Vec::with_capacity(cap);

    let mut rust = || {
        let t0 = Instant::now();
        let r = session.estimate(&rgb, &camera, None).expect("rust frame");
        let wall = t0.elapsed().as_secs_f64() * 1e3;
        std::hint::black_box(&r);
        (wall, r.total_ms)
    };
    let mut c = || {
        let mut n = 0usize;
        let t0 = Instant::now();
        // SAFETY: `est` is live and used by this thread only; the frame is packed RGB of the
        // package's size; `results` has room for `cap` entries; `n` is writable.
        let s = unsafe {
            sccn_estimator_estimate(
                est,
                rgb.data.as_ptr(),
                rgb.width,
                rgb.height,
                3 * rgb.width,
                results.as_mut_ptr(),
                cap,
                &mut n,
            )
        };
        let wall = t0.elapsed().as_secs_f64() * 1e3;
        assert_eq!(s, SccnStatus::Ok);
        std::hint::black_box(&results);
        // SAFETY: `est` is live.
        (wall, unsafe { sccn_estimator_last_frame_ms(est) })
    };
    for _ in 0..warmup {
        rust();
        c();
    }
    let (mut rw, mut ro, mut cw, mut co) = (vec![], vec![], vec![], vec![]);
    for i in 0..frames {
        // R C C R R C C R ...: each pair in the other order than the last.
        let order = if i % 2 == 0 {
            [true, false]
        } else {
            [false, true]
        };
        for is_rust in order {
            if is_rust {
                let (w, t) = rust();
                rw.push(w);
                ro.push(w - t);
            } else {
                let (w, t) = c();
                cw.push(w);
                co.push(w - t);
            }
        }
    }
    // SAFETY: `est` came from sccn_estimator_new and is freed once.
    unsafe { sccn_estimator_free(est) };

    let (rm, ra, r9) = stats(&rw);
    let (cm, ca, c9) = stats(&cw);
    let (rom, roa, _) = stats(&ro);
    let (com, coa, _) = stats(&co);
    println!(
        "C ABI vs Rust call: {} frames each, alternating; {}; package {}",
        frames,
        session.backend(),
        model.display()
    );
    println!();
    println!("| call | median ms | mean ms | p90 ms | outside the pipeline, median / mean ms |");
    println!("|---|---|---|---|---|");
    println!("| Rust `Session::estimate` | {rm:.3} | {ra:.3} | {r9:.3} | {rom:.4} / {roa:.4} |");
    println!("| C `sccn_estimator_estimate` | {cm:.3} | {ca:.3} | {c9:.3} | {com:.4} / {coa:.4} |");
    println!();
    println!(
        "C - Rust: median {:+.3} ms ({:+.2} %), mean {:+.3} ms ({:+.2} %); outside the pipeline: {:+.4} ms median ({:+.3} % of the Rust median)",
        cm - rm,
        100.0 * (cm - rm) / rm,
        ca - ra,
        100.0 * (ca - ra) / ra,
        com - rom,
        100.0 * (com - rom) / rm
    );
}
