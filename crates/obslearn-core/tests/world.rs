//! Behaviour of the world as the design fixes it.

use std::collections::{HashSet, VecDeque};

use obslearn_core::world::reference::reference;
use obslearn_core::world::{BatchEnv, Channels, Layout, Level, Rng, View, WorldConfig};

fn plane(obs: &[f32], shape: [usize; 3], env: usize, plane: usize) -> &[f32] {
    let len = shape[1] * shape[2];
    let start = env * 4 * len + plane * len;
    &obs[start..start + len]
}

fn ones(p: &[f32]) -> usize {
    p.iter().filter(|&&v| v == 1.0).count()
}

fn run_random(config: &WorldConfig, n: usize, seed: u64, steps: usize, mut check: impl FnMut(&BatchEnv)) {
    let mut env = BatchEnv::new(config.clone(), n, seed);
    let mut rng = Rng::new(seed ^ 99);
    let mut actions = vec![0; n];
    check(&env);
    for _ in 0..steps {
        actions.iter_mut().for_each(|a| *a = rng.below(4));
        env.step(&actions);
        check(&env);
    }
}

#[test]
fn global_planes_are_one_hot_and_walls_match_layout() {
    for channels in Channels::ALL {
        let mut config = WorldConfig::new(Level::L3, View::Global, channels);
        config.step_limit = 30;
        run_random(&config, 8, 4, 300, |env| {
            let shape = env.obs_shape();
            assert_eq!(shape, [4, 13, 13]);
            for (i, state) in env.envs().iter().enumerate() {
                let obs = env.observations();
                let walls = plane(obs, shape, i, 0);
                for (c, &w) in env.layout.wall.iter().enumerate() {
                    assert_eq!(walls[c], f32::from(u8::from(w)));
                }
                let learner = plane(obs, shape, i, 1);
                assert_eq!(ones(learner), 1);
                assert_eq!(learner[state.learner], 1.0);
                let teacher = plane(obs, shape, i, 2);
                if channels.shows_teacher() {
                    assert_eq!(ones(teacher), 1);
                    assert_eq!(teacher[state.teacher], 1.0);
                } else {
                    assert_eq!(ones(teacher), 0);
                }
                let goal = plane(obs, shape, i, 3);
                assert_eq!(ones(goal), usize::from(channels.shows_goal()));
                if channels.shows_goal() {
                    assert_eq!(goal[state.goal(&env.layout)], 1.0);
                }
                let total: f32 = obs[i * 4 * 169..(i + 1) * 4 * 169].iter().sum();
                let expected = ones(walls) + 1 + ones(teacher) + ones(goal);
                assert_eq!(total as usize, expected, "no stray values");
            }
        });
    }
}

#[test]
fn masked_teacher_plane_is_zero() {
    let config = WorldConfig::new(Level::L1, View::Global, Channels::LAT);
    let mut env = BatchEnv::new(config, 16, 2);
    env.set_mask_probability(1.0);
    env.reset_all();
    let shape = env.obs_shape();
    for i in 0..16 {
        assert!(env.envs()[i].teacher_masked);
        assert_eq!(ones(plane(env.observations(), shape, i, 2)), 0);
    }
}

#[test]
fn local_window_is_centred_and_reads_outside_as_wall() {
    let config = WorldConfig::new(Level::L3, View::Local, Channels::LAGT);
    run_random(&config, 8, 6, 400, |env| {
        let shape = env.obs_shape();
        assert_eq!(shape, [4, 7, 7]);
        for (i, state) in env.envs().iter().enumerate() {
            let obs = env.observations();
            let learner = plane(obs, shape, i, 1);
            assert_eq!(ones(learner), 1);
            assert_eq!(learner[3 * 7 + 3], 1.0, "learner at the centre");
            let (lr, lc) = env.layout.row_col(state.learner);
            let walls = plane(obs, shape, i, 0);
            for wr in 0..7 {
                for wc in 0..7 {
                    let (r, c) = (lr as isize + wr as isize - 3, lc as isize + wc as isize - 3);
                    let outside = r < 0 || c < 0 || r >= 13 || c >= 13;
                    let expected = outside || env.layout.wall[r as usize * 13 + c as usize];
                    assert_eq!(walls[wr * 7 + wc], f32::from(u8::from(expected)));
                }
            }
            let (tr, tc) = env.layout.row_col(state.teacher);
            let teacher_in_window = tr.abs_diff(lr) <= 3 && tc.abs_diff(lc) <= 3;
            assert_eq!(ones(plane(obs, shape, i, 2)), usize::from(teacher_in_window));
        }
    });
}

