//! Learner mechanics that need no long training: reproducibility and checkpoints.

use burn::module::{Module, ModuleVisitor, Param};
use burn::nn::LinearConfig;
use burn::optim::{GradientsParams, ModuleOptimizer, RmsPropConfig};
use burn::prelude::*;
use obslearn::commands::{TrainArgs, train};
use obslearn::learner::backend::device;
use obslearn::learner::optimize::{clipped_gradients, rmsprop, rollout_loss};
use obslearn::learner::rollout::{Actor, Rollout};
use obslearn::learner::{Agent, Backend, LearnerConfig, checkpoint};
use obslearn::world::{BatchEnv, Channels, Level, Rng, View, WorldConfig};

mod common;
use common::{printed_results, scratch, tiny_network};

fn tiny(memory: usize) -> LearnerConfig {
    LearnerConfig {
        num_envs: 8,
        t_max: 5,
        memory,
        network: tiny_network(),
        ..Default::default()
    }
}

/// One short training run of LAT (tiny network) in its own process, as sweeps run jobs.
fn train_short(seed: u64, memory: usize, extra: &[&str]) -> std::process::Output {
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
        ])
        .args(["--conv2-stride", "2", "--threads", "1"])
        .args(["--seed", &seed.to_string(), "--memory", &memory.to_string()])
        .args(extra)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    out
}

/// A short run's printed results.
fn short_run(seed: u64, memory: usize) -> Vec<String> {
    printed_results(&train_short(seed, memory, &[]).stdout)
}

/// Every parameter's values, flattened in visiting order.
struct Weights(Vec<f32>);

/// Every parameter's bits, in visiting order.
fn weight_bits(module: &impl Module) -> Vec<u32> {
    let mut weights = Weights(Vec::new());
    module.visit(&mut weights);
    weights.0.iter().map(|w| w.to_bits()).collect()
}

impl ModuleVisitor for Weights {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0
            .extend(param.val().into_data().try_to_vec::<f32>().expect("f32 weights"));
    }
}

