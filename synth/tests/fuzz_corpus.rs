//! Replays every file of the OBJ fuzz corpus (`fuzz/corpus/obj/`) through the fuzzer's own
//! target (`fuzz/src/obj_target.rs`), so that `cargo test` catches a regression without a
//! fuzzer (the other targets replay in `app/tests/fuzz_corpus.rs`).

#![allow(clippy::expect_used, clippy::unwrap_used)]

#[path = "../../fuzz/src/obj_target.rs"]
mod obj_target;

#[test]
fn every_obj_corpus_file_passes_the_target() {
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/obj");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "{} has no file", dir.display());
    for path in files {
        eprintln!("obj: {}", path.display());
        obj_target::obj(&std::fs::read(&path).unwrap());
    }
}
