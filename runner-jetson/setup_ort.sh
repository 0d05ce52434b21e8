#!/usr/bin/env bash
# Installs the PyPI onnxruntime wheel (CPU build) into a Python venv and prints the path of its
# libonnxruntime.so.1.x, for ORT_DYLIB_PATH. Idempotent: an existing venv with the right version
# is reused and nothing is downloaded.
#
#   usage: runner-jetson/setup_ort.sh [VENV]      (default: ${SCCN_VENV:-$HOME/.cache/sccn/venv})
#   export ORT_DYLIB_PATH="$(runner-jetson/setup_ort.sh)"
#
# Progress goes to stderr; stdout is only the library path.
set -euo pipefail

ORT_VERSION="${SCCN_ORT_VERSION:-1.32.0}"
VENV="${1:-${SCCN_VENV:-$HOME/.cache/sccn/venv}}"
PYTHON="${PYTHON:-python3}"

if [ ! -x "$VENV/bin/python" ]; then
    echo "setup_ort: creating venv $VENV" >&2
    "$PYTHON" -m venv "$VENV" >&2
fi

have="$("$VENV/bin/python" -c 'import onnxruntime; print(onnxruntime.__version__)' 2>/dev/null || true)"
if [ "$have" != "$ORT_VERSION" ]; then
    echo "setup_ort: installing onnxruntime==$ORT_VERSION into $VENV (had: ${have:-none})" >&2
    "$VENV/bin/python" -m pip install --no-cache-dir --quiet "onnxruntime==$ORT_VERSION" >&2
fi

lib="$("$VENV/bin/python" - <<'PY'
import glob, os, onnxruntime
capi = os.path.join(os.path.dirname(onnxruntime.__file__), "capi")
libs = sorted(glob.glob(os.path.join(capi, "libonnxruntime.so.*")))
print(libs[-1] if libs else "")
PY
)"
if [ -z "$lib" ] || [ ! -f "$lib" ]; then
    echo "setup_ort: no libonnxruntime.so.* in the onnxruntime package of $VENV" >&2
    exit 1
fi
echo "$lib"
