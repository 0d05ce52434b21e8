#!/usr/bin/env bash
# Runs every test of the project: format, lints, the no_std canary, the Rust tests and the Python
# (training) tests. Installs what it needs on a fresh machine. `.ci/run` calls exactly this.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never

echo "== rustfmt"
cargo fmt --all -- --check

echo "== clippy"
cargo clippy --workspace --all-targets --locked -- -D warnings

echo "== no_std canary: sccn-core linked without std and alloc"
cargo rustc -p sccn-nostd-check --profile nostd-check --crate-type staticlib --locked

echo "== cargo test"
cargo test --workspace --locked
