#!/usr/bin/env bash
# Makes this x86_64 machine able to build and run aarch64 (Jetson-class) test binaries: the Rust
# target, a cross linker with the aarch64 C library, and qemu-user to run them. Idempotent;
# installs only what is missing (measured here: the rustup target 152 MB on disk; the Debian
# packages a 56 MB download, 267 MB on disk), each step bounded in time so that an unreachable
# mirror cannot stall the test command.
# Exit status 0 when everything is there afterwards, 1 otherwise (the caller decides what then).
set -uo pipefail
export DEBIAN_FRONTEND=noninteractive
ok=1
if ! rustup target list --installed 2>/dev/null | grep -qx aarch64-unknown-linux-gnu; then
    echo "setup_aarch64: rustup target add aarch64-unknown-linux-gnu" >&2
    timeout 300 rustup target add aarch64-unknown-linux-gnu >&2 || ok=0
fi
if ! command -v qemu-aarch64 >/dev/null || ! command -v aarch64-linux-gnu-gcc >/dev/null \
    || [ ! -d /usr/aarch64-linux-gnu/lib ]; then
    sudo=""
    [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null && sudo="sudo -n"
    echo "setup_aarch64: apt-get install qemu-user gcc-aarch64-linux-gnu libc6-dev-arm64-cross" >&2
    pkgs="qemu-user gcc-aarch64-linux-gnu libc6-dev-arm64-cross"
    # shellcheck disable=SC2086
    timeout 600 $sudo apt-get install -y -q $pkgs >&2 \
        || { timeout 300 $sudo apt-get update -q >&2 && timeout 600 $sudo apt-get install -y -q $pkgs >&2; } \
        || ok=0
fi
command -v qemu-aarch64 >/dev/null && command -v aarch64-linux-gnu-gcc >/dev/null || ok=0
[ "$ok" = 1 ]
