//! The GPU path computes what the CPU path computes. From the same weights and the same
//! environments, the first A2C updates on `wgpu` give the losses, entropy and gradient norm
//! that flex gives, within float tolerance. On flex the global view runs the sparse trunk and
//! the fused RMSProp; on wgpu burn's own operations run (the dense trunk, burn's RMSProp), so
//! this is the only test of the model's non-flex paths in training.
//!
//! Built only with `--features wgpu`, and for the core alone (`cargo test --release -p
//! obslearn-core --features wgpu --test backends`), so polars and rerun are not built again. It
//! needs a Vulkan device, which CI provides without a GPU through lavapipe (`apt-get install
//! mesa-vulkan-drivers`, see `.ci/run`).
#![cfg(feature = "wgpu")]

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::Tensor;
use obslearn_core::learner::backend::device;
use obslearn_core::learner::optimize::UpdateStats;
use obslearn_core::learner::{Agent, Backend, LearnerConfig, StageSpec, checkpoint, train_stage};
use obslearn_core::world::{BatchEnv, Channels, Level, View, WorldConfig};

mod common;
use common::tiny_network;

const UPDATES: usize = 4;

/// The stats of the first `UPDATES` updates of `agent` on `world`.
fn first_updates(agent: &mut Agent, world: &WorldConfig) -> Vec<UpdateStats> {
    let stage = StageSpec {
        world: world.clone(),
        steps: (UPDATES * agent.config.num_envs * agent.config.t_max) as u64,
        masking: Vec::new(),
        seed: 3,
    };
    let mut stats = Vec::new();
    train_stage(agent, &stage, None, &mut |progress| {
        stats.push(progress.stats);
        true
    })
    .unwrap();
    stats
}

fn close(what: &str, update: usize, flex: f32, wgpu: f32, tolerance: f32) {
    let relative = (flex - wgpu).abs() / flex.abs().max(1e-3);
    eprintln!("update {update}, {what}: flex {flex}, wgpu {wgpu}, relative difference {relative:.1e}");
    assert!(
        relative <= tolerance,
        "update {update}, {what}: flex {flex}, wgpu {wgpu} (relative tolerance {tolerance})"
    );
}

#[test]
fn wgpu_trains_as_flex_does_from_the_same_weights() {
    let worlds = [
        WorldConfig::new(Level::L1, View::Global, Channels::LAT),
        WorldConfig::new(Level::L1, View::Local, Channels::LAGT),
    ];
    for world in &worlds {
        for memory in [0, 8] {
            let config = LearnerConfig {
                num_envs: 8,
                memory,
                network: tiny_network(),
                ..Default::default()
            };
            let env = BatchEnv::new(world.clone(), config.num_envs, 0);
            let shape = env.obs_shape();
            let mut on_flex = Agent::new(config.clone(), shape, device(Backend::Flex).unwrap(), 7);
            // What is compared: flex's fast path on the global view, the dense trunk on the local.
            assert_eq!(
                on_flex.model.runs_sparse_trunk(env.observations()),
                world.view == View::Global
            );
            // The same initial weights on wgpu: through a checkpoint, as a user would move a run.
            let dir = tempfile::tempdir().unwrap();
            checkpoint::save(&on_flex, &dir.path().join("start")).unwrap();
            let mut on_wgpu = checkpoint::load(
                &dir.path().join("start"),
                config,
                shape,
                device(Backend::Wgpu).unwrap(),
            )
            .unwrap();
            let (flex, wgpu) = (
                first_updates(&mut on_flex, world),
                first_updates(&mut on_wgpu, world),
            );
            assert_eq!(flex.len(), UPDATES);
            assert_eq!(wgpu.len(), UPDATES);
            for (update, (f, w)) in flex.iter().zip(&wgpu).enumerate() {
                // Measured on lavapipe: at most 1.1e-5 apart over the four updates. RMSProp's
                // first steps are about lr * sign(gradient), so a gradient near zero rounded
                // the other way would move its weight the other way: later updates get room.
                let tolerance = if update == 0 { 1e-4 } else { 1e-3 };
                let what = |name: &str| format!("{:?} view, memory {memory}, {name}", world.view);
                close(
                    &what("policy loss"),
                    update,
                    f.policy_loss,
                    w.policy_loss,
                    tolerance,
                );
                close(&what("value loss"), update, f.value_loss, w.value_loss, tolerance);
                close(&what("entropy"), update, f.entropy, w.entropy, tolerance);
                close(
                    &what("gradient norm"),
                    update,
                    f.grad_norm,
                    w.grad_norm,
                    tolerance,
                );
            }
        }
    }
}

/// Size and mean absolute value of each parameter tensor, in the network's order.
struct MeanAbs(Vec<(usize, f32)>);

impl ModuleVisitor for MeanAbs {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let values = param.val().into_data().try_to_vec::<f32>().unwrap();
        let mean = values.iter().map(|v| v.abs()).sum::<f32>() / values.len() as f32;
        self.0.push((values.len(), mean));
    }
}

/// The same seed gives other initial weights on wgpu (burn's random numbers are the device's),
/// but from the same distribution: a wgpu run is another seed of the same experiment.
#[test]
fn a_seed_draws_weights_of_the_same_distribution_on_wgpu() {
    let world = WorldConfig::new(Level::L1, View::Global, Channels::LAT);
    let shape = BatchEnv::new(world, 1, 0).obs_shape();
    let config = LearnerConfig {
        memory: 32,
        ..Default::default()
    };
    let scales = |backend| {
        let agent = Agent::new(config.clone(), shape, device(backend).unwrap(), 7);
        let mut visitor = MeanAbs(Vec::new());
        agent.model.visit(&mut visitor);
        visitor.0
    };
    let (flex, wgpu) = (scales(Backend::Flex), scales(Backend::Wgpu));
    assert_eq!(flex.len(), wgpu.len());
    for (i, (&(size, f), &(_, w))) in flex.iter().zip(&wgpu).enumerate() {
        eprintln!("parameter {i} ({size} values): mean |w| flex {f}, wgpu {w}");
        // A mean over n uniform draws varies by about 0.6 / sqrt(n) of itself, so tensors of
        // 4,096 values or more are compared (within 1%, by chance): the heads and biases are
        // drawn by the same code, and their few values would make the test a coin toss.
        if size >= 4096 {
            assert!(
                (f - w).abs() <= 0.1 * f,
                "parameter {i} ({size} values): mean |w| flex {f}, wgpu {w}"
            );
        }
    }
}
