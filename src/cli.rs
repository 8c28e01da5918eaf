//! The command line: every subcommand's flags (clap) and the call into the library that runs
//! it. `main.rs` parses and calls [`run`]; tests parse the commands the docs show with
//! [`Cli::try_parse_from`](clap::Parser::try_parse_from).

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use crate::learner::{Algorithm, Backend, LearnerConfig, Numerics};
use crate::report::Source;
use crate::values::at_least_one;
use crate::world::{Channels, Level, View, WorldConfig};
use clap::{Parser, Subcommand};

/// Reproduce "Observational Learning by Reinforcement Learning" (Borsa et al., 2017).
#[derive(Parser)]
#[command(version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Which sweep, in which profile and with which overrides, and where its runs live: the same
/// for every command that works on a sweep's jobs.
#[derive(clap::Args)]
struct SweepSelection {
    /// A sweep file, e.g. sweeps/global_view.yaml.
    file: PathBuf,
    /// Named profile of the sweep (e.g. quick, paper); the sweep's default_profile if absent.
    #[arg(long)]
    profile: Option<String>,
    /// Override one key of every job, after the profile and the axes: a dotted key and a YAML
    /// value, e.g. `--set learner.beta=0.01 --set curriculum.0.steps=2e5`. Repeatable. The
    /// overrides are part of each job's config, so they change job ids: give the same `--set`
    /// to `status` and `collect`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Results folder (on a cluster: a folder every node sees).
    #[arg(long, default_value = "runs")]
    runs_dir: PathBuf,
    /// Only the jobs of these seeds (each one of the sweep's), e.g. `--seeds 1,2`: a piece of
    /// the sweep, to run a long one a piece per machine or per day. Job ids stay the whole
    /// sweep's; `collect --seeds ... --publish` merges the piece into the shipped results,
    /// keeping the other seeds' jobs already there.
    #[arg(long, value_delimiter = ',', value_name = "SEED,...")]
    seeds: Vec<u64>,
}

impl SweepSelection {
    fn load(&self) -> anyhow::Result<crate::sweep::Sweep> {
        if self.runs_dir.exists() && !self.runs_dir.is_dir() {
            anyhow::bail!("--runs-dir {}: not a folder", self.runs_dir.display());
        }
        let mut sweep = crate::sweep::load_sweep_with(&self.file, self.profile.as_deref(), &self.overrides)?;
        if !self.seeds.is_empty() {
            sweep.retain_seeds(&self.seeds)?;
        }
        Ok(sweep)
    }
}

/// Where the training curves go besides each job's `training/*.rrd`.
#[derive(clap::Args)]
struct Viewer {
    /// Stream every job's training curves, as they are made, to a running rerun viewer (start
    /// one with `rerun`); the address defaults to the viewer's own on this machine.
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = crate::recording::DEFAULT_VIEWER)]
    connect: Option<String>,
    /// Start a rerun viewer (the `rerun` program) and stream the training curves to it.
    #[arg(long, conflicts_with = "connect")]
    spawn: bool,
}

