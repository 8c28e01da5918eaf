//! Records which source a binary was built from, for the provenance of every result
//! (`provenance.rs`): the git commit and whether the tree differed from it.

use std::process::Command;

/// What is compiled into the binary: this crate's sources and the core crate's (the world and
/// the learner, crates/obslearn-core), their manifests and the lock. Only these count: results,
/// reports, docs and tests do not change the numbers.
const SOURCES: [&str; 6] = [
    "src",
    "crates/obslearn-core/src",
    "crates/obslearn-core/Cargo.toml",
    "Cargo.toml",
    "Cargo.lock",
    "build.rs",
];

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

/// git's hash of `git diff HEAD` over the compiled sources, followed by the path and contents
/// of every untracked source file (which the dirty flag counts and the diff leaves out).
fn diff_hash() -> Option<String> {
    use std::io::Write;
    let mut diff = Command::new("git")
        .args(["diff", "HEAD", "--"])
        .args(SOURCES)
        .output()
        .ok()?
        .stdout;
    let untracked = git(&[
        &["ls-files", "--others", "--exclude-standard", "--"],
        &SOURCES[..],
    ]
    .concat())
    .unwrap_or_default();
    for path in untracked.lines() {
        diff.extend_from_slice(path.as_bytes());
        diff.extend(std::fs::read(path).unwrap_or_default());
    }
    let mut hasher = Command::new("git")
        .args(["hash-object", "--stdin"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .ok()?;
    hasher.stdin.take()?.write_all(&diff).ok()?;
    let out = hasher.wait_with_output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

/// The version Cargo.lock resolves the package `name` to (the first, where it holds several).
fn locked_version(lock: &str, name: &str) -> Option<String> {
    let entry = format!("name = \"{name}\"\nversion = \"");
    let start = lock.find(&entry)? + entry.len();
    let end = start + lock[start..].find('"')?;
    Some(lock[start..end].to_owned())
}

fn main() {
    for path in SOURCES.iter().chain(&[".git/HEAD", ".git/index"]) {
        println!("cargo:rerun-if-changed={path}");
    }
    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into());
    let dirty = git(&[&["status", "--porcelain", "--"], &SOURCES[..]].concat())
        .map_or("unknown".to_owned(), |s| (!s.is_empty()).to_string());
    println!("cargo:rustc-env=OBSLEARN_COMMIT={commit}");
    println!("cargo:rustc-env=OBSLEARN_DIRTY={dirty}");
    // git's hash of the dependency lock, and of the compiled sources' diff against the commit
    // when the tree was dirty: enough to tell two builds of one commit apart.
    let lock = git(&["hash-object", "Cargo.lock"]).unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=OBSLEARN_LOCK_HASH={lock}");
    let diff = if dirty == "true" { diff_hash() } else { None };
    println!("cargo:rustc-env=OBSLEARN_DIFF_HASH={}", diff.unwrap_or_default());
    // The versions of the crates that make the numbers and the files, as built.
    let lock = std::fs::read_to_string("Cargo.lock").unwrap_or_default();
    for (crate_name, variable) in [
        ("burn", "OBSLEARN_BURN_VERSION"),
        ("polars", "OBSLEARN_POLARS_VERSION"),
        ("rerun", "OBSLEARN_RERUN_VERSION"),
    ] {
        let version = locked_version(&lock, crate_name).unwrap_or_else(|| "unknown".into());
        println!("cargo:rustc-env={variable}={version}");
    }
}
