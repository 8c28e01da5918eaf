//! Learner mechanics that need no long training: reproducibility and checkpoints.

use obslearn::commands::{TrainArgs, train};
use obslearn::learner::{Agent, Backend, LearnerConfig, checkpoint};
use obslearn::world::{Channels, Level, View, WorldConfig};

mod common;
use common::{scratch, tiny_network};

fn tiny(memory: usize) -> LearnerConfig {
    LearnerConfig {
        num_envs: 8,
        t_max: 5,
        memory,
        network: tiny_network(),
        ..Default::default()
    }
}

/// One short training run in its own process, as sweeps run jobs; returns its summary line.
fn short_run(seed: u64, memory: usize) -> String {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .args([
            "train",
            "--channels",
            "LAT",
            "--steps",
            "4000",
            "--num-envs",
            "8",
            "--hidden",
            "16",
            "--conv2-stride",
            "2",
            "--threads",
            "1",
        ])
        .args(["--seed", &seed.to_string(), "--memory", &memory.to_string()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    // The throughput at the end of the line is timing, not a result.
    text.lines()
        .last()
        .unwrap()
        .split(';')
        .take(2)
        .collect::<Vec<_>>()
        .join(";")
}

/// Bit-identity holds per process with a fixed thread count, which is how jobs run. (Two
/// trainings running at once in one process were seen to differ in the last digits; some state
/// inside burn is process-wide.)
#[test]
fn same_seed_same_training_different_seed_differs() {
    for memory in [0, 8] {
        let a = short_run(5, memory);
        assert_eq!(a, short_run(5, memory), "memory {memory}");
        assert_ne!(a, short_run(6, memory), "memory {memory}");
    }
}

#[test]
fn checkpoint_round_trip_and_shape_mismatch() {
    let dir = scratch("checkpoint");
    let args = TrainArgs {
        world: WorldConfig::new(Level::L1, View::Global, Channels::LAG),
        learner: tiny(0),
        steps: 400,
        seed: 1,
        threads: 1,
        backend: Backend::Flex,
        save: Some(dir.clone()),
    };
    train(&args, false).unwrap();
    let device = burn::prelude::Device::flex();
    let loaded = checkpoint::load(&dir, tiny(0), [4, 13, 13], device.clone()).unwrap();
    assert_eq!(loaded.global_step, 400);
    assert_eq!(
        loaded.num_params(),
        Agent::new(tiny(0), [4, 13, 13], device.clone(), 0).num_params()
    );

    let err = checkpoint::load(&dir, tiny(8), [4, 13, 13], device.clone())
        .err()
        .expect("memory differs");
    assert!(
        format!("{err:#}").contains("memory 0") && format!("{err:#}").contains("memory 8"),
        "{err:#}"
    );
    let err = checkpoint::load(&dir, tiny(0), [4, 7, 7], device.clone())
        .err()
        .expect("input differs");
    assert!(format!("{err:#}").contains("[4, 7, 7]"), "{err:#}");

    // A checkpoint from before the convolutions were stored as `Conv3x3` (no layout field).
    let meta = dir.join("checkpoint.json");
    let text = std::fs::read_to_string(&meta).unwrap();
    let mut old: serde_json::Value = serde_json::from_str(&text).unwrap();
    old.as_object_mut()
        .unwrap()
        .remove("parameter_layout")
        .expect("a layout field");
    std::fs::write(&meta, old.to_string()).unwrap();
    let err = checkpoint::load(&dir, tiny(0), [4, 13, 13], device.clone())
        .err()
        .expect("old layout");
    assert!(format!("{err:#}").contains("layout 1"), "{err:#}");
    std::fs::write(&meta, text).unwrap();

    // A truncated network file is refused, not used.
    let model = dir.join("model.bpk");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&model, &bytes[..bytes.len() / 2]).unwrap();
    assert!(checkpoint::load(&dir, tiny(0), [4, 13, 13], device).is_err());
    let _ = std::fs::remove_dir_all(dir);
}
