//! Helpers shared by the integration tests (each test file uses a subset).
#![allow(dead_code)]

use std::fs;
use std::path::PathBuf;
use std::process::Command;

use obslearn::learner::NetworkConfig;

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

/// A network far smaller than the paper's, for tests of plumbing rather than learning.
pub fn tiny_network() -> NetworkConfig {
    NetworkConfig {
        conv1_channels: 4,
        conv2_channels: 4,
        conv2_stride: 2,
        hidden: 16,
        ..NetworkConfig::default()
    }
}
