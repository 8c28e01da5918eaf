//! Resuming a stage part-way: the learner (a checkpoint) and the actor (environments mid-episode,
//! action stream, recurrent state) at an update boundary. A2C continues from them exactly as if
//! it had never stopped; A3C does not save them (its update order is not reproducible anyway).

use std::fs;
use std::path::Path;

use anyhow::{Context, Result, anyhow};
use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use super::agent::Agent;
use super::checkpoint;
use super::config::LearnerConfig;
use super::rollout::{Actor, ActorState};

const LEARNER: &str = "learner";
const ACTOR: &str = "actor.json";

/// Where a stage stopped: steps done and the actor's state then.
#[derive(Serialize, Deserialize)]
pub struct StageResume {
    pub stage_step: u64,
    pub(super) actor: ActorState,
}

/// Writes what resuming needs into `dir` (created; the caller makes the whole folder atomic).
pub fn save(dir: &Path, agent: &Agent, actor: &Actor, stage_step: u64) -> Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    checkpoint::save(agent, &dir.join(LEARNER))?;
    let resume = StageResume {
        stage_step,
        actor: actor.save_state(),
    };
    fs::write(dir.join(ACTOR), serde_json::to_vec(&resume)?)
        .with_context(|| format!("writing {}", dir.join(ACTOR).display()))
}

/// The learner and the stage position saved in `dir` by `save`.
pub fn load(
    dir: &Path,
    config: LearnerConfig,
    obs_shape: [usize; 3],
    device: Device,
) -> Result<(Agent, StageResume)> {
    let agent = checkpoint::load(&dir.join(LEARNER), config, obs_shape, device)?;
    let path = dir.join(ACTOR);
    let text = fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    let resume =
        serde_json::from_slice(&text).map_err(|e| anyhow!("{}: not a saved actor: {e}", path.display()))?;
    Ok((agent, resume))
}
