use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use obslearn::learner::{Algorithm, Backend, LearnerConfig};
use obslearn::world::{Channels, Level, View, WorldConfig};

/// Reproduce "Observational Learning by Reinforcement Learning" (Borsa et al., 2017).
#[derive(Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Look at the gridworld: layouts and observations.
    World {
        #[command(subcommand)]
        command: WorldCommand,
    },
    /// Expected steps to goal of the oracle and of the best blind tour, per level.
    Reference {
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Train one learner on one level and print its progress (a quick look; sweeps run experiments).
    Train {
        #[arg(long, default_value = "1")]
        level: Level,
        #[arg(long, value_enum, default_value_t = View::Global)]
        view: View,
        #[arg(long, default_value = "LAG")]
        channels: Channels,
        /// LSTM size; 0 = feed-forward.
        #[arg(long, default_value_t = 0)]
        memory: usize,
        /// Environment steps.
        #[arg(long, default_value_t = 200_000)]
        steps: u64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, value_enum, default_value_t = Algorithm::A2c)]
        algorithm: Algorithm,
        /// CPU threads of the backend.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        #[arg(long, value_enum, default_value_t = Backend::Flex)]
        backend: Backend,
        /// Learning rate (RMSProp).
        #[arg(long)]
        learning_rate: Option<f64>,
        /// Environments per batch (A2C) or per worker (A3C).
        #[arg(long)]
        num_envs: Option<usize>,
        /// Save a checkpoint (network and optimiser) into this folder at the end.
        #[arg(long)]
        save: Option<PathBuf>,
    },
    /// Print throughput figures.
    Bench {
        #[command(subcommand)]
        command: BenchCommand,
    },
}

#[derive(Subcommand)]
enum WorldCommand {
    /// Print a level's layout and a sample observation as text.
    Show {
        /// 0, 1, 2, 3 or rooms9.
        #[arg(long, default_value = "1")]
        level: Level,
        #[arg(long, value_enum, default_value_t = View::Global)]
        view: View,
        /// Observation variant: LA, LAG, LAT or LAGT.
        #[arg(long, default_value = "LAGT")]
        channels: Channels,
        /// Seed of the sample episode.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Draw a level's layout (walls, goal sites, spawn room) as PNG or SVG.
    Render {
        #[arg(long, default_value = "1")]
        level: Level,
        /// Output file, .png or .svg.
        #[arg(short, long)]
        output: PathBuf,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Environment steps per second, observations included, one thread.
    World {
        #[arg(long, default_value_t = 64)]
        batch: usize,
        #[arg(long, default_value_t = 7)]
        runs: usize,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::World { command: WorldCommand::Show { level, view, channels, seed } } => {
            obslearn::commands::world_show(level, view, channels, seed);
            Ok(())
        }
        Command::World { command: WorldCommand::Render { level, output } } => obslearn::commands::world_render(level, &output),
        Command::Train { level, view, channels, memory, steps, seed, algorithm, threads, backend, learning_rate, num_envs, save } => {
            let defaults = LearnerConfig::default();
            let learner = LearnerConfig {
                algorithm,
                memory,
                learning_rate: learning_rate.unwrap_or(defaults.learning_rate),
                num_envs: num_envs.unwrap_or(defaults.num_envs),
                ..defaults
            };
            let args = obslearn::commands::TrainArgs { world: WorldConfig::new(level, view, channels), learner, steps, seed, threads, backend, save };
            obslearn::commands::train(&args, true).map(|s| {
                println!("{} episodes; last 500: {:.2} steps to goal, {:.1}% success; {:.0} env-steps/s", s.episodes, s.mean_steps, 100.0 * s.success_rate, s.steps_per_second);
            })
        }
        Command::Reference { json } => obslearn::commands::print_reference(json),
        Command::Bench { command: BenchCommand::World { batch, runs } } => {
            obslearn::bench::bench_world(batch, runs);
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
