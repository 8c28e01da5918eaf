//! Which burn backend runs the network, chosen at run time.

use anyhow::{Result, bail};
use burn::prelude::Device;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// burn's pure-Rust CPU backend (default).
    Flex,
    /// burn's wgpu backend, for GPUs (build with `--features wgpu`).
    Wgpu,
}

/// Whether this build has the wgpu backend (the core's `wgpu` feature, which the harness's
/// forwards to).
pub const WGPU_BUILT: bool = cfg!(feature = "wgpu");

/// The plain device of `backend`; the learner derives its autodiff device from it.
pub fn device(backend: Backend) -> Result<Device> {
    match backend {
        Backend::Flex => Ok(Device::flex()),
        #[cfg(feature = "wgpu")]
        Backend::Wgpu => Ok(Device::wgpu(Default::default())),
        #[cfg(not(feature = "wgpu"))]
        Backend::Wgpu => bail!(
            "this obslearn was built without the `wgpu` feature; rebuild with `cargo build --release --features wgpu`"
        ),
    }
}

/// Fixes the CPU thread count of the flex backend (its rayon pool) for this process; a fixed
/// count is what makes CPU training reproducible. Only the first call takes effect.
pub fn set_threads(threads: usize) -> Result<()> {
    if threads == 0 {
        bail!("threads must be at least 1");
    }
    keep_freed_memory();
    // A second call (tests in one process) finds the pool already built; that is fine.
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global();
    Ok(())
}

/// Every update allocates and frees the same few large tensors. glibc's defaults hand blocks
/// over 128 KiB straight back to the kernel, so each update paid page faults and zeroing for
/// fresh pages (about 8% of the profile); keeping freed memory in the process avoids that
/// (`obslearn bench train`: 10-15% more steps/s on global level 1).
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator thresholds; 32 MiB is glibc's largest mmap threshold.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}