impl Viewer {
    /// The viewer to stream to, starting one for `--spawn`.
    fn address(&self) -> anyhow::Result<Option<String>> {
        match (&self.connect, self.spawn) {
            (_, true) => crate::recording::spawn_viewer().map(Some),
            (Some(url), false) => crate::recording::viewer_uri(url).map(|_| Some(url.clone())),
            (None, false) => Ok(None),
        }
    }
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
        /// These levels instead of the built-in ones: a built-in level or a map (`corridor` for
        /// levels/corridor.txt, or a path); repeatable.
        #[arg(long)]
        level: Vec<Level>,
    },
    /// Train one learner. With an experiment file, run it as one job (evaluations, checkpoints,
    /// resume, tables: a sweep's job of one); without one, a quick look at one level from the
    /// flags, printing progress and writing nothing.
    Train(TrainFlags),
    /// Expand a sweep file into jobs and run those not done (`--dry-run`: print the job table).
    Sweep {
        #[command(flatten)]
        selection: SweepSelection,
        /// Jobs run at once on this machine (one core each by default).
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Print the job table and exit.
        #[arg(long)]
        dry_run: bool,
        /// Print every job's resolved config (YAML) and exit.
        #[arg(long)]
        print_config: bool,
        #[command(flatten)]
        viewer: Viewer,
        /// Where the jobs run: this machine, or a Slurm job array (one task per job not done).
        #[arg(long, value_enum, default_value_t = Launcher::Local)]
        launcher: Launcher,
        #[command(flatten)]
        slurm: crate::sweep::slurm::SlurmOptions,
    },
    /// Show the state of every job of a sweep.
    Status {
        #[command(flatten)]
        selection: SweepSelection,
    },
    /// Run one job of a sweep alone (what a scheduler's array task runs).
    RunJob {
        #[command(flatten)]
        selection: SweepSelection,
        /// Job index, as in the job table.
        #[arg(long)]
        index: usize,
        /// Print the job's resolved config (YAML) and exit.
        #[arg(long)]
        print_config: bool,
        /// Report progress as JSON lines on stdout (for the launcher).
        #[arg(long, hide = true)]
        progress_json: bool,
        #[command(flatten)]
        viewer: Viewer,
    },
    /// Gather every job of a sweep into parquet tables (the input of the reports).
    Collect {
        #[command(flatten)]
        selection: SweepSelection,
        /// Also write the binned curves, the evaluations and a manifest (build, machine, wall
        /// time) into the shipped results, `--results-dir`/<profile>/<sweep>.*, for commit.
        #[arg(long)]
        publish: bool,
        #[arg(long, default_value = "results")]
        results_dir: PathBuf,
        /// Collect (and publish) although some jobs are not done; otherwise that is an error.
        #[arg(long)]
        allow_incomplete: bool,
    },
    /// Write a rerun recording of evaluation episodes of a trained learner.
    Record {
        /// A job folder (its last finished stage) or a stage's checkpoint folder.
        source: PathBuf,
        /// Level to play (default: the stage's own).
        #[arg(long)]
        level: Option<Level>,
        /// View (default: the experiment's; only a view of the same input shape works).
        #[arg(long, value_enum)]
        view: Option<View>,
        #[arg(long, default_value_t = 5)]
        episodes: usize,
        /// Hide the teacher from the learner in every episode.
        #[arg(long)]
        no_teacher: bool,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Draw a figure of the paper from a sweep's results (PNG, SVG and a CSV of final values).
    /// Each profile draws into its own folder: the shipped paper results into reports/, another
    /// profile P into reports/P/, your own runs (--runs-dir) into reports/runs/P/; with --all
    /// also that folder's README.md, the results page (each figure with its checks).
    Report {
        /// 1, 2, 3, 4, transfer, masking, opposite or behaviour.
        #[arg(long, required_unless_present = "all", conflicts_with = "all")]
        figure: Option<String>,
        /// Draw every figure whose data is there, and the results page; say what is missing.
        #[arg(long)]
        all: bool,
        /// Sweep file to draw from (default: the figure's own, e.g. sweeps/global_view.yaml).
        #[arg(long, requires = "figure")]
        sweep: Option<PathBuf>,
        /// quick or paper. Without it: paper where the shipped results hold every paper sweep
        /// (and no --runs-dir is given), else each sweep's default_profile.
        #[arg(long)]
        profile: Option<String>,
        /// Draw from your own runs in this folder (collected now) instead of the shipped results.
        #[arg(long)]
        runs_dir: Option<PathBuf>,
        /// The shipped results (the repository's `results/`), read when no --runs-dir is given.
        #[arg(long, default_value = "results")]
        results_dir: PathBuf,
        /// Folder of the sweep files, for the checks on the results page.
        #[arg(long, default_value = "sweeps")]
        sweeps_dir: PathBuf,
        /// Draw here instead of the profile's own folder.
        #[arg(long)]
        output_dir: Option<PathBuf>,
    },
    /// Check the paper's findings against the collected results: each claim with its numbers
    /// and PASS or FAIL. At a profile other than paper, a check that the shipped paper-profile
    /// results judge otherwise says so ("this finding needs the paper profile"). Exit status:
    /// 0 every check holds; 1 some check fails (and every one could be checked); 2 something
    /// could not be checked (a sweep not run or not finished, results missing or unreadable).
    Verify {
        /// Profile of the sweeps. Without it: paper where the shipped results hold every paper
        /// sweep (and no --runs-dir is given), else each sweep's default_profile.
        #[arg(long)]
        profile: Option<String>,
        /// Check your own runs in this folder instead of the shipped results.
        #[arg(long)]
        runs_dir: Option<PathBuf>,
        /// The shipped results (the repository's `results/`), read when no --runs-dir is given,
        /// and for the paper-profile judgement beside each check.
        #[arg(long, default_value = "results")]
        results_dir: PathBuf,
        /// Folder of the sweep files (global_view.yaml, curriculum.yaml, local_view.yaml,
        /// transfer_rooms9.yaml, teacher_masking.yaml, opposite_teacher.yaml).
        #[arg(long, default_value = "sweeps")]
        sweeps_dir: PathBuf,
        /// Also check sweeps with jobs not done, on the jobs that are (each such claim says on
        /// how many); without it such a sweep is NOT RUN.
        #[arg(long)]
        allow_incomplete: bool,
    },
    /// Put every curve's final value from your runs beside the shipped one, with each seed
    /// spread, and say of each: identical, within seed noise, DIFFERS (Welch's t-test,
    /// Holm-corrected over every curve tested), or that one seed a side cannot be judged.
    /// Exit status 1 if any curve differs.
    Compare {
        /// quick or paper (each sweep's default_profile if absent).
        #[arg(long)]
        profile: Option<String>,
        /// Your runs (`obslearn sweep --runs-dir`).
        #[arg(long, default_value = "runs")]
        runs_dir: PathBuf,
        /// The shipped results (the repository's `results/`).
        #[arg(long, default_value = "results")]
        results_dir: PathBuf,
        /// Folder of the sweep files (global_view.yaml, ...).
        #[arg(long, default_value = "sweeps")]
        sweeps_dir: PathBuf,
        /// Only these seeds, on both sides: your runs are a piece of the sweeps (`sweep
        /// --seeds`), compared with the shipped runs of the same seeds. On a CPU with the same
        /// gemm kernels they match to the digit; a piece of one seed is judged with the spread
        /// of the shipped sweep's seeds.
        #[arg(long, value_delimiter = ',', value_name = "SEED,...")]
        seeds: Vec<u64>,
    },
    /// Learning curves of any sweep, yours or the paper's: one curve per value of an axis
    /// (--by), one panel per value of another (--facet), the band a 95% bootstrap interval
    /// over seeds, the level's oracle and blind tour where a panel is on one level. Writes
    /// SVG, PNG and a CSV of final values, by default into plots/ of the profile's figures
    /// folder (reports/plots/ for the shipped paper results, reports/runs/P/plots/ for runs).
    Plot {
        #[command(flatten)]
        analysis: crate::report::by_axis::Analysis,
        /// Draw here instead.
        #[arg(long)]
        output_dir: Option<PathBuf>,
    },
    /// Final values of any sweep's curves (mean over the last 10% of training, then over
    /// seeds, with a 95% bootstrap interval), one row per value of --by in each --facet
    /// panel, then the difference between every two rows of a panel with its interval.
    Table {
        #[command(flatten)]
        analysis: crate::report::by_axis::Analysis,
        /// Also write the table as CSV to this file.
        #[arg(long, value_name = "FILE")]
        csv: Option<PathBuf>,
    },
    /// Open recordings in rerun's viewer (`pip install rerun-sdk==0.36.3`): the native one
    /// where a display is there; with --web, or with no display, rerun's web viewer served on
    /// this machine, whose address is printed (Ctrl-C stops it).
    View {
        /// A .rrd file, or a job folder (runs/<sweep>/<id>: each finished stage's episode
        /// recording and the training curves).
        path: PathBuf,
        /// Serve the web viewer (on 127.0.0.1) instead of opening a window.
        #[arg(long)]
        web: bool,
        /// The web viewer's port; 0 picks a free one.
        #[arg(long, default_value_t = 9090)]
        port: u16,
    },
    /// What differs between two job folders (runs/<sweep>/<id>) or two sweeps' runs folders
    /// (runs/<sweep>): only the config keys that differ, then the final evaluations side by
    /// side (for two sweeps, each variant's mean over its seeds).
    Diff { a: PathBuf, b: PathBuf },
    /// Print throughput figures.
    Bench {
        #[command(subcommand)]
        command: BenchCommand,
    },
}

