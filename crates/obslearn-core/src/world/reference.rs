//! Reference steps-to-goal for each level: the oracle that sees the goal, and the best blind
//! tour with perfect memory. Exact for the spec's spawn and goal distributions where the
//! subset DP is within reach; beyond it, an upper bound from a good tour. Also the chance
//! level of a success rate: the uniform random policy's, by simulation.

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
    /// Where `blind_tour` is out of reach: the expected steps of a good visiting order found
    /// by local search, an upper bound on the best blind tour (the best is at most this);
    /// `None` where that too is (a map with thousands of spawn cells and hundreds of sites).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub blind_tour_at_most: Option<f64>,
}

/// Beyond this many sites the subset DP (2^n * n states) is too large to be worth it.
const MAX_EXACT_SITES: usize = 20;
/// Beyond this many steps of the DP over all spawn cells (spawns * 2^n * n^2; level 3 needs
/// about 4e8), the exact tour is left out.
const MAX_EXACT_WORK: f64 = 2e9;

/// Beyond this many steps of the bound's local search over all spawn cells (spawns * n^2 *
/// the sites a site may move past), the bound is left out too (rooms9 needs about 1e6).
const MAX_BOUND_WORK: f64 = 1e9;

pub fn reference(level: Level) -> Reference {
    let layout = Layout::new(level);
    let blind_tour = blind_tour(&layout);
    let n = layout.goal_sites.len();
    let bound_work = (layout.spawn_cells.len() * n * n * n.min(MAX_SITES_MOVED)) as f64;
    Reference {
        level,
        oracle: oracle(&layout),
        blind_tour_at_most: (blind_tour.is_none() && bound_work <= MAX_BOUND_WORK)
            .then(|| blind_tour_bound(&layout)),
        blind_tour,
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

/// Distances from `spawn` to each candidate site, and between them.
fn legs(layout: &Layout, spawn: usize) -> (Vec<u32>, Vec<Vec<u32>>) {
    let sites = candidate_sites(layout, spawn);
    let from_spawn = sites
        .iter()
        .map(|&s| u32::from(layout.distance_to_site[s][spawn]))
        .collect();
    let between = sites
        .iter()
        .map(|&a| {
            sites
                .iter()
                .map(|&b| u32::from(layout.distance_to_site[b][layout.goal_sites[a]]))
                .collect()
        })
        .collect();
    (from_spawn, between)
}

/// The mean over spawn cells of `latency(from_spawn, between)`, per candidate site.
fn mean_over_spawns(layout: &Layout, latency: impl Fn(&[u32], &[Vec<u32>]) -> u32) -> f64 {
    let per_spawn = layout.spawn_cells.iter().map(|&spawn| {
        let (from_spawn, between) = legs(layout, spawn);
        f64::from(latency(&from_spawn, &between)) / from_spawn.len() as f64
    });
    per_spawn.sum::<f64>() / layout.spawn_cells.len() as f64
}

pub fn blind_tour(layout: &Layout) -> Option<f64> {
    let n = layout.goal_sites.len();
    let work = layout.spawn_cells.len() as f64 * 2f64.powi(n as i32) * (n * n) as f64;
    if n > MAX_EXACT_SITES || work > MAX_EXACT_WORK {
        return None;
    }
    Some(mean_over_spawns(layout, min_latency))
}

/// An upper bound on `blind_tour`: each spawn's visiting order built nearest site first, then
/// improved by moving one site to another place in the order while that lowers its latency.
pub fn blind_tour_bound(layout: &Layout) -> f64 {
    mean_over_spawns(layout, good_latency)
}

/// Orders longer than this are improved by swapping neighbours only (moving any site is
/// cubic in the sites per pass).
const MAX_SITES_MOVED: usize = 64;

/// The sum of first-arrival times of visiting the sites in `order`.
fn latency(order: &[usize], from_start: &[u32], between: &[Vec<u32>]) -> u32 {
    let (mut clock, mut total) = (0, 0);
    for (i, &site) in order.iter().enumerate() {
        clock += if i == 0 {
            from_start[site]
        } else {
            between[order[i - 1]][site]
        };
        total += clock;
    }
    total
}

/// The latency of a good visiting order (`blind_tour_bound`).
fn good_latency(from_start: &[u32], between: &[Vec<u32>]) -> u32 {
    let n = from_start.len();
    let mut order = Vec::with_capacity(n);
    let mut left: Vec<usize> = (0..n).collect();
    while !left.is_empty() {
        let leg = |s: usize| order.last().map_or(from_start[s], |&at: &usize| between[at][s]);
        let k = (0..left.len())
            .min_by_key(|&k| leg(left[k]))
            .expect("a site left");
        order.push(left.remove(k));
    }
    let mut best = latency(&order, from_start, between);
    let reach = if n <= MAX_SITES_MOVED { n } else { 2 };
    let mut improved = true;
    while improved {
        improved = false;
        for from in 0..n {
            for to in (from.saturating_sub(reach - 1)..(from + reach).min(n)).filter(|&t| t != from) {
                let site = order.remove(from);
                order.insert(to, site);
                let this = latency(&order, from_start, between);
                if this < best {
                    best = this;
                    improved = true;
                } else {
                    let site = order.remove(to);
                    order.insert(from, site);
                }
            }
        }
    }
    best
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