#[test]
fn local_window_at_the_canvas_edge() {
    // Learner in the top-left free cell (1,1): the window's first three rows and columns are
    // outside the canvas (two) or the outer wall (one).
    let config = WorldConfig::new(Level::L0, View::Local, Channels::LA);
    let mut env = BatchEnv::new(config, 64, 8);
    let shape = env.obs_shape();
    let mut rng = Rng::new(1);
    let mut seen = false;
    for _ in 0..2000 {
        for (i, state) in env.envs().iter().enumerate() {
            if state.learner == 13 + 1 {
                let walls = plane(env.observations(), shape, i, 0);
                for k in 0..7 {
                    for edge in 0..3 {
                        assert_eq!(walls[edge * 7 + k], 1.0);
                        assert_eq!(walls[k * 7 + edge], 1.0);
                    }
                }
                assert_eq!(walls[3 * 7 + 3], 0.0, "the learner's own cell is free");
                seen = true;
            }
        }
        let actions: Vec<usize> = (0..64).map(|_| rng.below(4)).collect();
        env.step(&actions);
    }
    assert!(seen);
}

#[test]
fn masking_frequency_is_binomial() {
    for p in [0.25, 0.5, 0.75] {
        let mut config = WorldConfig::new(Level::L1, View::Global, Channels::LAT);
        config.step_limit = 3;
        let mut env = BatchEnv::new(config, 32, 10);
        env.set_mask_probability(p);
        let (mut masked, mut total) = (0usize, 0usize);
        let actions = vec![0; 32];
        while total < 20_000 {
            env.step(&actions);
            for e in env.finished() {
                total += 1;
                masked += usize::from(e.teacher_masked);
            }
        }
        let expected = total as f64 * p;
        let sd = (total as f64 * p * (1.0 - p)).sqrt();
        assert!(
            (masked as f64 - expected).abs() < 4.0 * sd,
            "p={p}: {masked}/{total}"
        );
    }
}

fn trajectory(seed: u64) -> Vec<(usize, usize, usize)> {
    let mut config = WorldConfig::new(Level::L3, View::Global, Channels::LAGT);
    config.teacher.noise = 0.2;
    let mut env = BatchEnv::new(config, 4, seed);
    let mut rng = Rng::new(0);
    let mut out = Vec::new();
    for _ in 0..500 {
        let actions: Vec<usize> = (0..4).map(|_| rng.below(4)).collect();
        env.step(&actions);
        out.extend(env.envs().iter().map(|e| (e.learner, e.teacher, e.goal_site)));
    }
    out
}

#[test]
fn same_seed_same_trajectories_different_seed_differs() {
    assert_eq!(trajectory(42), trajectory(42));
    assert_ne!(trajectory(42), trajectory(43));
}

#[test]
fn episodes_end_on_goal_or_step_limit() {
    let mut config = WorldConfig::new(Level::L1, View::Global, Channels::LAG);
    config.step_limit = 20;
    let mut env = BatchEnv::new(config, 16, 3);
    let mut rng = Rng::new(4);
    let mut counts = [0u32; 16];
    for _ in 0..5000 {
        let goals: Vec<usize> = env.envs().iter().map(|e| e.goal(&env.layout)).collect();
        let actions: Vec<usize> = (0..16).map(|_| rng.below(4)).collect();
        env.step(&actions);
        for i in 0..16 {
            counts[i] += 1;
            if env.dones()[i] {
                let result = env.finished().iter().find(|e| e.env == i).unwrap();
                assert_eq!(result.steps, counts[i]);
                assert_eq!(result.success, env.rewards()[i] == 1.0);
                assert!(result.success || counts[i] == 20);
                counts[i] = 0;
            } else {
                assert_eq!(env.rewards()[i], 0.0);
                assert_ne!(env.envs()[i].learner, goals[i]);
            }
        }
    }
}

