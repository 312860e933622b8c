#!/usr/bin/env bash
# Builds the `qmp:latest` image from this checkout: the release binary
# (cargo, on this machine; QMP_BIN=FILE takes one already built, as .ci/run
# does), the base image if missing (deploy/base-image.sh), then
# deploy/Dockerfile over a small staged context.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${QMP_BIN:-}
if [ -z "$bin" ]; then
  cargo build --release --bin qmp
  bin=${CARGO_TARGET_DIR:-target}/release/qmp
fi
[ -x "$bin" ] || { echo "no qmp binary at $bin" >&2; exit 1; }
stage=deploy/.build
rm -rf "$stage"
mkdir -p "$stage"
cp "$bin" "$stage/qmp"
strip "$stage/qmp" 2>/dev/null || true
cp -r primitives "$stage/primitives"
cp deploy/Dockerfile "$stage/Dockerfile"
base=${QMP_BASE:-qmp-base:bookworm}
if [ "$base" = qmp-base:bookworm ]; then
  deploy/base-image.sh "$base"
fi
DOCKER_BUILDKIT=0 docker build -q --build-arg BASE="$base" -t "${QMP_IMAGE:-qmp:latest}" "$stage" >/dev/null
docker image ls "${QMP_IMAGE:-qmp:latest}"
