#!/usr/bin/env bash
# Builds the Python module `sccn` (this directory) with maturin and installs the wheel into a
# venv: $SCCN_VENV, default $HOME/.cache/sccn/venv (the training venv, training/setup_venv.sh).
#   bindings/python/build.sh            dev profile (the main workspace's: dependencies at -O2)
#   bindings/python/build.sh --release  release profile (for bench.py)
# The build goes into the main workspace's target dir (same profiles, see Cargo.toml), so a
# tract already compiled there by cargo is reused. Prints the wheel's path.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
venv="${SCCN_VENV:-$HOME/.cache/sccn/venv}"
profile=()
if [ "${1:-}" = "--release" ]; then
    profile=(--release)
fi
if ! "$venv/bin/python" -c 'import maturin' >/dev/null 2>&1; then
    "$venv/bin/pip" install --disable-pip-version-check --no-cache-dir -q \
        "$(grep '^maturin==' "$repo/training/requirements.txt")"
fi
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$repo/target}"
wheels="$CARGO_TARGET_DIR/wheels/sccn"
rm -f "$wheels"/sccn-*.whl
PYO3_PYTHON="$venv/bin/python" "$venv/bin/maturin" build -q --locked "${profile[@]}" \
    -m "$here/Cargo.toml" -i "$venv/bin/python" -o "$wheels" >&2
"$venv/bin/pip" install --disable-pip-version-check -q --force-reinstall --no-deps "$wheels"/sccn-*.whl
"$venv/bin/python" -c 'import sccn' >&2
ls "$wheels"/sccn-*.whl
