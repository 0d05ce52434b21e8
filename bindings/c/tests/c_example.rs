//! The C ABI from C: `examples/estimate.c` compiled with `cc` against `include/sccn.h` and
//! `libsccn.so`, run on the LM-O sample frame with the shipped package; its poses must be the
//! bits of `sccn estimate --json` with the same package, camera and flags. Also: the header
//! declares what the library exports, with the Rust struct layouts, and a bad package gives the
//! CLI's message.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use clap::Parser;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Where cargo put `libsccn.so` for this test (the test binary's own directory, `deps/`).
fn lib_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    exe.parent().expect("deps dir").to_path_buf()
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sccn-capi-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

/// Compiles C sources against the header and the shared library; returns the executable.
fn compile(sources: &[&Path], out: &Path) -> PathBuf {
    let lib = lib_dir();
    assert!(
        lib.join("libsccn.so").exists(),
        "no libsccn.so in {}",
        lib.display()
    );
    let o = Command::new(std::env::var("CC").unwrap_or_else(|_| "cc".into()))
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-O1"])
        .arg("-I")
        .arg(crate_dir().join("include"))
        .args(sources)
        .arg("-L")
        .arg(&lib)
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .args(["-lsccn", "-o"])
        .arg(out)
        .output()
        .expect("cc runs");
    assert!(
        o.status.success(),
        "cc failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    out.to_path_buf()
}

fn run(exe: &Path, args: &[&Path]) -> Output {
    Command::new(exe)
        .args(args)
        .current_dir(root())
        .output()
        .expect("example runs")
}

/// The sample frame as a binary PPM (the example reads PPM; the CLI reads the PNG).
fn sample_ppm(dir: &Path) -> PathBuf {
    let rgb = sccn_app::imageio::load_rgb(&root().join("fixtures/lmo-sample/rgb/000038.png"))
        .expect("sample frame");
    let mut bytes = format!("P6\n{} {}\n255\n", rgb.width, rgb.height).into_bytes();
    bytes.extend_from_slice(&rgb.data);
    let p = dir.join("frame.ppm");
    std::fs::write(&p, bytes).unwrap();
    p
}

/// The host binary's command line (runner-host/src/main.rs), run in this process: the CLI's
/// own argument parsing and `estimate`, without a second process to locate.
#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    backend: sccn_host::TractOptions,
    #[command(subcommand)]
    command: sccn_app::cli::Command,
}

