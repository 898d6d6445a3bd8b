#!/usr/bin/env bash
# Dependency checks, offline: `cargo deny check` (licences, sources, bans, known advisories;
# deny.toml) over Cargo.lock as committed. The advisory database is a local copy:
#   BODYGUARD_ADVISORY_DB=DIR   a plain copy of the RustSec advisory-db repository's files
#                               (default: ../shared/advisory-db beside the project, if there)
#   deploy/deps.sh --fetch      a fresh database, cloned by cargo-deny itself (needs network)
# Installs the pinned cargo-deny if missing. Run from anywhere inside the repository.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { printf 'deps: %s\n' "$*" >&2; }

CARGO_DENY_VERSION=0.22.3
fetch=""
case "${1:-}" in
    --fetch) fetch=yes ;;
    "") ;;
    *)
        say "unknown argument '$1' (expected nothing or --fetch)"
        exit 2
        ;;
esac

have="$(cargo deny --version 2>/dev/null || true)"
if [ "$have" != "cargo-deny $CARGO_DENY_VERSION" ]; then
    say "installing cargo-deny $CARGO_DENY_VERSION (found: ${have:-none})"
    cargo install --quiet --locked "cargo-deny@$CARGO_DENY_VERSION"
fi

# cargo-deny keeps each database in DB_PATH/<name>-<hash of its URL> (deny.toml's db-path and
# db-urls) and reads its age from git: a snapshot is laid out there as a one-commit repository
# dated by its SNAPSHOT.md, so the staleness check sees the snapshot's real age.
DBS=target/advisory-dbs
DB="$DBS/advisory-db-3157b0e258782691"
if [ -n "$fetch" ]; then
    rm -rf "$DB"
    say "fetching a fresh advisory database"
    cargo deny --locked check
    exit 0
fi
SRC="${BODYGUARD_ADVISORY_DB:-../shared/advisory-db}"
if [ ! -d "$SRC/crates" ]; then
    say "no advisory database at $SRC (expected its crates/ folder): give BODYGUARD_ADVISORY_DB=DIR, or run deploy/deps.sh --fetch where the network reaches it"
    exit 1
fi
date="$(grep -oE '\(20[0-9]{2}-[0-9]{2}-[0-9]{2}\)' "$SRC/SNAPSHOT.md" 2>/dev/null | head -1 | tr -d '()' || true)"
date="${date:-$(date -u +%F)}"
stamp="$DBS/.snapshot"
want="$(cd "$SRC" && pwd) $date $(find "$SRC/crates" -type f | wc -l)"
if [ ! -d "$DB/.git" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    rm -rf "$DB"
    mkdir -p "$DB"
    cp -r "$SRC/crates" "$DB/"
    [ -d "$SRC/rust" ] && cp -r "$SRC/rust" "$DB/"
    for f in README.md LICENSE.txt support.toml; do
        [ -f "$SRC/$f" ] && cp "$SRC/$f" "$DB/"
    done
    (
        cd "$DB"
        git init -q -b main
        git add -A
        GIT_AUTHOR_DATE="${date}T00:00:00Z" GIT_COMMITTER_DATE="${date}T00:00:00Z" \
            git -c user.name=snapshot -c user.email=snapshot@localhost \
            commit -q -m "advisory-db snapshot of $date"
    )
    printf '%s\n' "$want" >"$stamp"
fi
say "advisory database: snapshot of $date from $SRC"
# Offline means the advisory database; the crates of Cargo.lock (every platform's, which
# cargo-deny's `cargo metadata` reads) come from the registry as the build's do.
cargo fetch --locked --quiet
cargo deny --locked --offline check
