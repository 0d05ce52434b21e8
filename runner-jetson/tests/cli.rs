//! The `sccn-jetson` binary on the CPU provider: the fallback is reported in the output, a
//! required missing provider is an error naming it, and stream mode writes one JSON line per
//! frame. The tests that run the library need ORT_DYLIB_PATH at build and run time; a build
//! without it marks them ignored (`build.rs`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn sccn_jetson(args: &[&str], stdin: Option<&str>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_sccn-jetson"));
    cmd.current_dir(root())
        .args(["--no-trt-cache"])
        .args(args)
        .stdin(if stdin.is_some() {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = cmd.spawn().unwrap();
    if let Some(text) = stdin {
        child
            .stdin
            .take()
            .unwrap()
            .write_all(text.as_bytes())
            .unwrap();
    }
    child.wait_with_output().unwrap()
}

const PACKAGE: &str = "fixtures/test-package";
const IMAGE: &str = "fixtures/lmo-sample/rgb/000038.png";
const CAMERA: &str = "fixtures/lmo-sample/camera.json";

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn estimate_reports_the_cpu_fallback_in_its_json() {
    let out = sccn_jetson(
        &[
            "estimate", "--model", PACKAGE, "--image", IMAGE, "--camera", CAMERA, "--json", "-",
        ],
        None,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("cpu (fallback; tensorrt unavailable: "),
        "{stderr}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    // The pose table comes first (its lines hold brackets too); the JSON array starts a line.
    let json_start = stdout.find("\n[").expect("a JSON array on stdout") + 1;
    let frames: serde_json::Value = serde_json::from_str(&stdout[json_start..]).unwrap();
    let backend = frames[0]["backend"].as_str().unwrap();
    assert!(
        backend.contains("seg: onnxruntime cpu fp32 (fallback; unavailable: tensorrt, cuda)"),
        "{backend}"
    );
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn required_tensorrt_on_a_cpu_library_fails_naming_it() {
    for provider in ["tensorrt", "cuda"] {
        let out = sccn_jetson(
            &[
                "--require-provider",
                provider,
                "estimate",
                "--model",
                PACKAGE,
                "--image",
                IMAGE,
            ],
            None,
        );
        assert_eq!(out.status.code(), Some(1));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(&format!(
                "execution provider {provider} is required (--require-provider {provider})"
            )),
            "{stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

#[test]
fn missing_library_is_a_clear_error() {
    // Needs no ONNX Runtime: the path is checked before loading.
    let out = sccn_jetson(
        &[
            "--ort-lib",
            "/nonexistent/libonnxruntime.so",
            "bench",
            "--model",
            PACKAGE,
            "--image",
            IMAGE,
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("ONNX Runtime library `/nonexistent/libonnxruntime.so` does not exist"),
        "{stderr}"
    );
}

/// `stream --stdin` on PACKAGE with the sample camera, `extra` arguments and `input` on stdin.
fn stream_stdin(extra: &[&str], input: &str) -> Output {
    let mut args = vec![
        "--quiet-providers",
        "stream",
        "--model",
        PACKAGE,
        "--stdin",
        "--camera",
        CAMERA,
    ];
    args.extend_from_slice(extra);
    sccn_jetson(&args, Some(input))
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn stream_from_stdin_writes_one_line_per_frame() {
    let input = format!("{IMAGE}\nfixtures/lmo-sample/missing.png\n{IMAGE}\n");
    let out = stream_stdin(&["--warm-up", "1"], &input);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("ready"), "{stderr}");
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0]["image"], IMAGE);
    assert!(lines[0]["backend"].as_str().unwrap().contains("cpu"));
    assert!(!lines[0]["objects"].as_array().unwrap().is_empty());
    assert!(lines[1]["error"].as_str().unwrap().contains("missing.png"));
    // Same frame, same bits: the third line's poses equal the first's.
    assert_eq!(lines[0]["objects"], lines[2]["objects"]);

    // The frame's detections (4 of the test package's ape on the sample) on two instance threads,
    // each with its own ORT session, and then with both threads pinned to one CPU (Linux): the
    // same poses as on one.
    let one_frame = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec!["--warm-up", "0", "--instance-threads", "2"];
        args.extend_from_slice(extra);
        let out = stream_stdin(&args, &format!("{IMAGE}\n"));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{extra:?}: {stderr}");
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap()
    };
    assert_eq!(one_frame(&[])["objects"], lines[0]["objects"]);
    if cfg!(target_os = "linux") {
        let status = std::fs::read_to_string("/proc/self/status").unwrap();
        let cpu: String = status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .unwrap()
            .trim()
            .chars()
            .take_while(char::is_ascii_digit)
            .collect();
        assert_eq!(
            one_frame(&["--pin-cpus", &cpu])["objects"],
            lines[0]["objects"]
        );
    }
}

/// `sccn-jetson stream --dir` over copies of the sample named `names` (plus a non-image file)
/// with `extra` arguments; asserts success and returns the JSON lines.
fn stream_dir(tag: &str, names: &[&str], extra: &[&str]) -> Vec<serde_json::Value> {
    let dir = std::env::temp_dir().join(format!("sccn-jetson-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for name in names {
        std::fs::copy(root().join(IMAGE), dir.join(name)).unwrap();
    }
    std::fs::write(dir.join("notes.txt"), "not an image").unwrap();
    let mut args = vec![
        "--quiet-providers",
        "stream",
        "--model",
        PACKAGE,
        "--dir",
        dir.to_str().unwrap(),
        "--warm-up",
        "0",
    ];
    args.extend_from_slice(extra);
    let out = sccn_jetson(&args, None);
    std::fs::remove_dir_all(&dir).unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn stream_from_a_directory_reads_images_in_name_order() {
    let lines = stream_dir("stream", &["b.png", "a.png"], &[]);
    let images: Vec<String> = lines
        .iter()
        .map(|v| {
            assert!(v.get("error").is_none(), "{v}");
            v["image"].as_str().unwrap().to_string()
        })
        .collect();
    assert_eq!(images.len(), 2);
    assert!(images[0].ends_with("a.png") && images[1].ends_with("b.png"));
}

#[test]
#[cfg_attr(
    not(have_ort),
    ignore = "needs ONNX Runtime: ORT_DYLIB_PATH was unset at build time"
)]
fn stream_latest_runs_the_newest_image_and_reports_the_older_ones_skipped() {
    let lines = stream_dir("latest", &["c.png", "a.png", "b.png"], &["--latest"]);
    assert_eq!(lines.len(), 3, "{lines:?}");
    for (line, name) in lines[..2].iter().zip(["a.png", "b.png"]) {
        assert!(line["image"].as_str().unwrap().ends_with(name), "{line}");
        assert_eq!(line["skipped"], "a newer image was waiting");
        assert!(line.get("objects").is_none(), "{line}");
    }
    assert!(lines[2]["image"].as_str().unwrap().ends_with("c.png"));
    assert!(!lines[2]["objects"].as_array().unwrap().is_empty());
    // --latest and --follow are for a directory: with --stdin they are refused.
    for flag in ["--latest", "--follow"] {
        let out = sccn_jetson(&["stream", "--model", PACKAGE, "--stdin", flag], Some(""));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{flag}");
        assert!(stderr.contains("with --dir"), "{flag}: {stderr}");
    }
}
