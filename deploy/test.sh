#!/usr/bin/env bash
# The test command: set-up, the format gate, the dependency checks, then one debug build of
# the workspace that is also the lint gate, the Python package from that build, and every
# test. `--locked`: the committed Cargo.lock is what is built and tested. Run from anywhere
# inside the repository.
# Each phase's wall time goes to stderr, so a slow CI log says where its time went.
set -euo pipefail
cd "$(dirname "$0")/.."

start=$SECONDS
phase() {
    local name=$1 t=$SECONDS
    shift
    "$@"
    printf 'test.sh: %s took %ss (%ss so far)\n' "$name" $((SECONDS - t)) $((SECONDS - start)) >&2
}

# System packages and the test venv; the Python extension comes from the build below.
phase set-up env BODYGUARD_PY_PACKAGE=skip ./deploy/setup.sh
phase fmt cargo fmt --check
# Licences, sources, bans and known advisories of Cargo.lock, offline (deny.toml; installs the
# pinned cargo-deny if missing).
phase deps ./deploy/deps.sh
# The documentation book (installs the pinned mdbook if missing).
phase book ./deploy/book.sh

# Clippy is the workspace crates' compiler for the build and the tests, set up as `cargo
# clippy` sets it up for `cargo check`: the lints and `-D warnings` of `cargo clippy
# --all-targets -- -D warnings` (lib, bins, tests and examples all compile below), without
# type-checking every dependency a second time, which cost a quarter of a cold CI run.
driver="$(rustc --print sysroot)/bin/clippy-driver"
if [ ! -x "$driver" ]; then
    echo "test.sh: $driver not found: rustup component add clippy" >&2
    exit 1
fi
export RUSTC_WORKSPACE_WRAPPER="$driver"
export CLIPPY_ARGS="-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__"
# The Python crate's cdylib is built as an extension module for the venv's Python.
export PYO3_PYTHON="$PWD/target/py/bin/python" PYO3_BUILD_EXTENSION_MODULE=1

phase build+clippy cargo build --locked --workspace --lib --bins
phase python-package ./deploy/python-develop.sh target/debug/lib_core.so
phase test cargo test --locked --workspace
