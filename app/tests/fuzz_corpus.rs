//! Replays every file of the fuzz corpora (`fuzz/corpus/TARGET/`: the seeds and every input a
//! fuzzer found that once failed) through its target, so that `cargo test` on the stable
//! toolchain catches a regression without a fuzzer. The targets are the fuzzers' own code
//! (`fuzz/src/app_targets.rs`); the OBJ target replays in `synth/tests/fuzz_corpus.rs`.

#![allow(clippy::expect_used, clippy::unwrap_used)]

#[path = "../../fuzz/src/app_targets.rs"]
mod app_targets;

use std::path::PathBuf;

fn corpus_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus")
}

/// The files of one target's corpus, in name order; a missing or empty corpus fails.
fn corpus(name: &str) -> Vec<PathBuf> {
    let dir = corpus_root().join(name);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "{} has no file", dir.display());
    files
}

#[test]
fn every_corpus_file_passes_its_target() {
    for (name, target) in app_targets::TARGETS {
        for path in corpus(name) {
            // Printed (and shown) when the target panics on this file.
            eprintln!("{name}: {}", path.display());
            target(&std::fs::read(&path).unwrap());
        }
    }
}

#[test]
fn every_corpus_has_a_target() {
    let known: Vec<&str> = app_targets::TARGETS
        .iter()
        .map(|(n, _)| *n)
        .chain(["obj"])
        .collect();
    for entry in std::fs::read_dir(corpus_root()).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        assert!(
            known.contains(&name.as_str()),
            "corpus {name} has no target"
        );
    }
}
