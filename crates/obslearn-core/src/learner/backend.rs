//! Which burn backend runs the network, chosen at run time.

use std::cell::Cell;
use std::marker::PhantomData;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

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
///
/// With more than one thread the calling thread becomes the pool's first worker, so that the
/// training loop it runs splits its large matrix products with the other workers
/// (`host_kernels::gemm_raw`) at the cost of a work-stealing join (about a microsecond here)
/// rather than of handing each one to the pool from outside and sleeping until it is done
/// (about 20 µs a call on this 2-core machine, which made split products slower than serial
/// ones). One thread keeps the pool outside the caller: its jobs run serially anyway. Call it
/// from the thread that trains, which must outlive the pool's use (the main thread, as
/// `obslearn train`, sweep jobs and `bench train` do). Under A3C, whose own threads train
/// while this one waits, flex's few operations large enough for the pool (over 256k values)
/// find one free worker, not two.
pub fn set_threads(threads: usize) -> Result<()> {
    if threads == 0 {
        bail!("threads must be at least 1");
    }
    keep_freed_memory();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads);
    // A second call (tests in one process) finds the pool already built; that is fine.
    let _ = if threads > 1 {
        pool.use_current_thread()
    } else {
        pool
    }
    .build_global();
    Ok(())
}

/// The pool's other workers, kept looking for work while this thread trains, until dropped;
/// only then does `host_kernels::gemm_raw` split products. An idle rayon worker goes to sleep
/// after some 30 µs, and the gaps between a training loop's large products are longer: each
/// split then paid for waking it, and this thread had mostly done both halves before it woke
/// (`obslearn bench train --threads 2`). Kept busy, the other worker costs its core for the
/// whole stage, which is what a job's second thread is for.
pub struct BusyWorkers {
    stop: Arc<AtomicBool>,
    running: Arc<AtomicUsize>,
    /// Dropped on the thread that made it (it clears that thread's flag): not `Send`.
    _here: PhantomData<*const ()>,
}

thread_local! {
    /// This thread holds a `BusyWorkers`.
    static WORKERS_BUSY: Cell<bool> = const { Cell::new(false) };
}

/// Whether this thread's pool has other workers kept busy for it (`keep_workers_busy`).
pub fn workers_busy() -> bool {
    WORKERS_BUSY.get()
}

/// Keeps the pool's other workers busy if this thread is a worker of a pool with more than one
/// thread (`set_threads` makes the caller one); `None` where it is not (one thread, A3C's
/// workers, a thread outside the pool) or where this thread already keeps them busy.
pub fn keep_workers_busy() -> Option<BusyWorkers> {
    if rayon::current_thread_index().is_none() || rayon::current_num_threads() < 2 || workers_busy() {
        return None;
    }
    let helpers = rayon::current_num_threads() - 1;
    let (stop, running) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicUsize::new(0)));
    for _ in 0..helpers {
        let (stop, running) = (stop.clone(), running.clone());
        rayon::spawn(move || {
            running.fetch_add(1, Ordering::SeqCst);
            while !stop.load(Ordering::Relaxed) {
                if rayon::yield_now() == Some(rayon::Yield::Idle) {
                    std::hint::spin_loop();
                }
            }
            running.fetch_sub(1, Ordering::SeqCst);
        });
    }
    // Until every helper is taken: one still in this thread's queue would be run by this
    // thread while it waits for a split product, and never return.
    while running.load(Ordering::SeqCst) < helpers {
        std::thread::yield_now();
    }
    WORKERS_BUSY.set(true);
    Some(BusyWorkers {
        stop,
        running,
        _here: PhantomData,
    })
}

impl Drop for BusyWorkers {
    fn drop(&mut self) {
        WORKERS_BUSY.set(false);
        self.stop.store(true, Ordering::Relaxed);
        while self.running.load(Ordering::SeqCst) > 0 {
            std::thread::yield_now();
        }
    }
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
