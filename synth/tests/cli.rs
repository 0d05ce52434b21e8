//! The `sccn-synth` binary on a tiny input (a cube, a generated background photo, a 160 x 120
//! camera): it writes the dataset, and `--no-avx2` (the baseline code path) writes the same
//! bytes as the default run (the AVX2 path where the CPU has it).
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use sccn_synth::mesh::Mesh;

fn tiny_inputs(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let models = dir.join("models");
    let photos = dir.join("photos");
    fs::create_dir_all(&models).unwrap();
    fs::create_dir_all(&photos).unwrap();
    let cube = Mesh::cube(60.0, [0.6, 0.4, 0.2]);
    fs::write(models.join("obj_000001.ply"), cube.to_ascii_ply()).unwrap();
    fs::write(
        models.join("models_info.json"),
        r#"{"1": {"diameter": 103.923, "min_x": -30.0, "min_y": -30.0, "min_z": -30.0, "size_x": 60.0, "size_y": 60.0, "size_z": 60.0}}"#,
    )
    .unwrap();
    let photo = image::RgbImage::from_fn(96, 64, |u, v| {
        image::Rgb([(u * 2) as u8, (v * 3) as u8, ((u ^ v) * 5) as u8])
    });
    photo.save(photos.join("gradient.png")).unwrap();
    let camera = dir.join("camera.json");
    fs::write(
        &camera,
        r#"{"cx": 80.5, "cy": 60.25, "depth_scale": 1.0, "fx": 143.1, "fy": 143.4, "height": 120, "width": 160}"#,
    )
    .unwrap();
    (models, photos, camera)
}

fn files(root: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn no_avx2_writes_the_same_dataset() {
    let dir = std::env::temp_dir().join(format!("sccn-synth-cli-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    let (models, photos, camera) = tiny_inputs(&dir);
    let mut runs = Vec::new();
    for extra in [None, Some("--no-avx2")] {
        let out = dir.join(if extra.is_some() { "baseline" } else { "auto" });
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_sccn-synth"));
        cmd.arg("--models")
            .arg(&models)
            .arg("--backgrounds")
            .arg(&photos)
            .arg("--camera")
            .arg(&camera)
            .arg("--out")
            .arg(&out)
            .args([
                "--scenes",
                "1",
                "--per-scene",
                "12",
                "--seed",
                "4",
                "--quiet",
            ]);
        cmd.args(extra);
        let st = cmd.output().expect("run sccn-synth");
        assert!(
            st.status.success(),
            "{}",
            String::from_utf8_lossy(&st.stderr)
        );
        runs.push(files(&out));
    }
    let rgb = runs[0]
        .iter()
        .filter(|(p, _)| p.starts_with("train_synth/000000/rgb"))
        .count();
    assert_eq!(rgb, 12);
    assert_eq!(runs[0].len(), runs[1].len());
    for (a, b) in runs[0].iter().zip(&runs[1]) {
        assert_eq!(a.0, b.0);
        assert!(a.1 == b.1, "{} differs with --no-avx2", a.0.display());
    }
    let _ = fs::remove_dir_all(&dir);
}
