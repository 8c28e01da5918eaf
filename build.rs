//! Records which source a binary was built from, for the provenance of every result
//! (`provenance.rs`): the git commit and whether the tree differed from it.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

fn main() {
    for path in [
        "src",
        "Cargo.toml",
        "Cargo.lock",
        "build.rs",
        ".git/HEAD",
        ".git/index",
    ] {
        println!("cargo:rerun-if-changed={path}");
    }
    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into());
    // Only what is compiled counts: results, reports and docs do not change the numbers.
    let dirty = git(&[
        "status",
        "--porcelain",
        "--",
        "src",
        "Cargo.toml",
        "Cargo.lock",
        "build.rs",
    ])
    .map_or("unknown".to_owned(), |s| (!s.is_empty()).to_string());
    println!("cargo:rustc-env=OBSLEARN_COMMIT={commit}");
    println!("cargo:rustc-env=OBSLEARN_DIRTY={dirty}");
}
