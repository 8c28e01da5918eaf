//! Recordings read back with rerun's own decoder.

use obslearn::learner::{Agent, LearnerConfig};
use obslearn::recording::{read_recording, record_episodes};
use obslearn::world::{BatchEnv, Channels, Level, View, WorldConfig};

mod common;
use common::tiny_network;

#[test]
fn recording_has_the_entities_and_one_row_per_step() {
    let world = WorldConfig {
        step_limit: 15,
        ..WorldConfig::new(Level::L1, View::Local, Channels::LAT)
    };
    let config = LearnerConfig {
        memory: 8,
        network: tiny_network(),
        ..Default::default()
    };
    let device = burn::prelude::Device::flex();
    let shape = BatchEnv::new(world.clone(), 1, 0).obs_shape();
    let agent = Agent::new(config, shape, device.clone(), 3);
    let path = std::env::temp_dir().join(format!("obslearn-rec-{}.rrd", std::process::id()));
    let summary = record_episodes(&agent.acting_model(), &device, &world, 3, false, 5, &path).unwrap();
    assert_eq!(summary.episodes, 3);
    assert!(summary.steps >= 3 && summary.steps <= 45);
    let rows = read_recording(&path).unwrap();
    let steps = summary.steps;
    for (entity, expected) in [
        ("/world/grid", steps + 3),
        ("/world/learner", steps + 3),
        ("/world/teacher_path", steps + 3),
        ("/observation/T", steps),
        ("/observation/L", steps),
        ("/policy/up", steps),
        ("/policy/right", steps),
        ("/value", steps),
        ("/reward", steps),
        ("/episode/summary", 3),
        ("/episode/steps_to_goal", 3),
    ] {
        assert_eq!(rows.get(entity).copied(), Some(expected), "{entity}: {rows:?}");
    }
    // The layout it opens on, read back from the blueprint it carries: eight views (the world,
    // the episodes' log, four observation planes, policy, value with reward) in four containers.
    let count = |prefix: &str| {
        rows.keys()
            .filter(|k| k.starts_with(prefix) && k.matches('/').count() == 2)
            .count()
    };
    assert_eq!(count("/view/"), 8, "{rows:?}");
    assert_eq!(count("/container/"), 4, "{rows:?}");
    assert!(rows.contains_key("/viewport"), "{rows:?}");
    let size = std::fs::metadata(&path).unwrap().len();
    assert!(size < 3_000_000, "recordings stay small: {size} bytes");
    let _ = std::fs::remove_file(path);
}