/// Independent BFS on the text picture of the layout.
fn text_distances(text: &str, from: (usize, usize)) -> Vec<Vec<u32>> {
    let grid: Vec<Vec<bool>> = text
        .lines()
        .map(|l| l.chars().map(|c| c != '#').collect())
        .collect();
    let mut dist = vec![vec![u32::MAX; grid[0].len()]; grid.len()];
    dist[from.0][from.1] = 0;
    let mut queue = VecDeque::from([from]);
    while let Some((r, c)) = queue.pop_front() {
        for (nr, nc) in [(r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)] {
            if grid[nr][nc] && dist[nr][nc] == u32::MAX {
                dist[nr][nc] = dist[r][c] + 1;
                queue.push_back((nr, nc));
            }
        }
    }
    dist
}

fn permutations(items: &[usize]) -> Vec<Vec<usize>> {
    if items.len() <= 1 {
        return vec![items.to_vec()];
    }
    let mut out = Vec::new();
    for i in 0..items.len() {
        let mut rest = items.to_vec();
        let first = rest.remove(i);
        for mut p in permutations(&rest) {
            p.insert(0, first);
            out.push(p);
        }
    }
    out
}

/// Brute force over every visiting order, from the text layout alone.
fn brute_force(level: Level) -> (f64, f64) {
    let text = Layout::new(level).to_text();
    let cells: Vec<(usize, usize)> = text
        .lines()
        .enumerate()
        .flat_map(|(r, l)| l.chars().enumerate().map(move |(c, ch)| (r, c, ch)))
        .filter(|&(_, _, ch)| matches!(ch, 'g' | 's' | 'S'))
        .map(|(r, c, _)| (r, c))
        .collect();
    let sites: HashSet<(usize, usize)> = text
        .lines()
        .enumerate()
        .flat_map(|(r, l)| {
            l.chars()
                .enumerate()
                .filter(|&(_, ch)| matches!(ch, 'g' | 'S'))
                .map(move |(c, _)| (r, c))
        })
        .collect();
    let spawns: Vec<_> = cells
        .iter()
        .copied()
        .filter(|&(r, c)| (1..=5).contains(&r) && (1..=5).contains(&c))
        .collect();
    assert_eq!(spawns.len(), 25);
    let (mut oracle, mut tour) = (0.0, 0.0);
    for &spawn in &spawns {
        let targets: Vec<(usize, usize)> = sites.iter().copied().filter(|&s| s != spawn).collect();
        let from_spawn = text_distances(&text, spawn);
        oracle += targets
            .iter()
            .map(|&(r, c)| f64::from(from_spawn[r][c]))
            .sum::<f64>()
            / targets.len() as f64;
        let between: Vec<Vec<Vec<u32>>> = targets.iter().map(|&t| text_distances(&text, t)).collect();
        let idx: Vec<usize> = (0..targets.len()).collect();
        let best = permutations(&idx)
            .iter()
            .map(|order| {
                let (mut t, mut sum) = (0u32, 0u32);
                let mut here = &from_spawn;
                for &k in order {
                    t += here[targets[k].0][targets[k].1];
                    sum += t;
                    here = &between[k];
                }
                sum
            })
            .min()
            .unwrap();
        tour += f64::from(best) / targets.len() as f64;
    }
    (oracle / 25.0, tour / 25.0)
}

#[test]
fn reference_matches_brute_force_on_levels_0_and_1() {
    for level in [Level::L0, Level::L1] {
        let (oracle, tour) = brute_force(level);
        let r = reference(level);
        assert!(
            (r.oracle - oracle).abs() < 1e-9,
            "{level}: {} vs {oracle}",
            r.oracle
        );
        assert!(
            (r.blind_tour.unwrap() - tour).abs() < 1e-9,
            "{level}: {:?} vs {tour}",
            r.blind_tour
        );
    }
    let r1 = reference(Level::L1);
    assert!(
        (6.0..7.5).contains(&r1.oracle),
        "the issue quotes about 6.7: {}",
        r1.oracle
    );
}

