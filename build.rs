//! Build script: the git commit of the build, for `ccp --version` and the `toolkit_version` of
//! every session (`ccp::FULL_VERSION`).
//!
//! Sets `CCP_GIT_COMMIT` (40 hex digits, empty when unknown) and `CCP_FULL_VERSION`:
//! `0.1.0+git.<12 hex digits>`, with `.dirty` appended when files that go into the build
//! (`src/`, `schemas/`, `build.rs`, `Cargo.toml`, `Cargo.lock`) differ from that commit, and
//! plain `0.1.0` when the commit is unknown. Building outside git (a crates tarball, a source
//! archive) is not an error: the commit is then the one `cargo package` wrote into
//! `.cargo_vcs_info.json`, or the one the packager names in the environment variable
//! `CCP_GIT_COMMIT` (taken as is, and not marked dirty), or unknown.

use std::path::{Path, PathBuf};
use std::process::Command;

/// What decides the build's behaviour; a change in these marks the build dirty.
const BUILD_INPUTS: [&str; 5] = ["src", "schemas", "build.rs", "Cargo.toml", "Cargo.lock"];

fn main() {
    // `ccp_neon`: the NEON builds of the refit's loops (AArch64; the feature
    // `portable-aarch64` keeps the portable code there, to measure one against the other).
    println!("cargo:rustc-check-cfg=cfg(ccp_neon)");
    if std::env::var("CARGO_CFG_TARGET_ARCH").as_deref() == Ok("aarch64")
        && std::env::var_os("CARGO_FEATURE_PORTABLE_AARCH64").is_none()
    {
        println!("cargo:rustc-cfg=ccp_neon");
    }
    println!("cargo:rerun-if-env-changed=CCP_GIT_COMMIT");
    for input in BUILD_INPUTS {
        println!("cargo:rerun-if-changed={input}");
    }
    let (commit, dirty) = match std::env::var("CCP_GIT_COMMIT") {
        Ok(c) if is_commit(c.trim()) => (Some(c.trim().to_lowercase()), false),
        _ => match git_commit() {
            Some(c) => {
                watch_git_refs();
                (Some(c), git_dirty())
            }
            None => (vcs_info_commit(), false),
        },
    };
    let version = std::env::var("CARGO_PKG_VERSION").unwrap_or_default();
    println!(
        "cargo:rustc-env=CCP_GIT_COMMIT={}",
        commit.as_deref().unwrap_or("")
    );
    println!(
        "cargo:rustc-env=CCP_FULL_VERSION={}",
        full_version(&version, commit.as_deref(), dirty)
    );
}

fn full_version(version: &str, commit: Option<&str>, dirty: bool) -> String {
    match commit {
        // Semver build metadata: readers that compare versions ignore it.
        Some(c) => format!(
            "{version}+git.{}{}",
            &c[..12],
            if dirty { ".dirty" } else { "" }
        ),
        None => version.to_string(),
    }
}

fn is_commit(s: &str) -> bool {
    s.len() == 40 && s.bytes().all(|b| b.is_ascii_hexdigit())
}

/// `git` with `args` in the package directory; `None` when git is missing or fails.
fn git(args: &[&str]) -> Option<String> {
    let dir = std::env::var_os("CARGO_MANIFEST_DIR")?;
    let out = Command::new("git")
        .args(args)
        .current_dir(dir)
        .output()
        .ok()?;
    match out.status.success() {
        true => String::from_utf8(out.stdout)
            .ok()
            .map(|s| s.trim().to_string()),
        false => None,
    }
}

fn git_commit() -> Option<String> {
    // Only when the package directory is the top of its work tree: a crates tarball unpacked
    // inside some other repository must not take that repository's commit.
    let top = git(&["rev-parse", "--show-toplevel"])?;
    let dir = std::env::var_os("CARGO_MANIFEST_DIR")?;
    if !same_dir(Path::new(&top), Path::new(&dir)) {
        return None;
    }
    git(&["rev-parse", "HEAD"]).filter(|c| is_commit(c))
}

/// `cargo package` records the commit it packaged in `.cargo_vcs_info.json` (a crates tarball
/// has that file and no `.git`).
fn vcs_info_commit() -> Option<String> {
    let dir = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR")?);
    let text = std::fs::read_to_string(dir.join(".cargo_vcs_info.json")).ok()?;
    let at = text.find("\"sha1\"")?;
    let rest = &text[at + 6..];
    let start = rest.find('"')? + 1;
    let commit = rest.get(start..start + 40)?;
    is_commit(commit).then(|| commit.to_lowercase())
}

fn same_dir(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

fn git_dirty() -> bool {
    let mut args = vec!["status", "--porcelain", "--"];
    args.extend(BUILD_INPUTS);
    git(&args).is_some_and(|s| !s.is_empty())
}

/// Re-run when HEAD moves: a commit, a checkout (in a linked work tree HEAD is in its own
/// git directory, the branches in the common one).
fn watch_git_refs() {
    let path = |args: &[&str]| git(args).map(PathBuf::from);
    if let Some(head) = path(&["rev-parse", "--git-path", "HEAD"]) {
        println!("cargo:rerun-if-changed={}", absolute(head).display());
    }
    if let Some(packed) = path(&["rev-parse", "--git-path", "packed-refs"]) {
        println!("cargo:rerun-if-changed={}", absolute(packed).display());
    }
    if let Some(branch) = git(&["symbolic-ref", "-q", "HEAD"]) {
        if let Some(r) = path(&["rev-parse", "--git-path", &branch]) {
            println!("cargo:rerun-if-changed={}", absolute(r).display());
        }
    }
}

fn absolute(p: PathBuf) -> PathBuf {
    match (p.is_absolute(), std::env::var_os("CARGO_MANIFEST_DIR")) {
        (false, Some(dir)) => PathBuf::from(dir).join(p),
        _ => p,
    }
}
