//! Captures the commit this binary is built from (`QMP_BUILD_COMMIT`), so a
//! run records it wherever the binary runs: in a container, outside any
//! checkout, or from another checkout's directory. `+dirty` when tracked
//! files differ from the commit; `unknown` when the source is no git
//! checkout (a crates.io tarball) or git is missing.

use std::path::Path;
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let commit = match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(head) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
            if dirty { format!("{head}+dirty") } else { head }
        }
        None => "unknown".into(),
    };
    println!("cargo:rustc-env=QMP_BUILD_COMMIT={commit}");
    // Again after a commit, a checkout or a change to any source (cargo
    // scans a directory for changed files).
    if let Some(dir) = git(&["rev-parse", "--git-dir"]) {
        for f in ["HEAD", "index"] {
            let p = Path::new(&dir).join(f);
            if p.exists() {
                println!("cargo:rerun-if-changed={}", p.display());
            }
        }
    }
    for src in ["src", "crates", "Cargo.toml", "Cargo.lock", "build.rs"] {
        println!("cargo:rerun-if-changed={src}");
    }
}
