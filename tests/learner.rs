//! Learner mechanics that need no long training: reproducibility and checkpoints.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;
use obslearn::commands::{TrainArgs, train};
use obslearn::learner::backend::device;
use obslearn::learner::optimize::{clipped_gradients, rollout_loss};
use obslearn::learner::rollout::{Actor, Rollout};
use obslearn::learner::{Agent, Backend, LearnerConfig, checkpoint};
use obslearn::world::{BatchEnv, Channels, Level, Rng, View, WorldConfig};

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

/// Every parameter's gradient, flattened in visiting order.
struct Gradients<'a> {
    grads: &'a GradientsParams,
    values: Vec<f32>,
}

impl ModuleVisitor for Gradients<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let grad = self
            .grads
            .get::<D>(param.id)
            .expect("every parameter has a gradient");
        self.values
            .extend(grad.into_data().try_to_vec::<f32>().expect("f32 gradient"));
    }
}

/// The update reuses acting's forward pass (`Rollout::kept`) where the dense trunk runs (the
/// local view; the global view runs the sparse trunk, which keeps nothing); its loss and
/// gradients must be those of recomputing the forward pass from the stored observations.
#[test]
fn kept_forward_pass_gives_the_recomputed_gradients() {
    for memory in [0, 8] {
        let config = tiny(memory);
        let world = WorldConfig::new(Level::L1, View::Local, Channels::LAGT);
        let env = BatchEnv::new(world, config.num_envs, 3);
        let agent = Agent::new(config.clone(), env.obs_shape(), device(Backend::Flex).unwrap(), 7);
        let mut actor = Actor::new(env, &agent.acting_model(), Rng::new(11), &agent.device);
        let (mut rollout, mut returns, mut episodes, mut step) = (Rollout::default(), vec![], vec![], 0);
        let gradients = |rollout: &mut Rollout, returns: &mut Vec<f32>| {
            let (loss, stats) = rollout_loss(&agent.model, rollout, &config, &agent.train_device, returns);
            let (grads, norm) = clipped_gradients(loss, &agent.model, f32::INFINITY);
            let mut visitor = Gradients {
                grads: &grads,
                values: Vec::new(),
            };
            agent.model.visit(&mut visitor);
            (stats.policy_loss + stats.value_loss, norm, visitor.values)
        };
        for _ in 0..3 {
            let acting = agent.acting_model();
            actor.collect(
                &acting,
                Some(&agent.model),
                config.t_max,
                &mut rollout,
                &mut episodes,
                &mut step,
            );
            assert_eq!(rollout.kept.len(), config.t_max);
            let (loss, norm, grads) = gradients(&mut rollout, &mut returns);
            assert!(rollout.kept.is_empty(), "the loss takes the kept passes");
            let (loss_again, norm_again, grads_again) = gradients(&mut rollout, &mut returns);
            assert!(
                (loss - loss_again).abs() < 1e-5,
                "memory {memory}: loss {loss} vs {loss_again}"
            );
            assert!(
                (norm - norm_again).abs() < 1e-4 * norm,
                "memory {memory}: norm {norm} vs {norm_again}"
            );
            assert!(norm > 0.0);
            let worst = grads
                .iter()
                .zip(&grads_again)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            assert!(
                worst < 1e-4 * norm,
                "memory {memory}: gradients differ by {worst} (norm {norm})"
            );
        }
    }
}
