//! Helpers shared by the integration tests (each test file uses a subset).
#![allow(dead_code, unused_imports)]

use std::fs;
use std::path::PathBuf;
use std::process::Command;

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// An empty folder of this test process under the system's temp dir.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("obslearn-test-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs the built `obslearn` binary in the repository root.
pub fn obslearn(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap()
}

// The core's test helpers (one copy for both crates' tests).
#[path = "../../crates/obslearn-core/tests/common/mod.rs"]
mod core_common;
pub use core_common::tiny_network;
