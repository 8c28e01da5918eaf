//! What each subcommand does; `main.rs` only parses the command line and calls these.

use std::path::Path;

use anyhow::Result;

use crate::world::observation::ObservationWriter;
use crate::world::reference::reference;
use crate::world::render::render_layout;
use crate::world::{BatchEnv, Channels, Layout, Level, View, WorldConfig};

/// Prints a level's layout and one sample observation as text.
pub fn world_show(level: Level, view: View, channels: Channels, seed: u64) {
    let config = WorldConfig::new(level, view, channels);
    let env = BatchEnv::new(config.clone(), 1, seed);
    let layout = &env.layout;
    println!("level {level}: {}x{} canvas, {} goal sites, {} doors, step limit {}", layout.height, layout.width, layout.goal_sites.len(), layout.doors.len(), config.step_limit);
    println!("legend: # wall, . free, s spawn room (0,0), o goal site, + door\n");
    println!("{}", layout.to_text());
    let state = &env.envs()[0];
    let (lr, lc) = layout.row_col(state.learner);
    let (tr, tc) = layout.row_col(state.teacher);
    let (gr, gc) = layout.row_col(state.goal(layout));
    println!("sample episode (seed {seed}): learner at ({lr},{lc}), teacher at ({tr},{tc}), goal at ({gr},{gc})");
    let [planes, h, w] = env.obs_shape();
    println!("observation ({view:?} view, {channels}): {planes} planes of {h}x{w}\n", view = view);
    let writer = ObservationWriter::new(&config, layout);
    print!("{}", writer.to_text(env.observations(), w));
}

pub fn world_render(level: Level, output: &Path) -> Result<()> {
    render_layout(&Layout::new(level), output)?;
    println!("wrote {}", output.display());
    Ok(())
}

/// Prints the oracle and blind-tour steps to goal of every level.
pub fn print_reference(json: bool) -> Result<()> {
    let refs: Vec<_> = Level::ALL.into_iter().map(reference).collect();
    if json {
        println!("{}", serde_json::to_string_pretty(&refs)?);
        return Ok(());
    }
    println!("expected steps to goal (spawn uniform in room (0,0), goal uniform over the other sites)");
    println!("{:<8} {:>8} {:>12}", "level", "oracle", "blind tour");
    for r in refs {
        let tour = r.blind_tour.map_or("-".to_owned(), |t| format!("{t:.3}"));
        println!("{:<8} {:>8.3} {:>12}", r.level.to_string(), r.oracle, tour);
    }
    println!("oracle: sees the goal, walks a shortest path. blind tour: goal hidden, perfect memory,\nvisits the sites in the order that minimises expected arrival time (exact subset DP).");
    Ok(())
}

/// What `obslearn train` is asked to do.
pub struct TrainArgs {
    pub world: WorldConfig,
    pub learner: crate::learner::LearnerConfig,
    pub steps: u64,
    pub seed: u64,
    pub threads: usize,
    pub backend: crate::learner::Backend,
    pub save: Option<std::path::PathBuf>,
}

/// The outcome of a training run, as the learning tests read it.
#[derive(Clone, Copy, Debug)]
pub struct TrainSummary {
    /// Mean steps to goal over the last 500 episodes.
    pub mean_steps: f64,
    pub success_rate: f64,
    pub steps_per_second: f64,
    pub episodes: usize,
}

/// Trains one learner on one level and reports progress; the library side of `obslearn train`.
pub fn train(args: &TrainArgs, show_progress: bool) -> Result<TrainSummary> {
    use crate::learner::trainer::RecentEpisodes;
    use crate::learner::{Agent, StageSpec, backend, train_stage};

    backend::set_threads(args.threads)?;
    let device = backend::device(args.backend)?;
    let obs_shape = BatchEnv::new(args.world.clone(), 1, 0).obs_shape();
    let mut agent = Agent::new(args.learner.clone(), obs_shape, device, crate::world::Rng::derive(args.seed, "init", 0).next_u64());
    let stage = StageSpec { world: args.world.clone(), steps: args.steps, masking: Vec::new(), seed: args.seed };
    let bar = if show_progress { indicatif::ProgressBar::new(args.steps) } else { indicatif::ProgressBar::hidden() };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} steps  {msg}  eta {eta}").expect("template"),
    );
    let mut recent = RecentEpisodes::new(500);
    let (mut episodes, mut rate) = (0usize, 0.0);
    train_stage(&mut agent, &stage, &mut |p| {
        for e in p.episodes {
            recent.push(e);
        }
        episodes += p.episodes.len();
        rate = p.steps_per_second;
        bar.set_position(p.stage_step);
        bar.set_message(format!(
            "{rate:.0} steps/s, last {} episodes: {:.1} steps, {:.0}% success, entropy {:.2}",
            recent.len(),
            recent.mean_steps(),
            100.0 * recent.success_rate(),
            p.stats.entropy
        ));
        true
    })?;
    bar.finish();
    if let Some(dir) = &args.save {
        crate::learner::checkpoint::save(&agent, dir)?;
    }
    Ok(TrainSummary { mean_steps: recent.mean_steps(), success_rate: recent.success_rate(), steps_per_second: rate, episodes })
}