/// `obslearn train`'s arguments. With an experiment file the flags are shorthands for its keys
/// (`--channels LA` is `--set channels=LA`); without one they describe the whole run, with the
/// defaults given in brackets.
#[derive(clap::Args)]
struct TrainFlags {
    /// An experiment file (e.g. experiments/local_view.yaml), run as one job in
    /// `--runs-dir`/train-<file name>/<id>. Run again, it resumes, or says it is done.
    experiment: Option<PathBuf>,
    /// Level of every stage [1]: 0, 1, 2, 3, rooms9, or a map (`corridor` for
    /// levels/corridor.txt, or a path).
    #[arg(long)]
    level: Option<Level>,
    /// [global]
    #[arg(long, value_enum)]
    view: Option<View>,
    /// LA, LAG, LAT or LAGT [LAG].
    #[arg(long)]
    channels: Option<Channels>,
    /// LSTM size; 0 = feed-forward [0].
    #[arg(long)]
    memory: Option<usize>,
    /// Environment steps of every learning stage, e.g. 2e5 [200000]. With an experiment file
    /// its evaluations stay `evaluation.every` apart (`--set evaluation.every=...` to change).
    #[arg(long, value_parser = step_count)]
    steps: Option<u64>,
    /// [1]
    #[arg(long)]
    seed: Option<u64>,
    /// [a2c]
    #[arg(long, value_enum)]
    algorithm: Option<Algorithm>,
    /// CPU threads of the backend [1]. A second thread takes half of each large matrix product
    /// (about 1.3x steps/s for one job at 64 environments, less at 16); one job per core runs
    /// faster in all, which is how sweeps run. Results do not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// [flex]
    #[arg(long, value_enum)]
    backend: Option<Backend>,
    /// The training arithmetic [native]: `portable` gives the same results on every x86-64
    /// machine (docs/numerics.md).
    #[arg(long, value_enum)]
    numerics: Option<Numerics>,
    /// Learning rate (RMSProp).
    #[arg(long)]
    learning_rate: Option<f64>,
    /// Environments per batch (A2C) or per worker (A3C).
    #[arg(long)]
    num_envs: Option<usize>,
    /// Width of the fully connected layer.
    #[arg(long)]
    hidden: Option<usize>,
    /// Stride of the second conv layer.
    #[arg(long)]
    conv2_stride: Option<usize>,
    /// Episodes of each evaluation, with the teacher shown (and hidden, where the variant shows
    /// it); without an experiment file one evaluation after training, 0 for none [100].
    #[arg(long)]
    eval_episodes: Option<usize>,
    /// Without an experiment file: save a checkpoint (network and optimiser) into this folder at
    /// the end. (An experiment's job folder holds one per stage.)
    #[arg(long)]
    save: Option<PathBuf>,
    /// With an experiment file: override one of its keys, as `sweep --set` does (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// With an experiment file: print the resolved config (YAML) and exit.
    #[arg(long)]
    print_config: bool,
    /// With an experiment file: the results folder [runs].
    #[arg(long)]
    runs_dir: Option<PathBuf>,
    #[command(flatten)]
    viewer: Viewer,
}

