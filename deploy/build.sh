#!/usr/bin/env bash
# Builds the `qmp:latest` image from this checkout: the release binary
# (cargo, on this machine), the base image if missing (deploy/base-image.sh),
# then deploy/Dockerfile over a small staged context.
set -euo pipefail
cd "$(dirname "$0")/.."
target=${CARGO_TARGET_DIR:-target}
cargo build --release --bin qmp
stage=deploy/.build
rm -rf "$stage"
mkdir -p "$stage"
cp "$target/release/qmp" "$stage/qmp"
strip "$stage/qmp" 2>/dev/null || true
cp -r primitives "$stage/primitives"
cp deploy/Dockerfile "$stage/Dockerfile"
base=${QMP_BASE:-qmp-base:bookworm}
if [ "$base" = qmp-base:bookworm ]; then
  deploy/base-image.sh "$base"
fi
DOCKER_BUILDKIT=0 docker build -q --build-arg BASE="$base" -t "${QMP_IMAGE:-qmp:latest}" "$stage" >/dev/null
docker image ls "${QMP_IMAGE:-qmp:latest}"
