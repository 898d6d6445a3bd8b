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
# TensorBoard, whose own reader must load the event files a run writes; PettingZoo, Gymnasium
# and NumPy, which the Python package (python/, `bodyguard_env`) is tested against; maturin,
# which builds it. Pinned, so every machine tests against the same versions.
VENV=target/py
PY_PACKAGES=(tensorboard==2.18.0 numpy==2.4.6 gymnasium==1.4.0 pettingzoo==1.28.0 maturin==1.16.0)
if [ ! -x "$VENV/bin/python" ]; then
    say "making $VENV"
    /usr/bin/env python3 -m venv "$VENV"
fi
# `pip freeze` lists what is installed as name==version: install only what is not there.
installed="$("$VENV/bin/python" -m pip freeze --disable-pip-version-check 2>/dev/null | tr 'A-Z_' 'a-z-')"
want=()
for p in "${PY_PACKAGES[@]}"; do
    grep -qx "$(printf '%s' "$p" | tr 'A-Z_' 'a-z-')" <<<"$installed" || want+=("$p")
done
if ((${#want[@]})); then
    say "installing ${want[*]} into $VENV"
    "$VENV/bin/pip" install -q --disable-pip-version-check "${want[@]}"
else
    say "python packages present ($VENV)"
fi

# The Python package itself, built by maturin (release) into the same environment as an
# editable install: python/bodyguard_env/ plus the compiled bodyguard_env/_core*.so. Rebuilt
# when a Rust source, manifest or the lock file it is built from is newer than the last build
# (a no-op build would still cost cargo's and pip's start-up), or when the one installed is not
# maturin's release build. BODYGUARD_PY_PACKAGE=skip leaves it out: the test command installs
# the extension its own debug build compiles (deploy/python-develop.sh) instead of compiling
# every dependency a second time.
case "${BODYGUARD_PY_PACKAGE:-build}" in
    build) ;;
    skip)
        say "python package left to the caller (BODYGUARD_PY_PACKAGE=skip)"
        exit 0
        ;;
    *)
        say "BODYGUARD_PY_PACKAGE must be build or skip, not '$BODYGUARD_PY_PACKAGE'"
        exit 2
        ;;
esac
STAMP="$VENV/.bodyguard_env.stamp"
stale=""
if [ ! -f "$STAMP" ] || ! "$VENV/bin/python" -c "import bodyguard_env" >/dev/null 2>&1; then
    stale=yes
elif [ -n "$(find python actor shared Cargo.toml Cargo.lock -newer "$STAMP" \
        \( -name '*.rs' -o -name '*.toml' -o -name Cargo.lock \) -print -quit)" ]; then
    stale=yes
elif [ -s "$STAMP" ]; then
    stale=yes # deploy/python-develop.sh's debug build (maturin's stamp is empty)
fi
if [ -n "$stale" ]; then
    say "building the Python package (maturin develop --release) into $VENV"
    : >"$STAMP.new" # before the build, so a source saved during it is newer than the stamp
    log="$VENV/maturin.log"
    if ! VIRTUAL_ENV="$PWD/$VENV" "$VENV/bin/maturin" develop --release -m python/Cargo.toml \
        >"$log" 2>&1; then
        cat "$log" >&2
        say "building the Python package failed (log: $log)"
        exit 1
    fi
    mv "$STAMP.new" "$STAMP"
else
    say "python package bodyguard_env up to date ($VENV)"
fi
