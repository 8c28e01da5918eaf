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
    pub behaviour: Behaviour,
}

/// What the learner did around the teacher, over an evaluation's episodes: the paper's
/// qualitative claims ("seeks the teacher, then follows it"; without it "not even attempting
/// to leave the spawning room") as numbers. Measured whether the teacher is shown or masked
/// (it walks either way). NaN where no episode gives the quantity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Behaviour {
    /// Mean over episodes of the mean grid (Manhattan) distance between learner and teacher.
    pub teacher_distance: f64,
    /// Mean fraction of an episode's steps with the teacher inside the learner's local window
    /// (`local_radius`, whatever the view).
    pub teacher_in_window: f64,
    /// Mean first step with the teacher inside the window, over the episodes where it came.
    pub first_sight_step: f64,
    /// Fraction of episodes in which the learner left the spawn room (a door cell is not out).
    pub left_spawn_room: f64,
    /// Mean steps from the teacher standing on the goal to the learner reaching it, over the
    /// successful episodes in which the teacher was there first.
    pub steps_after_teacher: f64,
}

/// One episode's running behaviour.
#[derive(Clone, Copy, Default)]
struct EpisodeBehaviour {
    steps: u32,
    distance: u64,
    in_window: u32,
    first_sight: Option<u32>,
    left_spawn_room: bool,
    teacher_on_goal: Option<u32>,
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { f64::NAN } else { sum / n as f64 }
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
    let layout = actor.env.layout.clone();
    let in_spawn_room_or_door: Vec<bool> = (0..layout.cells())
        .map(|c| layout.spawn_cells.contains(&c) || layout.doors.contains(&c))
        .collect();
    let radius = world.local_radius;
    let mut first: Vec<Option<(u32, bool)>> = vec![None; episodes];
    let mut behaviour = vec![EpisodeBehaviour::default(); episodes];
    while first.iter().any(Option::is_none) {
        for (b, env) in actor.env.envs().iter().enumerate() {
            if first[b].is_some() {
                continue;
            }
            let (lr, lc) = layout.row_col(env.learner);
            let (tr, tc) = layout.row_col(env.teacher);
            let (dr, dc) = (lr.abs_diff(tr), lc.abs_diff(tc));
            // A teacher that has left the board (`TeacherAtGoal::Vanish`) is seen nowhere.
            let seen = env.teacher_present() && dr <= radius && dc <= radius;
            let e = &mut behaviour[b];
            e.steps += 1;
            e.distance += (dr + dc) as u64;
            e.in_window += u32::from(seen);
            if seen {
                e.first_sight.get_or_insert(env.steps);
            }
            e.left_spawn_room |= !in_spawn_room_or_door[env.learner];
            if env.teacher == env.goal(&layout) {
                e.teacher_on_goal.get_or_insert(env.steps);
            }
        }
        actor.act(model);
        for e in actor.env.finished() {
            first[e.env].get_or_insert((e.steps, e.success));
        }
    }
    let done: Vec<(u32, bool)> = first.into_iter().flatten().collect();
    let per_episode = || behaviour.iter().zip(&done);
    Evaluation {
        episodes,
        mean_steps: done.iter().map(|&(s, _)| f64::from(s)).sum::<f64>() / episodes as f64,
        success_rate: done.iter().filter(|&&(_, ok)| ok).count() as f64 / episodes as f64,
        behaviour: Behaviour {
            teacher_distance: mean(behaviour.iter().map(|e| e.distance as f64 / f64::from(e.steps))),
            teacher_in_window: mean(
                behaviour
                    .iter()
                    .map(|e| f64::from(e.in_window) / f64::from(e.steps)),
            ),
            first_sight_step: mean(behaviour.iter().filter_map(|e| e.first_sight).map(f64::from)),
            left_spawn_room: mean(behaviour.iter().map(|e| f64::from(u8::from(e.left_spawn_room)))),
            steps_after_teacher: mean(per_episode().filter_map(|(e, &(steps, success))| {
                Some(f64::from(steps - e.teacher_on_goal.filter(|_| success)?))
            })),
        },
    }
}
