//! Runs one curriculum stage with whichever algorithm the config names.

use anyhow::{Result, bail};

use super::agent::Agent;
use super::config::Algorithm;
use super::resume::StageResume;
use super::rollout::Episode;
use super::stage::{Progress, StageSpec, stage_actor};
use super::{a2c, a3c};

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
