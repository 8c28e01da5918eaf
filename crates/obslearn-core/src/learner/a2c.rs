//! Synchronous advantage actor-critic (A2C): one learner steps a batch of environments for
//! `t_max` steps, then takes one RMSProp step on the n-step actor-critic loss of that unroll.

use std::path::Path;
use std::time::Instant;

use anyhow::{Result, bail};

use super::agent::Agent;
use super::optimize::{clipped_gradients, rollout_loss};
use super::resume;
use super::rollout::{Actor, Episode, Rollout};
use super::stage::{Progress, StageSpec};

/// `steps_done`: steps of this stage already taken before `agent` and `actor` were saved.
pub fn train(
    agent: &mut Agent,
    actor: &mut Actor,
    stage: &StageSpec,
    steps_done: u64,
    on_update: &mut dyn FnMut(&Progress) -> bool,
) -> Result<()> {
    let mut rollout = Rollout::default();
    let mut returns = Vec::new();
    let mut episodes: Vec<Episode> = Vec::new();
    let start_step = agent.global_step - steps_done;
    let started = Instant::now();
    while agent.global_step - start_step < stage.steps {
        let fraction = (agent.global_step - start_step) as f64 / stage.steps as f64;
        actor.env.set_mask_probability(stage.mask_probability(fraction));

        // 1. act: t_max steps of every environment with the current policy, keeping the
        //    forward passes (same weights) for the loss
        let acting = agent.acting_model();
        episodes.clear();
        actor.collect(
            &acting,
            Some(&agent.model),
            agent.config.t_max,
            &mut rollout,
            &mut episodes,
            &mut agent.global_step,
        );

        // 2. learn: n-step returns, actor-critic loss, clipped gradients, RMSProp
        let (loss, mut stats) = rollout_loss(
            &agent.model,
            &mut rollout,
            &agent.config,
            &agent.train_device,
            &mut returns,
        );
        if !stats.policy_loss.is_finite() || !stats.value_loss.is_finite() {
            bail!(
                "the loss became {} at step {}",
                stats.policy_loss + stats.value_loss,
                agent.global_step
            );
        }
        let (grads, norm) = clipped_gradients(loss, &agent.model, agent.config.max_grad_norm);
        // A NaN norm would skip the clip and apply the step: the learner has diverged.
        if !norm.is_finite() {
            bail!("the gradient norm became {norm} at step {}", agent.global_step);
        }
        stats.grad_norm = norm;
        agent.model = agent
            .optimizer
            .step(agent.config.learning_rate, agent.model.clone(), grads);
        agent.updates += 1;

        let (agent, actor) = (&*agent, &*actor);
        let stage_step = agent.global_step - start_step;
        let save_resume = |dir: &Path| resume::save(dir, agent, actor, stage_step);
        let progress = Progress {
            global_step: agent.global_step,
            stage_step,
            episodes: &episodes,
            stats,
            steps_per_second: (stage_step - steps_done) as f64 / started.elapsed().as_secs_f64(),
            model: &agent.model,
            save_resume: Some(&save_resume),
        };
        if !on_update(&progress) {
            break;
        }
    }
    Ok(())
}
