//! Runs one curriculum stage with whichever algorithm the config names.

use anyhow::{Result, bail};

use super::agent::Agent;
use super::backend;
use super::config::Algorithm;
use super::resume::StageResume;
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
            // A second thread takes half of the large products (nothing with one thread).
            let _busy = backend::keep_workers_busy();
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
