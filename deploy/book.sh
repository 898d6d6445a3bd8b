#!/usr/bin/env bash
# Build the documentation book (docs/book, mdBook) into docs/book/build, installing the pinned
# mdbook if it is missing. A page missing from SUMMARY.md's files fails the build
# (`create-missing = false`); the test command runs this.
set -euo pipefail
cd "$(dirname "$0")/.."

MDBOOK_VERSION=0.4.52
if ! command -v mdbook >/dev/null || [ "$(mdbook --version)" != "mdbook v$MDBOOK_VERSION" ]; then
    echo "book.sh: installing mdbook $MDBOOK_VERSION" >&2
    cargo install --locked mdbook --version "$MDBOOK_VERSION" --no-default-features --features search
fi
mdbook build docs/book
