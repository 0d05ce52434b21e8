//! What the CLI test files share: the workspace root, the `sccn` binary run there, its output as
//! text, and scratch folders.
// Each test file is its own crate and uses a part of this module.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// The workspace root (the binary runs there, so fixture paths are relative to it).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// A fresh scratch folder for the test `tag` of this process.
pub fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sccn-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

/// Runs `sccn args` in the workspace root.
pub fn sccn(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sccn"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("runs")
}

/// Standard output and error as text.
pub fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}
