#!/usr/bin/env bash
# The test command: set-up, build the binaries the end-to-end tests spawn, run every test,
# then the format and lint gates. Run from anywhere inside the repository.
set -euo pipefail
cd "$(dirname "$0")/.."
./deploy/setup.sh
cargo build --workspace --bins
cargo test --workspace
cargo fmt --check
cargo clippy --all-targets -- -D warnings
