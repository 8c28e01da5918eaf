//! `obslearn bench`: throughput figures, medians of repeated runs.

use std::time::Instant;

use crate::world::{BatchEnv, Channels, Level, Rng, View, WorldConfig};

pub fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    if n % 2 == 1 { xs[n / 2] } else { (xs[n / 2 - 1] + xs[n / 2]) / 2.0 }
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
    for (level, view) in [(Level::L1, View::Global), (Level::L3, View::Global), (Level::L3, View::Local), (Level::Rooms9, View::Local)] {
        let config = WorldConfig::new(level, view, Channels::LAGT);
        let rate = world_steps_per_second(&config, batch, 20_000, runs);
        println!("{:<8} {:<7} {:<6} {:>16.0}", level.to_string(), format!("{view:?}").to_lowercase(), "LAGT", rate);
    }
}
