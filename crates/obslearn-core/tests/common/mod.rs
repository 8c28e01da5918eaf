//! Helpers shared by the core's integration tests and, through `#[path]` in tests/common, the
//! harness's.

use obslearn_core::learner::NetworkConfig;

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
