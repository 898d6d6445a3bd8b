#!/usr/bin/env bash
# Set-up for a fresh Debian 12 machine with the Rust toolchain. Idempotent: it checks the
# toolchain, then installs from Debian's packages only what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { printf 'setup: %s\n' "$*" >&2; }

if ! command -v cargo >/dev/null 2>&1; then
    say "cargo not found: install the Rust toolchain (https://rustup.rs) and re-run"
    exit 1
fi
say "$(cargo --version)"

# Debian packages the build needs: a C/C++ toolchain (torch-sys builds a C++ shim), libtorch
# 1.13 for tch, OpenBLAS (libtorch otherwise runs on the reference BLAS, about 4x slower), and
# iproute2 (`ip`, `ss`) for the multi-host test, which joins two network namespaces, and
# Python with venv for the tests' virtual environment (TensorBoard's reader).
PACKAGES=(gcc g++ libc6-dev libtorch-dev libopenblas0-pthread iproute2 python3 python3-venv)

missing=()
for p in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
    SUDO=""
    if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
    say "installing ${missing[*]}"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
else
    say "system packages present"
fi

# The tests' Python packages, in a virtual environment under target/ (never the system's):
# TensorBoard, whose own reader must load the event files a run writes.
VENV=target/py
PY_PACKAGES=(tensorboard==2.18.0)
if ! "$VENV/bin/python" -c "import tensorboard" >/dev/null 2>&1; then
    say "making $VENV with ${PY_PACKAGES[*]}"
    /usr/bin/env python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q --disable-pip-version-check "${PY_PACKAGES[@]}"
else
    say "python packages present ($VENV)"
fi
