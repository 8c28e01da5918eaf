//! Reference steps-to-goal for each level: the oracle that sees the goal, and the best blind
//! tour with perfect memory. Exact for the spec's spawn and goal distributions. Also the
//! chance level of a success rate: the uniform random policy's, by simulation.

use super::batch::BatchEnv;
use super::config::{Channels, View, WorldConfig};
use super::layout::{ACTIONS, Layout, Level};
use super::rng::Rng;

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Reference {
    pub level: Level,
    /// Expected BFS distance from spawn to goal.
    pub oracle: f64,
    /// Expected steps of the minimum-latency visiting order of all goal sites; `None` where the
    /// exact computation is out of reach (rooms9: 36 sites).
    pub blind_tour: Option<f64>,
}

/// Beyond this many sites the subset DP (2^n * n states) is too large to be worth it.
const MAX_EXACT_SITES: usize = 20;

pub fn reference(level: Level) -> Reference {
    let layout = Layout::new(level);
    Reference {
        level,
        oracle: oracle(&layout),
        blind_tour: blind_tour(&layout),
    }
}

/// The success rate of the uniform random policy within `level`'s step limit, over `episodes`
/// simulated episodes from a fixed seed: the chance level of a success-rate figure.
pub fn random_policy_success(level: Level, episodes: usize) -> f64 {
    const ENVS: usize = 64;
    let mut batch = BatchEnv::new(WorldConfig::new(level, View::Local, Channels::LA), ENVS, 0);
    let mut rng = Rng::derive(0, "random policy", 0);
    let mut actions = [0; ENVS];
    let (mut ended, mut successes) = (0, 0);
    while ended < episodes {
        actions.iter_mut().for_each(|a| *a = rng.below(ACTIONS));
        batch.step(&actions);
        for episode in batch.finished().iter().take(episodes - ended) {
            ended += 1;
            successes += usize::from(episode.success);
        }
    }
    successes as f64 / episodes as f64
}

/// Sites the goal can be drawn from when the learner spawns on `spawn`.
fn candidate_sites(layout: &Layout, spawn: usize) -> Vec<usize> {
    (0..layout.goal_sites.len())
        .filter(|&s| layout.goal_sites[s] != spawn)
        .collect()
}

pub fn oracle(layout: &Layout) -> f64 {
    let per_spawn = layout.spawn_cells.iter().map(|&spawn| {
        let sites = candidate_sites(layout, spawn);
        let total: f64 = sites
            .iter()
            .map(|&s| f64::from(layout.distance_to_site[s][spawn]))
            .sum();
        total / sites.len() as f64
    });
    per_spawn.sum::<f64>() / layout.spawn_cells.len() as f64
}

pub fn blind_tour(layout: &Layout) -> Option<f64> {
    if layout.goal_sites.len() > MAX_EXACT_SITES {
        return None;
    }
    let per_spawn = layout.spawn_cells.iter().map(|&spawn| {
        let sites = candidate_sites(layout, spawn);
        let from_spawn: Vec<u32> = sites
            .iter()
            .map(|&s| u32::from(layout.distance_to_site[s][spawn]))
            .collect();
        let between: Vec<Vec<u32>> = sites
            .iter()
            .map(|&a| {
                sites
                    .iter()
                    .map(|&b| u32::from(layout.distance_to_site[b][layout.goal_sites[a]]))
                    .collect()
            })
            .collect();
        f64::from(min_latency(&from_spawn, &between)) / sites.len() as f64
    });
    Some(per_spawn.sum::<f64>() / layout.spawn_cells.len() as f64)
}

/// The minimum over visiting orders of the sum of first-arrival times. Each leg's length is
/// paid once by every site still unvisited, which makes the cost additive over the DP.
fn min_latency(from_start: &[u32], between: &[Vec<u32>]) -> u32 {
    let n = from_start.len();
    let full = (1usize << n) - 1;
    let mut best = vec![u32::MAX; (1 << n) * n];
    for j in 0..n {
        best[(1 << j) * n + j] = from_start[j] * n as u32;
    }
    for mask in 1..=full {
        let remaining = (n - mask.count_ones() as usize) as u32;
        for last in (0..n).filter(|&l| mask & (1 << l) != 0) {
            let cost = best[mask * n + last];
            if cost == u32::MAX || remaining == 0 {
                continue;
            }
            for next in (0..n).filter(|&x| mask & (1 << x) == 0) {
                let slot = &mut best[(mask | 1 << next) * n + next];
                *slot = (*slot).min(cost + between[last][next] * remaining);
            }
        }
    }
    (0..n)
        .map(|l| best[full * n + l])
        .min()
        .expect("at least one site")
}
