//! One episode's dynamics: spawn, learner and teacher moves, reward, step limit.

use super::config::{TeacherConfig, TeacherGoal, TeacherStart};
use super::layout::{ACTIONS, Layout};
use super::rng::Rng;

/// The state of one environment between steps (serialisable, so a stage can resume part-way).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Env {
    pub rng: Rng,
    pub learner: usize,
    pub teacher: usize,
    /// Index into `Layout::goal_sites`.
    pub goal_site: usize,
    /// Index of the site the teacher walks to (the goal, or its opposite).
    pub teacher_site: usize,
    pub steps: u32,
    pub teacher_masked: bool,
}

/// What one step did to one environment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepResult {
    pub reward: f32,
    pub reached_goal: bool,
    pub done: bool,
}

impl Env {
    pub fn new(rng: Rng) -> Self {
        Self {
            rng,
            learner: 0,
            teacher: 0,
            goal_site: 0,
            teacher_site: 0,
            steps: 0,
            teacher_masked: false,
        }
    }

    pub fn goal(&self, layout: &Layout) -> usize {
        layout.goal_sites[self.goal_site]
    }

    /// Draws a new episode, in the order the reference numbers assume: learner, goal, teacher,
    /// then the masking coin.
    pub fn reset(&mut self, layout: &Layout, teacher: &TeacherConfig, mask_probability: f64) {
        self.learner = layout.spawn_cells[self.rng.below(layout.spawn_cells.len())];
        let learner_on_site = layout.goal_sites.contains(&self.learner);
        let mut pick = self
            .rng
            .below(layout.goal_sites.len() - usize::from(learner_on_site));
        self.goal_site = layout
            .goal_sites
            .iter()
            .position(|&s| {
                if s == self.learner {
                    return false;
                }
                let hit = pick == 0;
                pick = pick.wrapping_sub(1);
                hit
            })
            .expect("a goal site other than the learner's cell");
        let goal = self.goal(layout);
        self.teacher = match teacher.start {
            TeacherStart::OnLearner => self.learner,
            TeacherStart::SpawnRoom => {
                let goal_in_spawn = layout.spawn_cells.contains(&goal);
                let mut k = self
                    .rng
                    .below(layout.spawn_cells.len() - usize::from(goal_in_spawn));
                *layout
                    .spawn_cells
                    .iter()
                    .find(|&&c| {
                        if c == goal {
                            return false;
                        }
                        let hit = k == 0;
                        k = k.wrapping_sub(1);
                        hit
                    })
                    .expect("a spawn cell other than the goal")
            }
        };
        self.teacher_site = match teacher.goal {
            TeacherGoal::Same => self.goal_site,
            TeacherGoal::Opposite => Layout::opposite_site(self.goal_site),
        };
        self.steps = 0;
        self.teacher_masked = self.rng.unit() < mask_probability;
    }

    /// Moves the learner by `action` and the teacher along its shortest path.
    #[inline]
    pub fn step(
        &mut self,
        layout: &Layout,
        teacher: &TeacherConfig,
        step_limit: u32,
        action: usize,
    ) -> StepResult {
        self.steps += 1;
        self.learner = layout.next[self.learner * ACTIONS + action];
        self.teacher = teacher_move(
            layout,
            &mut self.rng,
            self.teacher,
            self.teacher_site,
            teacher.noise,
        );
        let reached_goal = self.learner == self.goal(layout);
        StepResult {
            reward: if reached_goal { 1.0 } else { 0.0 },
            reached_goal,
            done: reached_goal || self.steps >= step_limit,
        }
    }
}

