//! Evaluation: fresh episodes under the current policy, without learning.

use burn::prelude::Device;

use super::model::ActorCritic;
use super::rollout::Actor;
use crate::world::{BatchEnv, Rng, WorldConfig};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Evaluation {
    pub episodes: usize,
    pub mean_steps: f64,
    pub success_rate: f64,
}

/// `n` fresh environments, all with the teacher masked or all with it shown, and an actor.
pub fn evaluation_actor(
    model: &ActorCritic,
    device: &Device,
    world: &WorldConfig,
    n: usize,
    teacher_masked: bool,
    seed: u64,
) -> Actor {
    let mut env = BatchEnv::new(world.clone(), n, seed);
    env.set_mask_probability(if teacher_masked { 1.0 } else { 0.0 });
    env.reset_all();
    Actor::new(env, model, Rng::derive(seed, "eval-actions", 0), device)
}

/// Runs `episodes` episodes (one per environment, in parallel) with actions sampled from
/// `model`'s policy; `teacher_masked` hides the teacher in every episode.
pub fn evaluate(
    model: &ActorCritic,
    device: &Device,
    world: &WorldConfig,
    episodes: usize,
    teacher_masked: bool,
    seed: u64,
) -> Evaluation {
    let mut actor = evaluation_actor(model, device, world, episodes, teacher_masked, seed);
    let mut first: Vec<Option<(u32, bool)>> = vec![None; episodes];
    while first.iter().any(Option::is_none) {
        actor.act(model);
        for e in actor.env.finished() {
            first[e.env].get_or_insert((e.steps, e.success));
        }
    }
    let done: Vec<(u32, bool)> = first.into_iter().flatten().collect();
    Evaluation {
        episodes,
        mean_steps: done.iter().map(|&(s, _)| f64::from(s)).sum::<f64>() / episodes as f64,
        success_rate: done.iter().filter(|&&(_, ok)| ok).count() as f64 / episodes as f64,
    }
}
