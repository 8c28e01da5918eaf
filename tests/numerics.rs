//! The portable numerics (`learner.numerics: portable`) train to the same bits on every kernel
//! path this CPU runs, at one and two threads, and on an emulated AVX2-only CPU (QEMU's
//! Haswell model, no AVX-512), which is the machine kind the native numerics differ on.

use std::process::Command;

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;
use obslearn::learner::checkpoint;

mod common;
use common::{printed_results, scratch};

/// A short LSTM run of LAT under the local view (the dense trunk, the LSTM, both heads, the
/// loss) or the global view (the sparse trunk): what it prints and its trained weights' bits.
struct Trained {
    printed: Vec<String>,
    weights: Vec<u32>,
}

struct Weights(Vec<u32>);

impl ModuleVisitor for Weights {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let values = param.val().into_data().try_to_vec::<f32>().expect("f32 weights");
        self.0.extend(values.iter().map(|w| w.to_bits()));
    }
}

/// How the run's process starts: the binary itself, with `OBSLEARN_PORTABLE_KERNEL` set, or
/// under QEMU's user-mode emulation of a Haswell CPU (AVX2 and FMA, no AVX-512).
#[derive(Clone, Copy, Debug)]
enum Runner {
    Host,
    KernelPath(&'static str),
    Haswell,
}

fn train(view: &str, numerics: &str, runner: Runner, threads: &str) -> Trained {
    let dir = scratch(&format!("numerics-{view}-{numerics}-{runner:?}-{threads}"));
    let binary = env!("CARGO_BIN_EXE_obslearn");
    let mut command = match runner {
        Runner::Haswell => {
            let mut qemu = Command::new("qemu-x86_64");
            qemu.args(["-cpu", "Haswell", binary]);
            qemu
        }
        _ => Command::new(binary),
    };
    if let Runner::KernelPath(path) = runner {
        command.env("OBSLEARN_PORTABLE_KERNEL", path);
    }
    let out = command
        .args([
            "train",
            "--view",
            view,
            "--level",
            "1",
            "--channels",
            "LAT",
            "--memory",
            "8",
        ])
        .args([
            "--num-envs",
            "8",
            "--hidden",
            "16",
            "--steps",
            "1600",
            "--seed",
            "4",
        ])
        .args([
            "--eval-episodes",
            "4",
            "--numerics",
            numerics,
            "--threads",
            threads,
        ])
        .args(["--save", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{runner:?}: {stderr}");
    let (config, obs_shape) = checkpoint::saved_learner(&dir).unwrap();
    let agent = checkpoint::load(&dir, config, obs_shape, Device::flex()).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let mut weights = Weights(Vec::new());
    agent.model.visit(&mut weights);
    Trained {
        printed: printed_results(&out.stdout),
        weights: weights.0,
    }
}

fn assert_same(a: &Trained, b: &Trained, what: &str) {
    assert_eq!(a.printed, b.printed, "{what}: what the runs print differs");
    assert!(a.weights == b.weights, "{what}: the trained weights differ");
}

/// The kernel paths this CPU runs (`OBSLEARN_PORTABLE_KERNEL`'s names).
fn kernel_paths() -> Vec<&'static str> {
    let mut paths = Vec::new();
    if std::arch::is_x86_feature_detected!("avx512f") {
        paths.push("avx512");
    }
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        paths.push("avx2");
    }
    paths.push("scalar");
    paths
}

#[test]
fn portable_training_is_the_same_on_every_kernel_path_and_thread_count() {
    for view in ["local", "global"] {
        let reference = train(view, "portable", Runner::Host, "1");
        assert!(
            reference.printed.len() >= 2,
            "a summary and an evaluation: {:?}",
            reference.printed
        );
        for path in kernel_paths() {
            let other = train(view, "portable", Runner::KernelPath(path), "1");
            assert_same(&reference, &other, &format!("{view} view, kernel path {path}"));
        }
        let two_threads = train(view, "portable", Runner::Host, "2");
        assert_same(&reference, &two_threads, &format!("{view} view, two threads"));
    }
}

/// Whether `qemu-x86_64` runs here; where it does not, the test says so and passes, unless
/// `OBSLEARN_REQUIRE_QEMU` is set (CI sets it and installs qemu-user).
fn qemu_available() -> bool {
    let found = Command::new("qemu-x86_64")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !found {
        assert!(
            std::env::var_os("OBSLEARN_REQUIRE_QEMU").is_none(),
            "qemu-x86_64 is missing (apt-get install qemu-user)"
        );
        eprintln!("qemu-x86_64 is missing (apt-get install qemu-user): the AVX2-only CPU is not checked");
    }
    found
}

/// The cross-kind check: trained on this CPU and on an emulated AVX2-only one, the portable
/// numerics give the same weights bit for bit. On an AVX-512 host the native numerics do not
/// (gemm and flex pick kernels of another width there), which shows the emulation changes what
/// the kernels see.
#[test]
fn portable_training_is_the_same_on_an_avx2_only_cpu() {
    if !qemu_available() {
        return;
    }
    for view in ["local", "global"] {
        let (host, haswell) = (
            train(view, "portable", Runner::Host, "1"),
            train(view, "portable", Runner::Haswell, "1"),
        );
        assert_same(
            &host,
            &haswell,
            &format!("{view} view, portable numerics on a Haswell CPU"),
        );
    }
    if std::arch::is_x86_feature_detected!("avx512f") {
        let (host, haswell) = (
            train("local", "native", Runner::Host, "1"),
            train("local", "native", Runner::Haswell, "1"),
        );
        assert!(
            host.weights != haswell.weights,
            "the native numerics trained the same weights with AVX-512 and without"
        );
    }
}