fn cli_json(args: &[&str], json: &Path) -> serde_json::Value {
    let mut argv = vec!["sccn"];
    argv.extend_from_slice(args);
    let json_arg = json.to_str().unwrap();
    argv.extend_from_slice(&["--json", json_arg]);
    let cli = Cli::try_parse_from(&argv).expect("CLI arguments");
    let provider = sccn_host::TractProvider::new(&cli.backend);
    sccn_app::cli::run(&provider, &cli.command).expect("sccn estimate");
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

#[test]
fn example_gives_the_clis_pose_bits_on_the_sample_frame() {
    let d = tmp("example");
    let exe = compile(
        &[&crate_dir().join("examples/estimate.c")],
        &d.join("estimate"),
    );
    let frame = sample_ppm(&d);
    let model = root().join("models/lmo");
    let camera = root().join("fixtures/lmo-sample/camera.json");
    let o = run(&exe, &[&model, &camera, &frame]);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );

    let png = root().join("fixtures/lmo-sample/rgb/000038.png");
    let v = cli_json(
        &[
            "estimate",
            "--model",
            model.to_str().unwrap(),
            "--image",
            png.to_str().unwrap(),
            "--camera",
            camera.to_str().unwrap(),
        ],
        &d.join("cli.json"),
    );
    // The CLI's report as the example's lines, with every float as its bits.
    let bits = |x: f64| format!("{:016x}", x.to_bits());
    let mut expected = Vec::new();
    for obj in v[0]["objects"].as_array().unwrap() {
        let (id, name) = (
            obj["obj_id"].as_u64().unwrap(),
            obj["name"].as_str().unwrap(),
        );
        if !obj["present"].as_bool().unwrap() {
            expected.push(format!("obj {id} {name} absent"));
            continue;
        }
        for p in obj["poses"].as_array().unwrap() {
            let b: Vec<String> = p["box_xywh"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.to_string())
                .collect();
            let mut line = format!(
                "obj {id} {name} score {} inliers {} points {} box {} R",
                bits(p["score"].as_f64().unwrap()),
                p["inliers"],
                p["points"],
                b.join(" ")
            );
            for x in p["R"].as_array().unwrap() {
                line += &format!(" {}", bits(x.as_f64().unwrap()));
            }
            line += " t";
            for x in p["t"].as_array().unwrap() {
                line += &format!(" {}", bits(x.as_f64().unwrap()));
            }
            expected.push(line);
        }
        for f in obj["failed"].as_array().unwrap() {
            expected.push(format!(
                "obj {id} {name} no pose: {}",
                f["reason"].as_str().unwrap()
            ));
        }
    }
    // The example prints %.17g (exact); its score, R and t fields read back as bits.
    let got: Vec<String> = stdout
        .lines()
        .map(|l| {
            let w: Vec<&str> = l.split(' ').collect();
            if w.get(3) != Some(&"score") {
                return l.to_string();
            }
            let float = [4usize, 15, 16, 17, 18, 19, 20, 21, 22, 23, 25, 26, 27];
            w.iter()
                .enumerate()
                .map(|(i, t)| {
                    if float.contains(&i) {
                        bits(t.parse::<f64>().expect("a number"))
                    } else {
                        (*t).to_string()
                    }
                })
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    assert!(
        expected.iter().any(|l| l.contains(" R ")),
        "the sample frame gives poses: {expected:?}"
    );
    assert_eq!(got, expected, "example output:\n{stdout}");
}

#[test]
fn example_reports_a_bad_package_with_the_clis_message() {
    let d = tmp("badpkg");
    let exe = compile(
        &[&crate_dir().join("examples/estimate.c")],
        &d.join("estimate"),
    );
    let frame = sample_ppm(&d);
    let missing = d.join("no-package");
    let camera = root().join("fixtures/lmo-sample/camera.json");
    let o = run(&exe, &[&missing, &camera, &frame]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let manifest = missing.join("manifest.json");
    assert!(
        err.starts_with(&format!("error: cannot read {}", manifest.display())),
        "{err}"
    );
}

/// Every exported function and constant of src/lib.rs is in the header, and the header's
/// structs have the Rust layouts (a C program prints sizeof / offsetof of each field). Where
/// cbindgen is installed the header must also be exactly what it generates.
#[test]
fn header_matches_the_library() {
    let header = std::fs::read_to_string(crate_dir().join("include/sccn.h")).unwrap();
    let src = std::fs::read_to_string(crate_dir().join("src/lib.rs")).unwrap();
    let mut exported = 0;
    for line in src.lines() {
        let l = line.trim_start();
        if let Some(rest) = l
            .strip_prefix("pub extern \"C\" fn ")
            .or_else(|| l.strip_prefix("pub unsafe extern \"C\" fn "))
        {
            let name = rest.split('(').next().unwrap();
            let declared = header
                .lines()
                .any(|h| !h.trim_start().starts_with("//") && h.contains(&format!("{name}(")));
            assert!(declared, "header lacks {name}");
            exported += 1;
        }
        if let Some(rest) = l.strip_prefix("pub const SCCN_") {
            let (name, value) = rest.split_once(": u32 = ").unwrap();
            let value = value.trim_end_matches(';');
            assert!(
                header.contains(&format!("#define SCCN_{name} {value}\n")),
                "header lacks SCCN_{name} = {value}"
            );
        }
    }
    assert!(exported >= 8, "{exported} exported functions found");

    let d = tmp("layout");
    let c = d.join("layout.c");
    let fields_r = [
        "obj_id", "present", "has_pose", "r", "t", "score", "inliers", "points", "rms_px",
        "box_xywh", "name", "reason",
    ];
    let fields_o = [
        "threads",
        "precision",
        "kernels",
        "instance_threads",
        "objects",
        "objects_len",
    ];
    let mut prog = String::from(
        "#include <stdio.h>\n#include <stddef.h>\n#include \"sccn.h\"\nint main(void) {\n",
    );
    prog += "printf(\"%zu %zu\\n\", sizeof(SccnResult), sizeof(SccnOptions));\n";
    for f in fields_r {
        prog += &format!("printf(\"%zu\\n\", offsetof(SccnResult, {f}));\n");
    }
    for f in fields_o {
        prog += &format!("printf(\"%zu\\n\", offsetof(SccnOptions, {f}));\n");
    }
    prog += "return 0;\n}\n";
    std::fs::write(&c, prog).unwrap();
    let exe = compile(&[&c], &d.join("layout"));
    let o = run(&exe, &[]);
    assert!(o.status.success());
    use std::mem::{offset_of, size_of};
    type R = sccn::SccnResult;
    type O = sccn::SccnOptions;
    let want = [
        format!("{} {}", size_of::<R>(), size_of::<O>()),
        offset_of!(R, obj_id).to_string(),
        offset_of!(R, present).to_string(),
        offset_of!(R, has_pose).to_string(),
        offset_of!(R, r).to_string(),
        offset_of!(R, t).to_string(),
        offset_of!(R, score).to_string(),
        offset_of!(R, inliers).to_string(),
        offset_of!(R, points).to_string(),
        offset_of!(R, rms_px).to_string(),
        offset_of!(R, box_xywh).to_string(),
        offset_of!(R, name).to_string(),
        offset_of!(R, reason).to_string(),
        offset_of!(O, threads).to_string(),
        offset_of!(O, precision).to_string(),
        offset_of!(O, kernels).to_string(),
        offset_of!(O, instance_threads).to_string(),
        offset_of!(O, objects).to_string(),
        offset_of!(O, objects_len).to_string(),
    ];
    let got: Vec<String> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(str::to_string)
        .collect();
    assert_eq!(got, want);

    // The exact check needs cbindgen (cargo install cbindgen); without it the checks above stand.
    let generated = Command::new("cbindgen")
        .arg("--config")
        .arg(crate_dir().join("cbindgen.toml"))
        .arg(crate_dir())
        .output();
    match generated {
        Ok(g) if g.status.success() => assert!(
            String::from_utf8_lossy(&g.stdout) == header,
            "include/sccn.h is stale: regenerate it (bindings/c/cbindgen.toml)"
        ),
        Ok(g) => panic!("cbindgen failed: {}", String::from_utf8_lossy(&g.stderr)),
        Err(_) => eprintln!("cbindgen not installed: header compared by declarations only"),
    }
}
