#!/usr/bin/env bash
# Makes the runtime base image `qmp-base:bookworm` from Debian's packages,
# with no container registry: debootstrap a minimal Debian root file system
# of the build machine's release, trim it, `docker import` it.
# The package mirror is the one this machine's apt sources name.
set -euo pipefail
image=${1:-qmp-base:bookworm}
if docker image inspect "$image" >/dev/null 2>&1; then
  echo "$image exists"
  exit 0
fi
. /etc/os-release
suite=${VERSION_CODENAME:?no VERSION_CODENAME in /etc/os-release}
mirror=$(
  { grep -hs '^URIs:' /etc/apt/sources.list.d/*.sources || true
    grep -hs '^deb ' /etc/apt/sources.list /etc/apt/sources.list.d/*.list | sed 's/^deb \(\[[^]]*\] \)\?/URIs: /' || true
  } | awk '{print $2}' | grep -v security | head -n 1
)
[ -n "$mirror" ] || { echo "no Debian mirror in this machine's apt sources" >&2; exit 1; }
command -v debootstrap >/dev/null || { apt-get update -qq && apt-get install -y -qq debootstrap >/dev/null; }
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
echo "debootstrap $suite from $mirror (minbase) ..."
debootstrap --variant=minbase "$suite" "$root" "$mirror" >/dev/null
# What a container of ours never needs: package caches, docs, locales.
rm -rf "$root"/var/cache/apt/* "$root"/var/lib/apt/lists/* "$root"/usr/share/doc/* \
  "$root"/usr/share/man/* "$root"/usr/share/info/* "$root"/usr/share/locale/*
tar -C "$root" -c . | docker import -c 'CMD ["/bin/bash"]' - "$image" >/dev/null
docker image ls "$image"
