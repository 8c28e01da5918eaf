//! Helpers shared by the integration tests (each test file uses a subset).
#![allow(dead_code, unused_imports)]

use std::fs;
use std::path::PathBuf;
use std::process::Command;

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// An empty folder under the system's temp dir, named for the test (`name`) and this process:
/// removed when dropped, unless the test is failing, when it is kept and its path printed.
pub fn scratch(name: &str) -> Scratch {
    let dir = std::env::temp_dir().join(format!("obslearn-test-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    Scratch(dir)
}

/// A test's folder (`scratch`).
pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for Scratch {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept the failing test's folder {}", self.0.display());
        } else {
            let _ = fs::remove_dir_all(&self.0);
        }
    }
}

/// Runs the built `obslearn` binary in the repository root.
pub fn obslearn(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap()
}

/// A command's standard output, as text.
pub fn stdout(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A command's standard error, as text.
pub fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// What a training run prints (the training summary and the evaluation after it), less the
/// throughput, which is timing, not a result.
pub fn printed_results(stdout: &[u8]) -> Vec<String> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|line| match line.rsplit_once(';') {
            Some((head, rate)) if rate.contains("env-steps/s") => head.to_string(),
            _ => line.to_string(),
        })
        .collect()
}

/// Every path under `dir`, folders included.
pub fn paths_under(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(paths_under(&path));
        }
        out.push(path);
    }
    out
}

// The core's test helpers (one copy for both crates' tests).
#[path = "../../crates/obslearn-core/tests/common/mod.rs"]
mod core_common;
pub use core_common::tiny_network;