#[test]
fn reference_grows_with_the_level() {
    let refs: Vec<_> = [Level::L0, Level::L1, Level::L2, Level::L3]
        .map(reference)
        .to_vec();
    for w in refs.windows(2) {
        assert!(w[1].oracle > w[0].oracle);
        assert!(w[1].blind_tour.unwrap() > w[0].blind_tour.unwrap());
    }
    for r in &refs {
        assert!(r.blind_tour.unwrap() > r.oracle);
    }
    let rooms9 = reference(Level::ROOMS9);
    assert!(rooms9.blind_tour.is_none());
    assert!(rooms9.blind_tour_at_most.unwrap() > rooms9.oracle);
}

/// The bound is a bound (never below the exact tour) and a close one, where both are known.
#[test]
fn the_blind_tour_bound_is_at_most_a_little_above_the_exact_tour() {
    for level in [Level::L0, Level::L1, Level::L2, Level::L3] {
        let layout = Layout::new(level);
        let exact = obslearn_core::world::reference::blind_tour(&layout).unwrap();
        let bound = obslearn_core::world::reference::blind_tour_bound(&layout);
        assert!(
            bound >= exact - 1e-9 && bound <= 1.05 * exact,
            "{level}: {bound} against {exact}"
        );
    }
}

/// Level 3 drawn as a map plays the same episodes as `level: 3`: the same spawns, goals,
/// teacher paths and observations from the same seed, in both views.
#[test]
fn a_map_drawing_level_3_plays_the_same_episodes_as_level_3() {
    use obslearn_core::world::map::MapLevel;
    let map = MapLevel::parse("level3-drawn", &Layout::new(Level::L3).to_text(), 100).unwrap();
    let drawn = Level::from_map(map).unwrap();
    for view in [View::Global, View::Local] {
        let mut builtin = BatchEnv::new(WorldConfig::new(Level::L3, view, Channels::LAGT), 8, 11);
        let mut from_map = BatchEnv::new(WorldConfig::new(drawn, view, Channels::LAGT), 8, 11);
        let mut rng = Rng::derive(3, "actions", 0);
        let mut episodes = 0;
        for _ in 0..2_000 {
            let actions: Vec<usize> = (0..8).map(|_| rng.below(4)).collect();
            builtin.step(&actions);
            from_map.step(&actions);
            assert_eq!(builtin.observations(), from_map.observations(), "{view:?}");
            assert_eq!(builtin.finished(), from_map.finished(), "{view:?}");
            episodes += builtin.finished().len();
        }
        assert!(episodes > 100, "{episodes} episodes");
    }
}

/// A map's `t` cells are where a teacher starting "in the spawn room" starts, and its
/// opposite site is the farthest of the same room.
#[test]
fn a_map_places_the_teacher_on_its_t_cells_and_finds_opposite_sites() {
    use obslearn_core::world::map::MapLevel;
    use obslearn_core::world::{TeacherGoal, TeacherStart};
    let text = "#########\n#Ss....g#\n#.......#\n#tt...g.#\n#########\n";
    let level = Level::from_map(MapLevel::parse("t-cells", text, 50).unwrap()).unwrap();
    let layout = Layout::new(level);
    let t_cells: Vec<usize> = [(3, 1), (3, 2)].iter().map(|&(r, c)| r * 9 + c).collect();
    assert_eq!(layout.teacher_cells, t_cells);
    let mut world = WorldConfig::new(level, View::Global, Channels::LAT);
    assert_eq!(world.step_limit, 50);
    world.teacher.start = TeacherStart::SpawnRoom;
    world.teacher.goal = TeacherGoal::Opposite;
    let batch = BatchEnv::new(world, 64, 5);
    for env in batch.envs() {
        assert!(
            t_cells.contains(&env.teacher),
            "teacher at {:?}",
            layout.row_col(env.teacher)
        );
    }
    // Sites in row-major order (one room): (1,1), (1,7), (3,6); the farthest of each (7 steps
    // from (1,1) to (3,6), 6 to (1,7), 3 between the other two).
    let sites: Vec<(usize, usize)> = layout.goal_sites.iter().map(|&s| layout.row_col(s)).collect();
    assert_eq!(sites, vec![(1, 1), (1, 7), (3, 6)]);
    assert_eq!(layout.opposite_site, vec![2, 0, 0]);
}
