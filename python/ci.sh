#!/usr/bin/env bash
# The Python package's CI: lint its Rust, build the abi3 wheel, install it
# with its test dependencies into a fresh virtual environment, run pytest.
#   python/ci.sh            (from anywhere; .ci/run calls it)
# Needs python3 (3.9 or later; $PYTHON picks another) with pip and venv, the
# Rust toolchain, and PyPI and crates.io. A shared $CARGO_TARGET_DIR (as
# .ci/run sets) reuses the Rust builds. The tests compare the experts'
# success rates with `qmp expert`'s: the CLI is built unless $QMP_BIN names one.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(dirname "$here")"
python="${PYTHON:-python3}"
target="${CARGO_TARGET_DIR:-$repo/target}"
export CARGO_TARGET_DIR="$target"

work="$(mktemp -d "${TMPDIR:-/tmp}/qmp-fetch-ci.XXXXXX")"
trap 'rm -rf "$work"' EXIT

echo "== python/: cargo fmt --check and clippy"
cargo fmt --manifest-path "$here/Cargo.toml" -- --check
cargo clippy --release --manifest-path "$here/Cargo.toml" -- -D warnings

echo "== the qmp CLI (the experts' reference numbers)"
if [ -z "${QMP_BIN:-}" ]; then
    (cd "$repo" && cargo build --release --bin qmp)
    export QMP_BIN="$target/release/qmp"
fi
[ -x "$QMP_BIN" ] || { echo "QMP_BIN=$QMP_BIN is not an executable qmp" >&2; exit 1; }

echo "== fresh virtual environment ($("$python" --version)) in $work/venv"
"$python" -m venv "$work/venv"
venv_python="$work/venv/bin/python"
"$venv_python" -m pip install --quiet --disable-pip-version-check --upgrade pip
"$venv_python" -m pip install --quiet --disable-pip-version-check "maturin>=1.5,<2"

echo "== maturin build --release"
"$work/venv/bin/maturin" build --release --manifest-path "$here/Cargo.toml" --interpreter "$venv_python" \
    --out "$work/wheels"
wheel="$(ls "$work"/wheels/qmp_fetch-*.whl)"

echo "== install $(basename "$wheel") with its test dependencies"
"$venv_python" -m pip install --quiet --disable-pip-version-check "$wheel[test]"

echo "== pytest python/tests"
# The pytest script (not `python -m pytest`) keeps python/ off sys.path, so
# that the installed package is the one imported, not its sources.
cd "$here"
"$work/venv/bin/pytest" -p no:cacheprovider -v tests
