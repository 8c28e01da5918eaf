//! Runs one curriculum stage with whichever algorithm the config names.

use std::path::Path;

use anyhow::{Result, bail};

use super::agent::Agent;
use super::config::Algorithm;
use super::model::ActorCritic;
use super::optimize::UpdateStats;
use super::resume::StageResume;
use super::rollout::{Actor, Episode};
use super::{a2c, a3c};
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

/// Trains `agent` for `stage.steps` environment steps, or for what is left of them after
/// `resume`; `on_update` returns false to stop early.
pub fn train_stage(
    agent: &mut Agent,
    stage: &StageSpec,
    resume: Option<StageResume>,
    on_update: &mut dyn FnMut(&Progress) -> bool,
) -> Result<()> {
    if stage.steps == 0 {
        bail!("a stage needs a positive number of steps");
    }
    match (agent.config.algorithm, resume) {
        (Algorithm::A2c, resume) => {
            let mut actor = stage_actor(agent, stage, 0)?;
            let mut steps_done = 0;
            if let Some(resume) = resume {
                actor
                    .restore_state(resume.actor)
                    .map_err(|why| anyhow::anyhow!("cannot resume the stage: {why}"))?;
                steps_done = resume.stage_step;
            }
            a2c::train(agent, &mut actor, stage, steps_done, on_update)
        }
        (Algorithm::A3c, None) => a3c::train(agent, stage, on_update),
        (Algorithm::A3c, Some(_)) => bail!("A3C stages restart from their beginning"),
    }
}

/// Steps to goal and success of the last `capacity` episodes, for progress lines and tests.
pub struct RecentEpisodes {
    capacity: usize,
    steps: std::collections::VecDeque<(u32, bool)>,
}

impl RecentEpisodes {
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity,
            steps: std::collections::VecDeque::with_capacity(capacity),
        }
    }

    pub fn push(&mut self, episode: &Episode) {
        if self.steps.len() == self.capacity {
            self.steps.pop_front();
        }
        self.steps
            .push_back((episode.result.steps, episode.result.success));
    }

    pub fn len(&self) -> usize {
        self.steps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    pub fn mean_steps(&self) -> f64 {
        self.steps.iter().map(|&(s, _)| f64::from(s)).sum::<f64>() / self.steps.len().max(1) as f64
    }

    pub fn success_rate(&self) -> f64 {
        self.steps.iter().filter(|&&(_, ok)| ok).count() as f64 / self.steps.len().max(1) as f64
    }
}
