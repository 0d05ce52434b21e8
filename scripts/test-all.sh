#!/usr/bin/env bash
# Runs every test of the project: format, lints, the no_std canary, the Rust tests (with the
# ONNX Runtime CPU library for the Jetson runner's tests; the C ABI's example compiled with cc),
# the core and golden tests once more built for aarch64 and run under qemu-user, the Python module
# sccn against the CLI, and the Python training tests.
# Installs what it needs on a fresh machine (a Python venv with torch, onnxruntime, ...; about
# 3 GB of downloads the first time, reused afterwards). `.ci/run` calls exactly this.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
# Disk: CI machines can have little free space. No incremental caches (a fresh CI build never
# reuses them); debug info is trimmed in Cargo.toml's dev profile.
export CARGO_INCREMENTAL=0
export SCCN_VENV="${SCCN_VENV:-$HOME/.cache/sccn/venv}"

echo "== python venv (training, onnxruntime)"
training/setup_venv.sh
ORT_DYLIB_PATH="$(runner-jetson/setup_ort.sh "$SCCN_VENV")"
export ORT_DYLIB_PATH

echo "== rustfmt"
cargo fmt --all -- --check
cargo fmt --manifest-path bindings/python/Cargo.toml -- --check

echo "== clippy"
cargo clippy --workspace --all-targets --locked -- -D warnings
# The Python module's own workspace (pyo3's build script runs the venv's python).
PYO3_PYTHON="$SCCN_VENV/bin/python" CARGO_TARGET_DIR="$PWD/target" \
  cargo clippy --manifest-path bindings/python/Cargo.toml --all-targets --locked -- -D warnings

echo "== the language bindings link sccn-app without the bench subcommand (its feature \"bench\")"
bindings_features="$(cargo tree -p sccn-capi -p sccn-embed -e features -i sccn-app --locked)"
host_features="$(cargo tree -p sccn-host -e features -i sccn-app --locked)"
if grep -q 'feature "bench"' <<<"$bindings_features" || ! grep -q 'feature "bench"' <<<"$host_features"; then
  echo "expected: sccn-app's bench feature in sccn-host, not in sccn-capi / sccn-embed"; exit 1
fi

echo "== no_std canary: sccn-core linked without std and alloc"
cargo rustc -p sccn-nostd-check --features canary --profile nostd-check --crate-type staticlib --locked

echo "== cargo test"
# Without the no_std canary crate: it turns on sccn-core's `defmt` feature, whose symbol names
# (JSON) break the linker version script of the C ABI's cdylib when features unify; the canary
# has no tests and is built on its own above.
cargo test --workspace --locked --exclude sccn-nostd-check

echo "== sccn-synth golden renders from an AVX2 build (must be the same bytes as the default build)"
if grep -qw avx2 /proc/cpuinfo 2>/dev/null; then
  RUSTFLAGS="-C target-feature=+avx2" CARGO_PROFILE_RELEASE_DEBUG=0 cargo test -p sccn-synth --release --locked \
    --target-dir target/avx2 --test golden_render
else
  echo "this CPU has no AVX2: skipped"
fi

echo "== sccn-core and the golden tests on aarch64 under qemu-user (the Jetson's ISA: the core's NEON"
echo "   and plain paths, which must give the x86_64 SSE2 paths' bits: the committed goldens are the same)"
if scripts/setup_aarch64.sh; then
  CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
  CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu" \
  CARGO_PROFILE_RELEASE_DEBUG=0 cargo test --release --locked -p sccn-core -p sccn-tests \
    --target aarch64-unknown-linux-gnu --target-dir target/aarch64
else
  echo "SKIPPED: the aarch64 toolchain (rustup target, cross gcc, qemu-user) could not be installed here"
fi

echo "== Python module sccn (bindings/python): wheel built with maturin, installed into the venv; pytest"
echo "   against the CLI (the sample frame's pose bits, the error messages, the GIL released)"
bindings/python/build.sh
SCCN_BIN="$PWD/target/debug/sccn" "$SCCN_VENV/bin/python" -m pytest bindings/python/tests -q

echo "== disk used by the build: $(du -sh target 2>/dev/null | cut -f1) (free: $(df -h . | awk 'NR==2 {print $4}'))"

echo "== pytest (training)"
"$SCCN_VENV/bin/python" -m pytest training/tests -q
