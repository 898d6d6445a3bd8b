#!/usr/bin/env bash
# Installs a cargo-built bodyguard_env extension into the test venv (target/py) the way
# `maturin develop` installs one: the compiled module beside the package's Python sources
# (python/bodyguard_env/_core<EXT_SUFFIX>) and a .pth file that puts python/ on the venv's
# path. The test command uses it for the extension its debug build compiles with the rest of
# the workspace (same dependencies, same features), so the tests need no second build of them.
#
#   deploy/python-develop.sh target/debug/lib_core.so
#
# The library must be built for this venv's Python as an extension module:
# PYO3_PYTHON=target/py/bin/python PYO3_BUILD_EXTENSION_MODULE=1 (deploy/test.sh sets both).
# `./deploy/setup.sh` (maturin, release) replaces it with an optimised build when next run.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { printf 'python-develop: %s\n' "$*" >&2; }

so="${1:-}"
VENV=target/py
if [ -z "$so" ] || [ $# -ne 1 ]; then
    say "usage: deploy/python-develop.sh PATH/TO/lib_core.so"
    exit 2
fi
if [ ! -x "$VENV/bin/python" ]; then
    say "$VENV has no Python: run ./deploy/setup.sh first"
    exit 1
fi
if [ ! -f "$so" ]; then
    say "$so not found: build it with cargo build -p bodyguard-python --lib"
    exit 1
fi

py="$VENV/bin/python"
suffix="$("$py" -c 'import sysconfig; print(sysconfig.get_config_var("EXT_SUFFIX"))')"
site="$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
dest="python/bodyguard_env/_core$suffix"
# A rename, not a copy over the old file: a Python process may have the old one mapped.
cp "$so" "$dest.tmp"
mv "$dest.tmp" "$dest"
printf '%s\n' "$PWD/python" >"$site/bodyguard_env.pth"
# setup.sh's stamp: non-empty marks this build, which setup.sh replaces with maturin's.
printf 'cargo %s\n' "$so" >"$VENV/.bodyguard_env.stamp"
if ! out="$("$py" -c 'import bodyguard_env' 2>&1)"; then
    say "bodyguard_env does not import after installing $so: $out"
    exit 1
fi
say "installed $so as $dest ($VENV)"
