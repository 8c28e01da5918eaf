//! What a stage of training is and what its loops (`a2c`, `a3c`) tell their caller: the stage's
//! description, the progress report after each update, and the environments of an actor.

use std::path::Path;

use anyhow::{Result, bail};

use super::agent::Agent;
use super::model::ActorCritic;
use super::optimize::UpdateStats;
use super::rollout::{Actor, Episode};
use crate::world::{BatchEnv, Rng, WorldConfig};

/// One stage of training: a world, a step budget, a masking schedule, a seed.
#[derive(Clone, Debug)]
pub struct StageSpec {
    pub world: WorldConfig,
    pub steps: u64,
    /// Teacher-masking probabilities, each held for an equal share of the stage; empty = never.
    pub masking: Vec<f64>,
    /// Seeds this stage's environment and action streams.
    pub seed: u64,
}

impl StageSpec {
    pub fn mask_probability(&self, fraction: f64) -> f64 {
        if self.masking.is_empty() {
            return 0.0;
        }
        let i = (fraction * self.masking.len() as f64) as usize;
        self.masking[i.min(self.masking.len() - 1)]
    }
}

/// What the trainer tells its caller after every update.
pub struct Progress<'a> {
    pub global_step: u64,
    pub stage_step: u64,
    /// Episodes finished since the previous report.
    pub episodes: &'a [Episode],
    pub stats: UpdateStats,
    /// Environment steps per second over the stage so far, acting and learning included.
    pub steps_per_second: f64,
    /// The network after this update (for evaluations).
    pub model: &'a ActorCritic,
    /// Saves into a folder what resuming the stage from this update needs (`resume::save`);
    /// `None` where resuming part-way is not offered (A3C).
    pub save_resume: Option<&'a SaveResume<'a>>,
}

/// Writes a resume point into the folder it is given.
pub type SaveResume<'a> = dyn Fn(&Path) -> Result<()> + 'a;

/// The environments of actor `index` of a stage.
pub fn stage_actor(agent: &Agent, stage: &StageSpec, index: u64) -> Result<Actor> {
    let env = BatchEnv::new(
        stage.world.clone(),
        agent.config.num_envs,
        Rng::derive(stage.seed, "envs", index).next_u64(),
    );
    if env.obs_shape() != agent.obs_shape {
        bail!(
            "level {} with a {:?} view gives observations of shape {:?}, but the network was built for {:?}",
            stage.world.level,
            stage.world.view,
            env.obs_shape(),
            agent.obs_shape
        );
    }
    Ok(Actor::new(
        env,
        &agent.acting_model(),
        Rng::derive(stage.seed, "actions", index),
        &agent.device,
    ))
}
