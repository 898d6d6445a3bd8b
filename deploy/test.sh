#!/usr/bin/env bash
# The test command: set-up, the format and lint gates (first: they fail in a minute, not after
# the suite), build the binaries the end-to-end tests spawn, run every test. `--locked`: the
# committed Cargo.lock is what is built and tested. Run from anywhere inside the repository.
set -euo pipefail
cd "$(dirname "$0")/.."
./deploy/setup.sh
cargo fmt --check
cargo clippy --locked --all-targets -- -D warnings
cargo build --locked --workspace --bins
cargo test --locked --workspace