impl TrainFlags {
    /// The flags given, as `KEY=VALUE` overrides of an experiment file, before its `--set`s.
    fn as_overrides(&self) -> Vec<String> {
        // A name as itself (`channels=LA`, as a user would type it), a number as JSON.
        fn yaml<T: serde::Serialize>(value: &T) -> String {
            match serde_json::to_value(value).expect("a plain value") {
                serde_json::Value::String(name) => name,
                other => other.to_string(),
            }
        }
        let given = [
            ("level", self.level.as_ref().map(yaml)),
            ("view", self.view.as_ref().map(yaml)),
            ("channels", self.channels.as_ref().map(yaml)),
            ("memory", self.memory.as_ref().map(yaml)),
            ("steps", self.steps.as_ref().map(yaml)),
            ("seed", self.seed.as_ref().map(yaml)),
            ("learner.algorithm", self.algorithm.as_ref().map(yaml)),
            ("threads", self.threads.as_ref().map(yaml)),
            ("backend", self.backend.as_ref().map(yaml)),
            ("learner.numerics", self.numerics.as_ref().map(yaml)),
            ("learner.learning_rate", self.learning_rate.as_ref().map(yaml)),
            ("learner.num_envs", self.num_envs.as_ref().map(yaml)),
            ("evaluation.episodes", self.eval_episodes.as_ref().map(yaml)),
            ("learner.network.hidden", self.hidden.as_ref().map(yaml)),
            (
                "learner.network.conv2_stride",
                self.conv2_stride.as_ref().map(yaml),
            ),
        ];
        given
            .into_iter()
            .filter_map(|(key, value)| Some(format!("{key}={}", value?)))
            .chain(self.overrides.iter().cloned())
            .collect()
    }