/// SHA-256 of every weight (bit for bit) of the network a short training run saves. (The
/// saved file itself differs between identical runs: burn's record holds fresh parameter ids.)
fn trained_weights_hash(memory: usize, numerics: &str) -> String {
    use sha2::{Digest, Sha256};
    let dir = scratch(&format!("pinned-{memory}-{numerics}"));
    train_short(
        5,
        memory,
        &["--save", dir.to_str().unwrap(), "--numerics", numerics],
    );
    let mut config = LearnerConfig {
        numerics: match numerics {
            "portable" => obslearn::learner::Numerics::Portable,
            _ => obslearn::learner::Numerics::Native,
        },
        num_envs: 8,
        memory,
        ..Default::default()
    };
    config.network.hidden = 16;
    config.network.conv2_stride = 2;
    let agent = checkpoint::load(&dir, config, [4, 13, 13], burn::prelude::Device::flex()).unwrap();
    let mut weights = Weights(Vec::new());
    agent.model.visit(&mut weights);
    let _ = std::fs::remove_dir_all(dir);
    let bits: Vec<u8> = weights.0.iter().flat_map(|w| w.to_le_bytes()).collect();
    Sha256::digest(&bits)
        .iter()
        .take(8)
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The training arithmetic is pinned to `NUMERICS_VERSION`: a change that moves any weight of a
/// short run fails here until the version is bumped (which changes every job id, so sweeps do
/// not count old runs as done) and the new hashes are pinned. The hashes hold for one set of
/// gemm kernels (`provenance::gemm_kernels`); elsewhere the test says it cannot check. The run
/// takes `LearnerConfig`'s defaults, so changing a default moves the hashes too: that is a
/// change of config, which moves job ids by itself, so re-pin without bumping the version.
#[test]
fn the_numerics_version_pins_the_arithmetic() {
    // (gemm kernels, numerics version, feed-forward hash, LSTM-8 hash)
    const PINNED: &[(&str, u32, &str, &str)] =
        &[("x86-v4 (AVX-512)", 1, "5e4a3117ddf80382", "31be07fc3b90c519")];
    let kernels = obslearn::provenance::gemm_kernels();
    let Some(&(_, version, ff, lstm)) = PINNED.iter().find(|p| p.0 == kernels) else {
        eprintln!("no pinned hashes for gemm kernels {kernels}: the numerics version is not checked here");
        return;
    };
    let (got_ff, got_lstm) = (
        trained_weights_hash(0, "native"),
        trained_weights_hash(8, "native"),
    );
    assert_eq!(
        version,
        obslearn::learner::NUMERICS_VERSION,
        "NUMERICS_VERSION was bumped: pin the new hashes here (feed-forward {got_ff}, LSTM-8 {got_lstm})"
    );
    assert_eq!(
        (got_ff.as_str(), got_lstm.as_str()),
        (ff, lstm),
        "the training arithmetic changed: bump learner::NUMERICS_VERSION and pin the new hashes"
    );
}

/// The portable numerics pin the same hashes on every machine (`tests/numerics.rs` shows why):
/// a change that moves any weight of their short run fails here on every CPU kind.
#[test]
fn the_portable_numerics_pin_the_arithmetic_on_every_machine() {
    const PINNED: (u32, &str, &str) = (1, "d5fc095a7672545c", "1e3284fecf5354c6");
    let (got_ff, got_lstm) = (
        trained_weights_hash(0, "portable"),
        trained_weights_hash(8, "portable"),
    );
    assert_eq!(
        PINNED.0,
        obslearn::learner::NUMERICS_VERSION,
        "NUMERICS_VERSION was bumped: pin the new portable hashes here (feed-forward {got_ff}, LSTM-8 {got_lstm})"
    );
    assert_eq!(
        (got_ff.as_str(), got_lstm.as_str()),
        (PINNED.1, PINNED.2),
        "the portable training arithmetic changed: bump learner::NUMERICS_VERSION and pin the new hashes"
    );
}

/// A job's results do not depend on its thread count: with two threads the large matrix
/// products are split by rows between them (`host_kernels::gemm_raw`), each row computed as
/// one thread computes it. Full-size networks at 64 environments, so that the products are
/// large enough to split: the local view with an LSTM (dense trunk) and the global view
/// (sparse trunk).
#[test]
fn thread_count_does_not_change_training() {
    for (view, level, memory) in [("local", "3", "32"), ("global", "1", "0")] {
        let run = |threads: &str| {
            let dir = scratch(&format!("threads-{view}-{threads}"));
            let out = std::process::Command::new(env!("CARGO_BIN_EXE_obslearn"))
                .args(["train", "--view", view, "--level", level, "--channels", "LAGT"])
                .args(["--memory", memory, "--num-envs", "64", "--steps", "6400"])
                .args([
                    "--threads",
                    threads,
                    "--seed",
                    "3",
                    "--save",
                    dir.to_str().unwrap(),
                ])
                .output()
                .unwrap();
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            let (config, obs_shape) = checkpoint::saved_learner(&dir).unwrap();
            let agent = checkpoint::load(&dir, config, obs_shape, burn::prelude::Device::flex()).unwrap();
            let _ = std::fs::remove_dir_all(dir);
            (printed_results(&out.stdout), weight_bits(&agent.model))
        };
        let (one, two) = (run("1"), run("2"));
        assert!(one.0.len() >= 2, "a summary and an evaluation: {:?}", one.0);
        assert_eq!(one.0, two.0, "{view} view: what the runs print differs");
        assert!(one.1 == two.1, "{view} view: the trained weights differ");
    }
}

/// The fused RMSProp takes burn's steps bit for bit, from the first step (no state yet) on,
/// on a layer as large as the global view's fully connected one.
#[test]
fn fused_rmsprop_steps_as_burns_rmsprop() {
    let config = LearnerConfig::default();
    let train_device = Device::flex().autodiff();
    train_device.seed(3);
    let layer = LinearConfig::new(5600, 256).init(&train_device);
    let (mut ours, mut burns) = (layer.clone(), layer);
    let mut fused = rmsprop(&config);
    let mut reference: ModuleOptimizer = RmsPropConfig::new()
        .with_alpha(config.rmsprop_alpha)
        .with_epsilon(config.rmsprop_epsilon)
        .with_momentum(0.0)
        .init();
    for step in 0..3 {
        let x = Tensor::<2>::random(
            [80, 5600],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &train_device,
        );
        let grads = |layer: &burn::nn::Linear| {
            GradientsParams::from_grads(layer.forward(x.clone()).powi_scalar(2).sum().backward(), layer)
        };
        let (g_ours, g_burns) = (grads(&ours), grads(&burns));
        ours = fused.step(config.learning_rate, ours, g_ours);
        burns = reference.step(config.learning_rate, burns, g_burns);
        assert!(
            weight_bits(&ours) == weight_bits(&burns),
            "step {step}: the weights differ"
        );
    }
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
        save: Some(dir.to_path_buf()),
        evaluation_episodes: 8,
    };
    let summary = train(&args, false).unwrap();
    let (steps, success) = summary.evaluation.expect("an evaluation after training");
    assert!(
        (1.0..=100.0).contains(&steps) && (0.0..=1.0).contains(&success),
        "{summary:?}"
    );
    let device = burn::prelude::Device::flex();
    let loaded = checkpoint::load(&dir, tiny(0), [4, 13, 13], device.clone()).unwrap();
    assert_eq!(loaded.global_step, 400);
    assert_eq!(
        loaded.num_params(),
        Agent::new(tiny(0), [4, 13, 13], device.clone(), 0).num_params()
    );

    // `load` reads every saved value before it returns: the folder may go at once (burn's own
    // file loading reads on first use, and using a loaded agent whose folder was removed panicked).
    let copy = scratch("checkpoint-copy");
    for file in ["checkpoint.json", "model.bpk", "optimizer.bpk"] {
        std::fs::copy(dir.join(file), copy.join(file)).unwrap();
    }
    let from_copy = checkpoint::load(&copy, tiny(0), [4, 13, 13], device.clone()).unwrap();
    std::fs::remove_dir_all(&copy).unwrap();
    assert_eq!(weight_bits(&from_copy.model), weight_bits(&loaded.model));
    // Saving reads every value, the optimiser's statistics with them (burn writes those in no
    // fixed order, so only the network's file is compared; the resume tests check the statistics).
    checkpoint::save(&from_copy, &copy).unwrap();
    assert!(
        std::fs::read(copy.join("model.bpk")).unwrap() == std::fs::read(dir.join("model.bpk")).unwrap(),
        "the network's file changed in a load and a save"
    );
    let _ = std::fs::remove_dir_all(&copy);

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

    // A truncated network or optimiser file is refused, naming it, not used.
    for file in ["model.bpk", "optimizer.bpk"] {
        let path = dir.join(file);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let err = checkpoint::load(&dir, tiny(0), [4, 13, 13], device.clone())
            .err()
            .expect("a truncated file");
        assert!(format!("{err:#}").contains(file), "{err:#}");
        std::fs::write(&path, bytes).unwrap();
    }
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

/// One update at a learning rate of 1e38 leaves infinite weights; they are not saved as a
/// finished learner.
#[test]
fn a_diverged_learner_is_not_saved() {
    let dir = scratch("diverged");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .args([
            "train",
            "--steps",
            "40",
            "--num-envs",
            "8",
            "--hidden",
            "16",
            "--threads",
            "1",
        ])
        .args(["--learning-rate", "1e38", "--save", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("diverged") || stderr.contains("became"),
        "{stderr}"
    );
    assert!(!dir.join("model.bpk").exists());
    let _ = std::fs::remove_dir_all(dir);
}
