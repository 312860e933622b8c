#!/usr/bin/env python3
"""The workspace's package habits, checked from `cargo metadata` (offline).

Every workspace package inherits the workspace's rust-version, is not for
publishing and inherits the workspace's lints; no dependency in the lock
file needs a newer Rust than that rust-version (resolver 3 prefers such
versions, but falls back when none exists). Clippy's `incompatible_msrv`
checks our own code against the same version. Exits 1 with the offenders.

Usage: .ci/manifests.py  (from the repository's root)
"""
import json
import subprocess
import sys
import tomllib


def version(v):
    return tuple(int(x) for x in v.split(".")) + (0,) * (3 - len(v.split(".")))


meta = json.loads(subprocess.run(
    ["cargo", "metadata", "--format-version", "1", "--locked", "--filter-platform", "x86_64-unknown-linux-gnu"],
    check=True, capture_output=True, text=True).stdout)
root = tomllib.load(open("Cargo.toml", "rb"))
msrv = root["workspace"]["package"]["rust-version"]
members = set(meta["workspace_members"])
bad = []
for p in meta["packages"]:
    if p["id"] in members:
        manifest = tomllib.load(open(p["manifest_path"], "rb"))
        pkg = manifest["package"]
        if pkg.get("rust-version") != {"workspace": True}:
            bad.append(f"{p['name']}: rust-version does not come from the workspace (rust-version.workspace = true)")
        if p["publish"] != []:
            bad.append(f"{p['name']}: publishable (publish.workspace = true)")
        if manifest.get("lints") != {"workspace": True}:
            bad.append(f"{p['name']}: does not inherit the workspace's lints ([lints] workspace = true)")
    elif p.get("rust_version") and version(p["rust_version"]) > version(msrv):
        bad.append(f"dependency {p['name']} {p['version']} needs Rust {p['rust_version']}, the workspace promises {msrv}")
deps = [p for p in meta["packages"] if p["id"] not in members and p.get("rust_version")]
newest = max(deps, key=lambda p: version(p["rust_version"]), default=None)
for b in bad:
    print(b, file=sys.stderr)
print(json.dumps({"check": "manifests", "rust_version": msrv, "members": len(members),
                  "newest_dependency_msrv": newest and f"{newest['name']} {newest['rust_version']}",
                  "problems": len(bad)}))
sys.exit(1 if bad else 0)
