//! The learner learns: steps to goal near the reference within a fixed budget, and the paper's
//! central claim (a visible teacher helps when the goal is hidden).
//!
//! These need release builds (`cargo test --release`); together they took 176 s here with the
//! defaults of the lone-learner study and the fused RMSProp, nothing else running (203 s with a
//! two-job sweep sharing the cores, session 10).

use obslearn::commands::{TrainArgs, TrainSummary, train};
use obslearn::learner::{Algorithm, Backend, LearnerConfig};
use obslearn::world::reference::reference;
use obslearn::world::{Channels, Level, View, WorldConfig};

/// The tests train one at a time: two trainings at once in one process interfere inside burn
/// (see the A3C module). All use one backend thread: the process's thread pool is built by
/// whichever test starts first, and results depend on its size.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn run(channels: Channels, steps: u64, seed: u64, learner: LearnerConfig) -> TrainSummary {
    let args = TrainArgs {
        world: WorldConfig::new(Level::L1, View::Global, channels),
        learner,
        steps,
        seed,
        threads: 1,
        backend: Backend::Flex,
        save: None,
        evaluation_episodes: 0,
    };
    let summary = train(&args, false).unwrap();
    eprintln!("{channels} {steps} steps, seed {seed}: {summary:?}");
    summary
}

#[test]
fn goal_visible_learner_comes_near_the_oracle() {
    let _one_at_a_time = serial();
    let oracle = reference(Level::L1).oracle;
    // With the defaults: 6.95 steps at 500k here (session 10); with the old t_max 20 and beta
    // 0.01, 9.62. PyTorch A2C with 64 environments on this machine: 13.8 at 400k, 9.7 at 1M.
    let s = run(Channels::LAG, 500_000, 1, LearnerConfig::default());
    assert!(s.episodes > 5_000);
    assert!(
        s.mean_steps <= 1.5 * oracle,
        "LAG: {:.2} steps over the last 500 episodes, oracle {oracle:.2}",
        s.mean_steps
    );
}

#[test]
fn teacher_helps_when_the_goal_is_hidden() {
    let _one_at_a_time = serial();
    // With the defaults: LA 47.5, LAT 9.95 steps to goal (session 10); with the old t_max 20
    // and beta 0.01, LA 82.2 and LAT 15.3.
    let alone = run(Channels::LA, 300_000, 2, LearnerConfig::default());
    let with_teacher = run(Channels::LAT, 300_000, 2, LearnerConfig::default());
    assert!(
        with_teacher.mean_steps < 0.5 * alone.mean_steps,
        "LAT {:.2} steps against LA {:.2}: the teacher should halve steps to goal",
        with_teacher.mean_steps,
        alone.mean_steps
    );
}

#[test]
fn asynchronous_workers_learn_too() {
    let _one_at_a_time = serial();
    // A3C is not bit-reproducible (updates land in scheduler order), so the budget leaves a
    // margin: 150k steps gave 6.1-6.9 steps here, where 120k with 16 envs per worker once
    // ended at 8.8 (threshold 8.43).
    let learner = LearnerConfig {
        algorithm: Algorithm::A3c,
        workers: 2,
        num_envs: 8,
        ..LearnerConfig::default()
    };
    let args = TrainArgs {
        world: WorldConfig::new(Level::L0, View::Global, Channels::LAG),
        learner,
        steps: 150_000,
        seed: 3,
        threads: 1,
        backend: Backend::Flex,
        save: None,
        evaluation_episodes: 0,
    };
    let s = train(&args, false).unwrap();
    let oracle = reference(Level::L0).oracle;
    assert!(
        s.mean_steps < 2.0 * oracle,
        "A3C on level 0: {:.2} steps, oracle {oracle:.2}",
        s.mean_steps
    );
}

#[test]
fn lone_blind_learner_tours_the_corners() {
    let _one_at_a_time = serial();
    // The lone-learner study (docs/studies.md): LA with LSTM-32 on level 0 of the local view
    // leaves the uniform policy (about 60 steps to goal) after about 140k steps and ends near
    // the best blind tour (7.92): 9.10 steps at 250k here with seed 3 (session 10), 8.5 at
    // 250k-400k in the study's two seeds. With the old t_max 20 and beta 0.01 it was still
    // uniform at 250k.
    let tour = reference(Level::L0).blind_tour.unwrap();
    let args = TrainArgs {
        world: WorldConfig::new(Level::L0, View::Local, Channels::LA),
        learner: LearnerConfig {
            memory: 32,
            ..LearnerConfig::default()
        },
        steps: 250_000,
        seed: 3,
        threads: 1,
        backend: Backend::Flex,
        save: None,
        evaluation_episodes: 0,
    };
    let s = train(&args, false).unwrap();
    eprintln!("LA LSTM-32 local level 0, 250k steps: {s:?}");
    assert!(
        s.mean_steps < 1.5 * tour,
        "LA alone: {:.2} steps over the last 500 episodes, blind tour {tour:.2}",
        s.mean_steps
    );
}