    /// The quick look's arguments (no experiment file).
    fn quick_look(self) -> anyhow::Result<crate::commands::TrainArgs> {
        let only_with_a_file = [
            ("--set", !self.overrides.is_empty()),
            ("--print-config", self.print_config),
            ("--runs-dir", self.runs_dir.is_some()),
            ("--connect", self.viewer.connect.is_some()),
            ("--spawn", self.viewer.spawn),
        ];
        if let Some((flag, _)) = only_with_a_file.iter().find(|(_, given)| *given) {
            anyhow::bail!(
                "{flag} works on an experiment file: `obslearn train experiments/global_view.yaml {flag} ...`"
            );
        }
        let defaults = LearnerConfig::default();
        let network = crate::learner::NetworkConfig {
            hidden: self.hidden.unwrap_or(defaults.network.hidden),
            conv2_stride: self.conv2_stride.unwrap_or(defaults.network.conv2_stride),
            ..defaults.network.clone()
        };
        let learner = LearnerConfig {
            algorithm: self.algorithm.unwrap_or(Algorithm::A2c),
            memory: self.memory.unwrap_or(0),
            learning_rate: self.learning_rate.unwrap_or(defaults.learning_rate),
            num_envs: self.num_envs.unwrap_or(defaults.num_envs),
            numerics: self.numerics.unwrap_or(defaults.numerics),
            network,
            ..defaults
        };
        Ok(crate::commands::TrainArgs {
            world: WorldConfig::new(
                self.level.unwrap_or(Level::L1),
                self.view.unwrap_or(View::Global),
                self.channels.unwrap_or(Channels::LAG),
            ),
            learner,
            steps: self.steps.unwrap_or(200_000),
            seed: self.seed.unwrap_or(1),
            threads: self.threads.unwrap_or(1),
            backend: self.backend.unwrap_or(Backend::Flex),
            save: self.save,
            evaluation_episodes: self.eval_episodes.unwrap_or(100),
        })
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Launcher {
    Local,
    Slurm,
}

#[derive(Subcommand)]
enum WorldCommand {
    /// Print a level's layout and a sample observation as text.
    Show {
        /// 0, 1, 2, 3, rooms9, or a map (`corridor` for levels/corridor.txt, or a path).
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
        /// A built-in level (0, 1, 2, 3, rooms9) or a map (`corridor` for levels/corridor.txt,
        /// or a path).
        #[arg(long, default_value = "1")]
        level: Level,
        /// Output file, .png or .svg.
        #[arg(short, long)]
        output: PathBuf,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Training steps per second, acting and learning included (FF and LSTM, global and local).
    Train(crate::bench::TrainBench),
    /// The network's two convolutions (global level 1 shapes) as burn's `Conv2d` and as the
    /// model's gather-and-matmul `Conv3x3`, forward and forward+backward, one thread.
    Conv {
        #[arg(long, default_value_t = 15, value_parser = at_least_one)]
        runs: usize,
    },
    /// Environment steps per second, observations included, one thread.
    World {
        #[arg(long, default_value_t = 64, value_parser = at_least_one)]
        batch: usize,
        #[arg(long, default_value_t = 7, value_parser = at_least_one)]
        runs: usize,
        /// Instead: count the distinct learner windows per unroll under the policy of this
        /// checkpoint (a stage's `checkpoint/` or `train --save`'s folder), on the local view of
        /// `--level` with `--channels`, beside random actions.
        #[arg(long)]
        policy: Option<PathBuf>,
        /// The level of --policy (default 3); without it, measure this level (a built-in one or
        /// a map) in both views instead of the default table; repeatable.
        #[arg(long)]
        level: Vec<Level>,
        /// With --policy.
        #[arg(long, default_value = "LAT")]
        channels: Channels,
    },
}

/// A number of steps, whole or in exponent form (`200000`, `2e5`).
fn step_count(text: &str) -> Result<u64, String> {
    let steps = match text.parse::<u64>() {
        Ok(n) => n,
        Err(_) => match text.parse::<f64>() {
            Ok(x) if x.fract() == 0.0 && (0.0..1.8e19).contains(&x) => x as u64,
            _ => return Err(format!("`{text}` is not a whole number of steps")),
        },
    };
    // Zero is refused with the run's other bounds (`--steps: 0 is outside ...`).
    Ok(steps)
}

/// Runs the parsed command; the exit status is what the command's outcome calls for
/// (`verify`: 0 every check holds, 1 some check fails, 2 something could not be checked).
pub fn run(cli: Cli) -> ExitCode {
    output_errors_are_errors();
    // Only where jobs train: not for a dry run or a printed config.
    let viewer = match &cli.command {
        Command::Sweep {
            viewer,
            dry_run: false,
            print_config: false,
            ..
        }
        | Command::RunJob {
            viewer,
            print_config: false,
            ..
        } => viewer.address(),
        Command::Train(flags) if flags.experiment.is_some() && !flags.print_config => flags.viewer.address(),
        _ => Ok(None),
    };
    match viewer {
        // SAFETY: no other thread of ours runs yet. The jobs read it, and those a launcher
        // starts inherit it.
        Ok(Some(url)) => unsafe { std::env::set_var(crate::sweep::job::VIEWER_VARIABLE, url) },
        Ok(None) => {}
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::FAILURE;
        }
    }
    let result = match cli.command {
        Command::World {
            command:
                WorldCommand::Show {
                    level,
                    view,
                    channels,
                    seed,
                },
        } => {
            crate::commands::world_show(level, view, channels, seed);
            Ok(())
        }
        Command::World {
            command: WorldCommand::Render { level, output },
        } => crate::commands::world_render(level, &output),
        Command::Train(flags) => match flags.experiment.clone() {
            Some(file) => {
                let runs_dir = flags.runs_dir.clone().unwrap_or_else(|| PathBuf::from("runs"));
                let loaded = if flags.save.is_some() {
                    Err(anyhow::anyhow!(
                        "--save: an experiment's job folder holds a checkpoint per stage; use `obslearn train` without a file to save elsewhere"
                    ))
                } else {
                    crate::sweep::load_experiment_job(&file, &flags.as_overrides(), None)
                };
                loaded.and_then(|sweep| {
                    if flags.print_config {
                        crate::commands::print_configs(&sweep, None)
                    } else {
                        crate::commands::train_experiment(&sweep, &runs_dir)
                    }
                })
            }
            None => flags.quick_look().and_then(|args| {
                let episodes = args.evaluation_episodes;
                crate::commands::train(&args, true).map(|s| {
                    println!(
                        "{} episodes; last 500: {:.2} steps to goal, {:.1}% success; {:.0} env-steps/s",
                        s.episodes,
                        s.mean_steps,
                        100.0 * s.success_rate,
                        s.steps_per_second
                    );
                    if let Some((steps, success)) = s.evaluation {
                        println!(
                            "evaluation after training ({episodes} episodes, teacher shown): {steps:.2} steps to goal, {:.1}% success",
                            100.0 * success
                        );
                    }
                })
            }),
        },
        Command::View { path, web, port } => crate::viewer::view(
            &crate::viewer::ViewRequest {
                path: &path,
                web,
                port,
            },
            |line| println!("{line}"),
        ),
        Command::Diff { a, b } => crate::report::diff::diff(&a, &b).map(|text| print!("{text}")),
        Command::Sweep {
            selection,
            jobs,
            dry_run,
            print_config,
            viewer: _,
            launcher,
            slurm,
        } => selection.load().and_then(|sweep| {
            let runs_dir = &selection.runs_dir;
            if print_config {
                crate::commands::print_configs(&sweep, None)
            } else if let Launcher::Slurm = launcher {
                crate::commands::submit_to_slurm(&sweep, runs_dir, &slurm, dry_run)
            } else if dry_run {
                crate::commands::print_job_table(&sweep, runs_dir);
                Ok(())
            } else {
                crate::commands::run_sweep(&sweep, runs_dir, jobs)
            }
        }),
        Command::Status { selection } => selection
            .load()
            .map(|sweep| crate::commands::print_status(&sweep, &selection.runs_dir)),
        Command::RunJob {
            selection,
            index,
            print_config,
            progress_json,
            viewer: _,
        } => selection.load().and_then(|sweep| {
            if print_config {
                crate::commands::print_configs(&sweep, Some(index))
            } else {
                crate::commands::run_job(&sweep, index, &selection.runs_dir, progress_json)
            }
        }),
        Command::Collect {
            selection,
            publish,
            results_dir,
            allow_incomplete,
        } => selection.load().and_then(|sweep| {
            crate::commands::collect(
                &sweep,
                &selection.runs_dir,
                publish.then_some(results_dir.as_path()),
                allow_incomplete,
            )
        }),
        Command::Record {
            source,
            level,
            view,
            episodes,
            no_teacher,
            seed,
            output,
        } => crate::commands::record(&source, level, view, episodes, no_teacher, seed, &output),
        Command::Report {
            figure,
            all: _,
            sweep,
            profile,
            runs_dir,
            results_dir,
            sweeps_dir,
            output_dir,
        } => crate::commands::report(&crate::commands::ReportRequest {
            figure: figure.as_deref(),
            sweep: sweep.as_deref(),
            profile: profile.as_deref(),
            source: Source::new(runs_dir.as_deref(), &results_dir),
            output_dir: output_dir.as_deref(),
            sweeps_dir: &sweeps_dir,
        }),
        Command::Verify {
            profile,
            runs_dir,
            results_dir,
            sweeps_dir,
            allow_incomplete,
        } => {
            let verdict = crate::commands::verify(
                &sweeps_dir,
                &Source::new(runs_dir.as_deref(), &results_dir),
                &results_dir,
                profile.as_deref(),
                allow_incomplete,
            );
            return match verdict {
                Ok(verdict) => ExitCode::from(verdict as u8),
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::from(crate::commands::Verdict::NotChecked as u8)
                }
            };
        }
        Command::Compare {
            profile,
            runs_dir,
            results_dir,
            sweeps_dir,
            seeds,
        } => crate::commands::compare(&runs_dir, &results_dir, &sweeps_dir, profile.as_deref(), &seeds),
        Command::Plot {
            analysis,
            output_dir,
        } => crate::commands::plot(&analysis, output_dir.as_deref()),
        Command::Table { analysis, csv } => crate::commands::table(&analysis, csv.as_deref()),
        Command::Reference { json, level } => crate::commands::print_reference(json, &level),
        Command::Bench {
            command: BenchCommand::Train(bench),
        } => crate::bench::bench_train(&bench),
        Command::Bench {
            command: BenchCommand::Conv { runs },
        } => crate::bench::bench_conv(runs),
        Command::Bench {
            command:
                BenchCommand::World {
                    batch,
                    runs,
                    policy,
                    level,
                    channels,
                },
        } => match policy {
            Some(_) if level.len() > 1 => Err(anyhow::anyhow!("--policy takes one --level")),
            Some(dir) => {
                let level = level.first().copied().unwrap_or(Level::L3);
                crate::bench::bench_windows(&dir, &WorldConfig::new(level, View::Local, channels))
            }
            None => {
                crate::bench::bench_world(batch, runs, &level);
                Ok(())
            }
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => match e.downcast_ref::<crate::commands::Interrupted>() {
            Some(crate::commands::Interrupted(signal)) => ExitCode::from((128 + signal) as u8),
            None => {
                let _ = writeln!(std::io::stderr(), "error: {e:#}");
                ExitCode::FAILURE
            }
        },
    }
}

/// Makes a failed write to stdout or stderr (a full disk, a closed pipe) end the command with
/// its error, as every other failure does, rather than with a panic's message and backtrace.
/// (A closed stdout needs nothing: Rust opens /dev/null in its place at start-up.)
fn output_errors_are_errors() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if let Some(stream) = ["stdout", "stderr"]
            .into_iter()
            .find(|s| message.starts_with(&format!("failed printing to {s}")))
        {
            let why = message.split(": ").last().unwrap_or(message);
            let _ = writeln!(std::io::stderr(), "error: cannot write to {stream}: {why}");
            std::process::exit(1);
        }
        default(info);
    }));
}
