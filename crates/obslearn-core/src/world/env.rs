//! One episode's dynamics: spawn, learner and teacher moves, reward, step limit.

use super::config::{TeacherAtGoal, TeacherConfig, TeacherGoal, TeacherStart, WorldConfig};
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
    /// The teacher has left the board (`TeacherAtGoal::Vanish`): nothing shows it.
    #[serde(default)]
    pub teacher_gone: bool,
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
            teacher_gone: false,
        }
    }

    pub fn goal(&self, layout: &Layout) -> usize {
        layout.goal_sites[self.goal_site]
    }

    /// Draws a new episode, in the order the reference numbers assume: learner, goal, teacher,
    /// then the masking coin.
    pub fn reset(&mut self, layout: &Layout, world: &WorldConfig, mask_probability: f64) {
        let teacher = &world.teacher;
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
                let goal_in_spawn = layout.teacher_cells.contains(&goal);
                let mut k = self
                    .rng
                    .below(layout.teacher_cells.len() - usize::from(goal_in_spawn));
                *layout
                    .teacher_cells
                    .iter()
                    .find(|&&c| {
                        if c == goal {
                            return false;
                        }
                        let hit = k == 0;
                        k = k.wrapping_sub(1);
                        hit
                    })
                    .expect("a teacher start cell other than the goal (`MapCells::check`)")
            }
            TeacherStart::Anywhere => self.floor_cell(layout, |cell| cell != goal),
            TeacherStart::OutOfView => {
                let (r, (lr, lc)) = (world.local_radius, layout.row_col(self.learner));
                self.floor_cell(layout, |cell| {
                    let (row, col) = layout.row_col(cell);
                    cell != goal && (row.abs_diff(lr) > r || col.abs_diff(lc) > r)
                })
            }
        };
        self.teacher_site = match teacher.goal {
            TeacherGoal::Same => self.goal_site,
            TeacherGoal::Opposite => layout.opposite_site[self.goal_site],
        };
        self.steps = 0;
        self.teacher_gone = false;
        self.teacher_masked = self.rng.unit() < mask_probability;
    }

    /// A uniform floor cell for which `allowed` holds, by rejection (no allocation; a layout
    /// offers such a cell, `WorldConfig::validate_teacher` checks it).
    fn floor_cell(&mut self, layout: &Layout, allowed: impl Fn(usize) -> bool) -> usize {
        loop {
            let cell = self.rng.below(layout.cells());
            if !layout.wall[cell] && allowed(cell) {
                return cell;
            }
        }
    }

    /// Whether the teacher is on the board (it may still be masked from the learner).
    pub fn teacher_present(&self) -> bool {
        !self.teacher_gone
    }

    /// Moves the learner by `action` and the teacher along its shortest path.
    #[inline]
    pub fn step(&mut self, layout: &Layout, world: &WorldConfig, action: usize) -> StepResult {
        let teacher: &TeacherConfig = &world.teacher;
        self.steps += 1;
        self.learner = layout.next[self.learner * ACTIONS + action];
        if !self.teacher_gone && self.steps.is_multiple_of(teacher.every) {
            self.teacher = teacher_move(
                layout,
                &mut self.rng,
                self.teacher,
                self.teacher_site,
                teacher.noise,
            );
        }
        if teacher.at_goal == TeacherAtGoal::Vanish && self.teacher == layout.goal_sites[self.teacher_site] {
            self.teacher_gone = true;
        }
        let reached_goal = self.learner == self.goal(layout);
        StepResult {
            reward: if reached_goal { 1.0 } else { 0.0 },
            reached_goal,
            done: reached_goal || self.steps >= world.step_limit,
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
    use crate::world::config::{Channels, View};
    use crate::world::layout::{Level, UNREACHABLE};

    /// The global view of `level` with `teacher`.
    fn world(level: Level, teacher: TeacherConfig) -> WorldConfig {
        WorldConfig {
            teacher,
            ..WorldConfig::new(level, View::Global, Channels::LAGT)
        }
    }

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
        let teacher = world(
            Level::L3,
            TeacherConfig {
                goal: TeacherGoal::Opposite,
                ..Default::default()
            },
        );
        let mut env = Env::new(Rng::new(11));
        for _ in 0..200 {
            env.reset(&layout, &teacher, 0.0);
            let target = layout.goal_sites[layout.opposite_site[env.goal_site]];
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
        let teacher = world(Level::L1, TeacherConfig::default());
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
        let teacher = world(
            Level::L2,
            TeacherConfig {
                start: TeacherStart::OnLearner,
                ..Default::default()
            },
        );
        let mut env = Env::new(Rng::new(9));
        for _ in 0..100 {
            env.reset(&layout, &teacher, 0.0);
            assert_eq!(env.teacher, env.learner);
        }
    }

    #[test]
    fn a_teacher_anywhere_starts_on_any_floor_cell_but_the_goal() {
        let layout = Layout::new(Level::L3);
        let world = world(
            Level::L3,
            TeacherConfig {
                start: TeacherStart::Anywhere,
                ..Default::default()
            },
        );
        let mut env = Env::new(Rng::new(2));
        let mut outside_spawn_room = 0;
        for _ in 0..2000 {
            env.reset(&layout, &world, 0.0);
            assert!(!layout.wall[env.teacher]);
            assert_ne!(env.teacher, env.goal(&layout));
            outside_spawn_room += usize::from(!layout.spawn_cells.contains(&env.teacher));
        }
        // Level 3's four rooms (and doors): about 3/4 of the floor lies outside the spawn room.
        assert!((1300..1700).contains(&outside_spawn_room), "{outside_spawn_room}");
    }

    #[test]
    fn a_teacher_out_of_view_starts_outside_the_learners_window() {
        let layout = Layout::new(Level::L1);
        for radius in [2, 3] {
            let world = WorldConfig {
                local_radius: radius,
                ..world(
                    Level::L1,
                    TeacherConfig {
                        start: TeacherStart::OutOfView,
                        ..Default::default()
                    },
                )
            };
            let mut env = Env::new(Rng::new(4));
            for _ in 0..2000 {
                env.reset(&layout, &world, 0.0);
                let ((lr, lc), (tr, tc)) = (layout.row_col(env.learner), layout.row_col(env.teacher));
                assert!(
                    lr.abs_diff(tr) > radius || lc.abs_diff(tc) > radius,
                    "radius {radius}"
                );
                assert!(!layout.wall[env.teacher] && env.teacher != env.goal(&layout));
            }
        }
    }

    /// Steps `env` with a learner that stays put (an action into a wall where there is one,
    /// else any) until the episode ends or `steps` pass; the teacher's cells after each step.
    fn teacher_path(env: &mut Env, layout: &Layout, world: &WorldConfig, steps: usize) -> Vec<(usize, bool)> {
        let mut path = Vec::new();
        for _ in 0..steps {
            let stay = (0..ACTIONS)
                .find(|&a| layout.next[env.learner * ACTIONS + a] == env.learner)
                .unwrap_or(0);
            if env.step(layout, world, stay).done {
                break;
            }
            path.push((env.teacher, env.teacher_present()));
        }
        path
    }

    #[test]
    fn a_vanishing_teacher_leaves_the_board_at_its_goal_and_a_staying_one_does_not() {
        let layout = Layout::new(Level::L1);
        for at_goal in [TeacherAtGoal::Stay, TeacherAtGoal::Vanish] {
            let world = world(
                Level::L1,
                TeacherConfig {
                    at_goal,
                    ..Default::default()
                },
            );
            let mut env = Env::new(Rng::new(8));
            env.reset(&layout, &world, 0.0);
            let goal = env.goal(&layout);
            let path = teacher_path(&mut env, &layout, &world, 60);
            let arrived = path
                .iter()
                .position(|&(cell, _)| cell == goal)
                .expect("the teacher reaches the goal");
            assert!(path[..arrived].iter().all(|&(_, present)| present));
            assert!(
                path[arrived..]
                    .iter()
                    .all(|&(_, present)| present == (at_goal == TeacherAtGoal::Stay)),
                "{at_goal:?}"
            );
        }
    }

    #[test]
    fn a_teacher_moving_every_third_step_moves_on_those_steps_only() {
        let layout = Layout::new(Level::L3);
        let world = world(
            Level::L3,
            TeacherConfig {
                every: 3,
                ..Default::default()
            },
        );
        let mut env = Env::new(Rng::new(6));
        env.reset(&layout, &world, 0.0);
        let start = env.teacher;
        let path = teacher_path(&mut env, &layout, &world, 12);
        let moved: Vec<bool> = std::iter::once(start)
            .chain(path.iter().map(|p| p.0))
            .collect::<Vec<_>>()
            .windows(2)
            .map(|w| w[0] != w[1])
            .collect();
        // Steps 3, 6, 9, 12 move it (until it reaches the goal); the others never do.
        for (step, &m) in moved.iter().enumerate().map(|(i, m)| (i + 1, m)) {
            if step % 3 != 0 {
                assert!(!m, "moved at step {step}");
            }
        }
        assert!(moved.iter().any(|&m| m), "it never moved");
    }
}
