//! Saving and loading the learner: burn records of the network and of RMSProp's statistics,
//! plus a small manifest that says which network they belong to.

use std::fs;
use std::path::Path;

use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::prelude::Device;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};

use super::agent::Agent;
use super::config::{LearnerConfig, NetworkConfig};
use super::model::ActorCritic;

const MODEL: &str = "model.bpk";
const OPTIMIZER: &str = "optimizer.bpk";
const META: &str = "checkpoint.json";

/// Bumped when the network's parameters change shape or order. 2: convolutions as `Conv3x3`
/// (`[9 x channels, outputs]` matrices, channels-last flattening before the fully connected layer).
const PARAMETER_LAYOUT: u32 = 2;

#[derive(Serialize, Deserialize, PartialEq, Debug)]
struct Meta {
    /// Absent in checkpoints written before it existed (layout 1: burn `Conv2d` weights).
    #[serde(default = "first_layout")]
    parameter_layout: u32,
    obs_shape: [usize; 3],
    memory: usize,
    network: NetworkConfig,
    global_step: u64,
    updates: u64,
}

fn first_layout() -> u32 {
    1
}

fn meta_of(config: &LearnerConfig, obs_shape: [usize; 3]) -> Meta {
    Meta {
        parameter_layout: PARAMETER_LAYOUT,
        obs_shape,
        memory: config.memory,
        network: config.network.clone(),
        global_step: 0,
        updates: 0,
    }
}

/// Counts the weights that are NaN or infinite.
struct NonFinite(usize);

impl burn::module::ModuleVisitor for NonFinite {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<burn::prelude::Tensor<D>>) {
        let values = param.val().into_data();
        self.0 += values.iter::<f32>().filter(|v| !v.is_finite()).count();
    }
}

/// Writes the checkpoint into `dir` atomically: a sibling temporary folder, then a rename, so a
/// killed process leaves either the old checkpoint or the new one. Refuses a diverged network:
/// a stage whose weights are not all finite is not finished.
pub fn save(agent: &Agent, dir: &Path) -> Result<()> {
    let mut non_finite = NonFinite(0);
    agent.model.visit(&mut non_finite);
    if non_finite.0 > 0 {
        bail!(
            "the learner diverged: {} weights are NaN or infinite at step {}; not saved",
            non_finite.0,
            agent.global_step
        );
    }
    let tmp = dir.with_extension("tmp");
    if tmp.exists() {
        fs::remove_dir_all(&tmp)?;
    }
    fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    agent
        .model
        .clone()
        .save_file(tmp.join(MODEL))
        .map_err(|e| anyhow::anyhow!("saving the network: {e:?}"))?;
    agent
        .optimizer
        .save(tmp.join(OPTIMIZER))
        .map_err(|e| anyhow::anyhow!("saving the optimiser: {e:?}"))?;
    let meta = Meta {
        global_step: agent.global_step,
        updates: agent.updates,
        ..meta_of(&agent.config, agent.obs_shape)
    };
    fs::write(tmp.join(META), serde_json::to_vec_pretty(&meta)?)?;
    crate::atomic::replace_dir(&tmp, dir)
}

/// The learner config a checkpoint's network was built with (the defaults, with its memory
/// and network), and its observation shape: enough to load it without knowing its run.
pub fn saved_learner(dir: &Path) -> Result<(LearnerConfig, [usize; 3])> {
    let meta = read_meta(dir)?;
    let config = LearnerConfig {
        memory: meta.memory,
        network: meta.network,
        ..LearnerConfig::default()
    };
    Ok((config, meta.obs_shape))
}

/// The manifest of the checkpoint in `dir`.
fn read_meta(dir: &Path) -> Result<Meta> {
    let meta_path = dir.join(META);
    let text = fs::read_to_string(&meta_path).with_context(|| format!("reading {}", meta_path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{} is not a checkpoint manifest", meta_path.display()))
}

/// Loads a checkpoint into a learner of `config` and `obs_shape`; a checkpoint of another
/// network shape is refused with an error that says which. Every saved value is read before
/// this returns, so the folder may be removed or rewritten at once.
pub fn load(dir: &Path, config: LearnerConfig, obs_shape: [usize; 3], device: Device) -> Result<Agent> {
    let meta = read_meta(dir)?;
    if meta.parameter_layout != PARAMETER_LAYOUT {
        bail!(
            "checkpoint {} was written by an obslearn whose network stores its parameters differently (layout {}, this one reads {PARAMETER_LAYOUT}); run the job again from its start (delete its folder)",
            dir.display(),
            meta.parameter_layout
        );
    }
    let wanted = meta_of(&config, obs_shape);
    if (meta.obs_shape, meta.memory, &meta.network) != (wanted.obs_shape, wanted.memory, &wanted.network) {
        bail!(
            "checkpoint {} holds a network for observations {:?}, memory {}, {:?}; this run needs observations {:?}, memory {}, {:?}",
            dir.display(),
            meta.obs_shape,
            meta.memory,
            meta.network,
            wanted.obs_shape,
            wanted.memory,
            wanted.network
        );
    }
    let mut agent = Agent::new(config, obs_shape, device, 0);
    agent.model = load_model(dir, agent.model)?;
    let optimizer = std::mem::replace(&mut agent.optimizer, super::optimize::rmsprop(&agent.config));
    let path = dir.join(OPTIMIZER);
    agent.optimizer = optimizer
        .from_bytes(read_whole(&path)?)
        .map_err(|e| anyhow::anyhow!("{}: unreadable optimiser state: {e:?}", path.display()))?;
    agent.global_step = meta.global_step;
    agent.updates = meta.updates;
    Ok(agent)
}

fn load_model(dir: &Path, model: ActorCritic) -> Result<ActorCritic> {
    let path = dir.join(MODEL);
    ModuleRecord::from_bytes(read_whole(&path)?)
        .and_then(|record| model.try_load_record(record))
        .map_err(|e| anyhow::anyhow!("{}: cannot load the network: {e:?}", path.display()))
}

/// The whole file in memory. burn's own file loading (`try_load_file`, `ModuleOptimizer::load`)
/// reads the values lazily, on their first use: a folder removed after loading made that use
/// panic, and a file rewritten in between would have been read at the old offsets.
fn read_whole(path: &Path) -> Result<Bytes> {
    let bytes = fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(Bytes::from_bytes_vec(bytes))
}
