#!/usr/bin/env bash
# The Python package's CI: lint its Rust, build the abi3 wheel, install it
# with its test dependencies into a fresh virtual environment, run pytest.
#   python/ci.sh            (from anywhere; .ci/run calls it)
# Needs python3 (3.9 or later; $PYTHON picks another) with pip and venv, the
# Rust toolchain, and PyPI and crates.io. The extension module is a member
# of the root workspace (one lockfile), so after `cargo test --release
# --workspace` in the same $CARGO_TARGET_DIR (as .ci/run does) the wheel
# build only links it. The tests compare the experts'
# success rates with `qmp expert`'s and train the push policy that
# tests/test_transfer.py moves to MuJoCo: the CLI is built unless $QMP_BIN
# names one.
#
#   python/ci.sh --prepare DIR   only makes the virtual environment DIR with
#                                maturin and the package's dependencies
#                                (pyproject.toml's, test extra included):
#                                the downloads, which .ci/run starts while
#                                cargo builds.
#   QMP_PY_VENV=DIR python/ci.sh uses that environment instead of a new one.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(dirname "$here")"
python="${PYTHON:-python3}"
target="${CARGO_TARGET_DIR:-$repo/target}"
export CARGO_TARGET_DIR="$target"

# A virtual environment with maturin and everything pyproject.toml names.
prepare() {
    "$python" -m venv "$1"
    "$1/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip
    local deps
    # tomllib is in the standard library from 3.11; tomli is the same parser.
    "$1/bin/python" -c 'import tomllib' 2>/dev/null ||
        "$1/bin/python" -m pip install --quiet --disable-pip-version-check tomli
    deps="$("$1/bin/python" -c '
import sys
try:
    import tomllib
except ImportError:
    import tomli as tomllib
p = tomllib.load(open(sys.argv[1], "rb"))["project"]
print("\n".join(p["dependencies"] + p["optional-dependencies"]["test"]))' "$here/pyproject.toml")"
    # shellcheck disable=SC2086 # one requirement a line, none with spaces
    "$1/bin/python" -m pip install --quiet --disable-pip-version-check "maturin>=1.5,<2" $deps
}

if [ "${1:-}" = --prepare ]; then
    [ -n "${2:-}" ] || { echo "usage: python/ci.sh --prepare DIR" >&2; exit 2; }
    prepare "$2"
    exit 0
fi

work="$(mktemp -d "${TMPDIR:-/tmp}/qmp-fetch-ci.XXXXXX")"
trap 'rm -rf "$work"' EXIT

echo "== python/: cargo fmt --check and clippy (the root's clippy covers it too)"
cargo fmt --manifest-path "$here/Cargo.toml" -- --check
cargo clippy --release --manifest-path "$here/Cargo.toml" -- -D warnings

echo "== the qmp CLI (the experts' reference numbers)"
if [ -z "${QMP_BIN:-}" ]; then
    (cd "$repo" && cargo build --release --bin qmp)
    export QMP_BIN="$target/release/qmp"
fi
[ -x "$QMP_BIN" ] || { echo "QMP_BIN=$QMP_BIN is not an executable qmp" >&2; exit 1; }

# A freshly trained push policy for tests/test_transfer.py (the main job's
# training, 30 cycles; about 4 minutes on 2 cores). QMP_PUSH_POLICY=DIR
# names one already made instead.
if [ -z "${QMP_PUSH_POLICY:-}" ]; then
    echo "== a push policy to transfer: qmp train push --cycles 30"
    "$QMP_BIN" train push --cycles 30 --seed 0 --out "$work/push-run" >"$work/push-train.log" 2>&1 ||
        { tail -20 "$work/push-train.log"; exit 1; }
    tail -n 1 "$work/push-train.log"
    "$QMP_BIN" export-primitive "$work/push-run" --out "$work/push-policy"
    export QMP_PUSH_POLICY="$work/push-policy"
fi

venv="${QMP_PY_VENV:-$work/venv}"
if [ -z "${QMP_PY_VENV:-}" ]; then
    echo "== fresh virtual environment ($("$python" --version)) in $venv"
    prepare "$venv"
else
    echo "== the prepared virtual environment $venv"
fi
venv_python="$venv/bin/python"

echo "== maturin build --release"
"$venv/bin/maturin" build --release --manifest-path "$here/Cargo.toml" --interpreter "$venv_python" \
    --out "$work/wheels"
wheel="$(ls "$work"/wheels/qmp_fetch-*.whl)"

echo "== install $(basename "$wheel") with its test dependencies"
"$venv_python" -m pip install --quiet --disable-pip-version-check "$wheel[test]"

echo "== pytest python/tests"
# The pytest script (not `python -m pytest`) keeps python/ off sys.path, so
# that the installed package is the one imported, not its sources.
cd "$here"
"$venv/bin/pytest" -p no:cacheprovider -v tests
