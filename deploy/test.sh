#!/usr/bin/env bash
# The test command: set-up, the format and lint gates (first: they fail in a minute, not after
# the suite), build the binaries the end-to-end tests spawn, run every test. `--locked`: the
# committed Cargo.lock is what is built and tested. Run from anywhere inside the repository.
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

# The tests need the Python package to work, not to be fast: its dev build reuses the
# dependencies the debug build below compiles anyway.
phase set-up env BODYGUARD_PY_PROFILE=dev ./deploy/setup.sh
phase fmt cargo fmt --check
phase clippy cargo clippy --locked --all-targets -- -D warnings
phase build cargo build --locked --workspace --bins
phase test cargo test --locked --workspace
