#!/usr/bin/env bash
# Python part of CI: a virtualenv, the wheel built with maturin, pytest.
# Run from anywhere, after `cargo test --release` (the cross-check compares
# against target/release/mhs-des, or $MHS_DES_BIN; built here if absent).
#   PYTHON=python3.11 bash python/ci.sh
set -euo pipefail
cd "$(dirname "$0")"
PY="${PYTHON:-python3}"
VENV="$PWD/.venv"
t0=$SECONDS
if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r requirements-ci.txt
echo "python/ci.sh: venv + requirements in $((SECONDS - t0)) s"
t1=$SECONDS
# The CLI the cross-check compares against: `cargo test --release` has built
# it already (building it again with `cargo build` would recompile the
# dependency graph without dev-dependency features: minutes).
if [ -z "${MHS_DES_BIN:-}" ] && [ ! -x ../target/release/mhs-des ]; then
    cargo build --release --bin mhs-des --manifest-path ../Cargo.toml
fi
echo "python/ci.sh: cross-checking against ${MHS_DES_BIN:-target/release/mhs-des}"
rm -rf wheels
"$VENV/bin/maturin" build --release --manifest-path Cargo.toml --interpreter "$VENV/bin/python" --out wheels
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps wheels/mhs_des-*.whl
echo "python/ci.sh: wheel built and installed in $((SECONDS - t1)) s"
# The crate's own Rust unit tests (the gang; no Python needed).
cargo test --release --quiet --manifest-path Cargo.toml --lib
echo "python/ci.sh: $((SECONDS - t0)) s so far; pytest:"
# The installed wheel is what gets tested (the sources live in python/python/,
# which is not on sys.path).
exec "$VENV/bin/pytest" -q -p no:cacheprovider tests