/// One teacher move: a uniformly random action with probability `noise`, else a uniformly chosen
/// action among those that shorten the BFS distance to `site`; it stays put once there.
#[inline]
pub fn teacher_move(layout: &Layout, rng: &mut Rng, cell: usize, site: usize, noise: f64) -> usize {
    let dist = &layout.distance_to_site[site];
    if dist[cell] == 0 {
        return cell;
    }
    if noise > 0.0 && rng.unit() < noise {
        return layout.next[cell * ACTIONS + rng.below(ACTIONS)];
    }
    let mut closer = [0usize; ACTIONS];
    let mut n = 0;
    for a in 0..ACTIONS {
        let c = layout.next[cell * ACTIONS + a];
        if dist[c] + 1 == dist[cell] {
            closer[n] = c;
            n += 1;
        }
    }
    closer[if n == 1 { 0 } else { rng.below(n) }]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::layout::{Level, UNREACHABLE};

    #[test]
    fn teacher_walks_exact_bfs_distance_for_every_pair() {
        for level in Level::ALL {
            let layout = Layout::new(level);
            let mut rng = Rng::new(3);
            for (site, &goal) in layout.goal_sites.iter().enumerate() {
                let dist = &layout.distance_to_site[site];
                for start in (0..layout.cells()).filter(|&c| dist[c] != UNREACHABLE) {
                    let (mut cell, mut steps) = (start, 0);
                    while cell != goal {
                        cell = teacher_move(&layout, &mut rng, cell, site, 0.0);
                        steps += 1;
                        assert!(steps <= dist[start], "{level}: overshoot");
                    }
                    assert_eq!(steps, dist[start]);
                    assert_eq!(
                        teacher_move(&layout, &mut rng, cell, site, 0.0),
                        goal,
                        "stays on goal"
                    );
                }
            }
        }
    }

    #[test]
    fn opposite_teacher_walks_to_the_opposite_site() {
        let layout = Layout::new(Level::L3);
        let teacher = TeacherConfig {
            goal: TeacherGoal::Opposite,
            ..Default::default()
        };
        let mut env = Env::new(Rng::new(11));
        for _ in 0..200 {
            env.reset(&layout, &teacher, 0.0);
            let target = layout.goal_sites[Layout::opposite_site(env.goal_site)];
            for _ in 0..40 {
                env.teacher = teacher_move(&layout, &mut env.rng, env.teacher, env.teacher_site, 0.0);
            }
            assert_eq!(env.teacher, target);
            assert_ne!(target, env.goal(&layout));
        }
    }

    #[test]
    fn spawn_distribution_follows_the_spec() {
        let layout = Layout::new(Level::L1);
        let teacher = TeacherConfig::default();
        let mut env = Env::new(Rng::new(5));
        let mut goal_counts = vec![0usize; layout.goal_sites.len()];
        for _ in 0..40_000 {
            env.reset(&layout, &teacher, 0.0);
            assert!(layout.spawn_cells.contains(&env.learner));
            assert!(layout.spawn_cells.contains(&env.teacher));
            assert_ne!(env.goal(&layout), env.learner);
            assert_ne!(env.goal(&layout), env.teacher);
            goal_counts[env.goal_site] += 1;
        }
        // Sites in room (0,0) are excluded when the learner spawns on them (4 of 25 cells each).
        for (i, &c) in goal_counts.iter().enumerate() {
            let p = if i < 4 {
                (21.0 / 25.0) / 8.0 + (3.0 / 25.0) / 7.0
            } else {
                (21.0 / 25.0) / 8.0 + (4.0 / 25.0) / 7.0
            };
            let expected = 40_000.0 * p;
            assert!(
                (c as f64 - expected).abs() < 5.0 * expected.sqrt(),
                "site {i}: {c} vs {expected}"
            );
        }
    }

    #[test]
    fn teacher_on_learner_option() {
        let layout = Layout::new(Level::L2);
        let teacher = TeacherConfig {
            start: TeacherStart::OnLearner,
            ..Default::default()
        };
        let mut env = Env::new(Rng::new(9));
        for _ in 0..100 {
            env.reset(&layout, &teacher, 0.0);
            assert_eq!(env.teacher, env.learner);
        }
    }
}
