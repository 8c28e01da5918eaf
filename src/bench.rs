//! `obslearn bench`: throughput figures, medians of repeated runs.

use std::time::Instant;

use crate::world::{BatchEnv, Channels, Level, Rng, View, WorldConfig};

pub fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    if n % 2 == 1 {
        xs[n / 2]
    } else {
        (xs[n / 2 - 1] + xs[n / 2]) / 2.0
    }
}

/// Environment steps per second (observations included) of one batch on one thread.
pub fn world_steps_per_second(config: &WorldConfig, batch: usize, steps: usize, runs: usize) -> f64 {
    let mut env = BatchEnv::new(config.clone(), batch, 1);
    let mut rng = Rng::new(2);
    let mut actions = vec![0usize; batch];
    let rates = (0..runs)
        .map(|_| {
            let start = Instant::now();
            let mut checksum = 0.0f32;
            for _ in 0..steps {
                for a in actions.iter_mut() {
                    *a = (rng.next_u64() & 3) as usize;
                }
                env.step(&actions);
                checksum += env.observations()[0];
            }
            std::hint::black_box(checksum);
            (steps * batch) as f64 / start.elapsed().as_secs_f64()
        })
        .collect();
    median(rates)
}

pub fn bench_world(batch: usize, runs: usize) {
    println!("world throughput, batch {batch}, one thread, median of {runs} runs (random actions):");
    println!("{:<8} {:<7} {:<6} {:>16}", "level", "view", "vars", "env-steps/s");
    for (level, view) in [
        (Level::L1, View::Global),
        (Level::L3, View::Global),
        (Level::L3, View::Local),
        (Level::Rooms9, View::Local),
    ] {
        let config = WorldConfig::new(level, view, Channels::LAGT);
        let rate = world_steps_per_second(&config, batch, 20_000, runs);
        println!(
            "{:<8} {:<7} {:<6} {:>16.0}",
            level.to_string(),
            format!("{view:?}").to_lowercase(),
            "LAGT",
            rate
        );
    }
}

/// Training throughput (acting and learning, end to end) of one configuration.
pub fn train_steps_per_second(
    world: &WorldConfig,
    learner: &crate::learner::LearnerConfig,
    steps: u64,
    runs: usize,
) -> anyhow::Result<f64> {
    use crate::learner::{Agent, StageSpec, backend, train_stage};
    let device = backend::device(crate::learner::Backend::Flex)?;
    let obs_shape = BatchEnv::new(world.clone(), 1, 0).obs_shape();
    let mut rates = Vec::with_capacity(runs);
    for run in 0..runs {
        let mut agent = Agent::new(learner.clone(), obs_shape, device.clone(), run as u64);
        let stage = StageSpec {
            world: world.clone(),
            steps,
            masking: Vec::new(),
            seed: run as u64,
        };
        let start = Instant::now();
        train_stage(&mut agent, &stage, &mut |_| true)?;
        rates.push(agent.global_step as f64 / start.elapsed().as_secs_f64());
    }
    Ok(median(rates))
}

/// `obslearn bench train`: FF and LSTM-32, global level 1 and local view level 3.
pub fn bench_train(threads: usize, runs: usize, steps: u64) -> anyhow::Result<()> {
    crate::learner::backend::set_threads(threads)?;
    let defaults = crate::learner::LearnerConfig::default();
    println!(
        "training throughput (A2C, {} envs, t_max {}, flex backend, {threads} threads), env-steps/s, median of {runs} runs of {steps} steps:",
        defaults.num_envs, defaults.t_max
    );
    println!("{:<22} {:>14} {:>14}", "world", "feed-forward", "LSTM-32");
    for (name, level, view) in [
        ("global, level 1", Level::L1, View::Global),
        ("local, level 3", Level::L3, View::Local),
    ] {
        let world = WorldConfig::new(level, view, Channels::LAGT);
        let ff = train_steps_per_second(&world, &defaults, steps, runs)?;
        let lstm = train_steps_per_second(
            &world,
            &crate::learner::LearnerConfig {
                memory: 32,
                ..defaults.clone()
            },
            steps,
            runs,
        )?;
        println!("{name:<22} {ff:>14.0} {lstm:>14.0}");
    }
    Ok(())
}
