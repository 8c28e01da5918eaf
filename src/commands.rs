//! What each subcommand does; `main.rs` only parses the command line and calls these.

use std::path::Path;

use anyhow::{Result, bail};

use crate::report::layout_figure::render_layout;
use crate::world::observation::ObservationWriter;
use crate::world::reference::reference;
use crate::world::{BatchEnv, Channels, Layout, Level, View, WorldConfig};

/// Prints a level's layout and one sample observation as text.
pub fn world_show(level: Level, view: View, channels: Channels, seed: u64) {
    let config = WorldConfig::new(level, view, channels);
    let env = BatchEnv::new(config.clone(), 1, seed);
    let layout = &env.layout;
    println!(
        "level {level}: {}x{} canvas, {} goal sites, {} doors, step limit {}",
        layout.height,
        layout.width,
        layout.goal_sites.len(),
        layout.doors.len(),
        config.step_limit
    );
    println!(
        "legend (a map's characters, so the layout can be saved as one): {}\n",
        crate::world::map::ALPHABET
    );
    println!("{}", layout.to_text());
    let state = &env.envs()[0];
    let (lr, lc) = layout.row_col(state.learner);
    let (tr, tc) = layout.row_col(state.teacher);
    let (gr, gc) = layout.row_col(state.goal(layout));
    println!(
        "sample episode (seed {seed}): learner at ({lr},{lc}), teacher at ({tr},{tc}), goal at ({gr},{gc})"
    );
    let [planes, h, w] = env.obs_shape();
    println!(
        "observation ({view:?} view, {channels}): {planes} planes of {h}x{w}\n",
        view = view
    );
    let writer = ObservationWriter::new(&config, layout);
    print!("{}", writer.to_text(env.observations(), w));
}

pub fn world_render(level: Level, output: &Path) -> Result<()> {
    render_layout(&Layout::new(level), output)?;
    println!("wrote {}", output.display());
    Ok(())
}

/// Prints the oracle and blind-tour steps to goal of `levels` (every built-in level if none).
pub fn print_reference(json: bool, levels: &[Level]) -> Result<()> {
    let levels = if levels.is_empty() {
        &Level::ALL[..]
    } else {
        levels
    };
    let refs: Vec<_> = levels.iter().copied().map(reference).collect();
    if json {
        println!("{}", serde_json::to_string_pretty(&refs)?);
        return Ok(());
    }
    println!(
        "expected steps to goal (spawn uniform over the spawn cells, goal uniform over the other sites)"
    );
    println!("{:<12} {:>8} {:>14}", "level", "oracle", "blind tour");
    for r in &refs {
        let tour = match (r.blind_tour, r.blind_tour_at_most) {
            (Some(exact), _) => format!("{exact:.3}"),
            (None, Some(bound)) => format!("<= {bound:.3}"),
            (None, None) => "-".to_owned(),
        };
        println!("{:<12} {:>8.3} {:>14}", r.level.to_string(), r.oracle, tour);
    }
    println!(
        "oracle: sees the goal, walks a shortest path. blind tour: goal hidden, perfect memory,\nvisits the sites in the order that minimises expected arrival time (exact subset DP)."
    );
    if refs.iter().any(|r| r.blind_tour.is_none()) {
        println!(
            "<= : too many sites for the exact DP; the expected steps of a good order (nearest site first,\nthen improved by moving sites), so the best blind tour takes at most this."
        );
    }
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
    /// Episodes of the evaluation after training (the teacher shown); 0: none.
    pub evaluation_episodes: usize,
}

/// The outcome of a training run, as the learning tests read it.
#[derive(Clone, Copy, Debug)]
pub struct TrainSummary {
    /// Mean steps to goal over the last 500 episodes.
    pub mean_steps: f64,
    pub success_rate: f64,
    pub steps_per_second: f64,
    pub episodes: usize,
    /// Mean steps to goal and success rate of the evaluation after training, if one ran.
    pub evaluation: Option<(f64, f64)>,
}

/// The bounds a sweep's experiment is held to, for `train`'s flags: a message names the flag
/// (`learner.network.hidden` is `--hidden`).
fn validate_train(args: &TrainArgs) -> Result<()> {
    let max_steps = crate::sweep::experiment::MAX_STAGE_STEPS;
    if !(1..=max_steps).contains(&args.steps) {
        bail!("--steps: {} is outside 1..={max_steps}", args.steps);
    }
    if args.learner.numerics == crate::learner::Numerics::Portable
        && args.backend != crate::learner::Backend::Flex
    {
        bail!("--numerics portable runs on the flex backend only");
    }
    args.learner.validate().map_err(|invalid| {
        let flag = invalid
            .key
            .rsplit('.')
            .next()
            .unwrap_or(&invalid.key)
            .replace('_', "-");
        anyhow::anyhow!("--{flag}: {}", invalid.why)
    })
}

/// Trains one learner on one level and reports progress; the library side of `obslearn train`.
/// The level is a one-stage curriculum run by the same stage runner as a sweep's jobs, with
/// one evaluation at its end and nothing written (but `--save`'s checkpoint).
pub fn train(args: &TrainArgs, show_progress: bool) -> Result<TrainSummary> {
    use crate::learner::stage_runner::{EvaluationPlan, StageEnd, StagePlan, StageStart, run_stage};
    use crate::learner::{Agent, StageSpec, backend};

    validate_train(args)?;
    backend::set_threads(args.threads)?;
    let device = backend::device(args.backend)?;
    let obs_shape = BatchEnv::new(args.world.clone(), 1, 0).obs_shape();
    let mut agent = Agent::new(
        args.learner.clone(),
        obs_shape,
        device,
        crate::world::Rng::derive(args.seed, "init", 0).next_u64(),
    );
    let plan = StagePlan {
        index: 0,
        spec: StageSpec {
            world: args.world.clone(),
            steps: args.steps,
            masking: Vec::new(),
            seed: args.seed,
        },
        learn: true,
        recent_episodes: 500,
        evaluation: EvaluationPlan {
            every: 0,
            episodes: args.evaluation_episodes,
            seed: args.seed,
        },
    };
    let mut watcher = TrainWatcher::new(args.steps, show_progress);
    let rows = match run_stage(&mut agent, &plan, StageStart::beginning(&plan, 0), &mut watcher)? {
        StageEnd::Finished(rows) => rows,
        StageEnd::Stopped { .. } => unreachable!("the quick look never asks to stop"),
    };
    watcher.bar.finish();
    if let Some(dir) = &args.save {
        crate::learner::checkpoint::save(&agent, dir)?;
    }
    Ok(TrainSummary {
        mean_steps: watcher.recent.0,
        success_rate: watcher.recent.1,
        steps_per_second: watcher.rate,
        episodes: watcher.episodes,
        evaluation: rows.evaluations.first().map(|e| (e.mean_steps, e.success_rate)),
    })
}

/// The quick look's progress: a bar on a terminal, else a line per tenth of the run.
struct TrainWatcher {
    bar: indicatif::ProgressBar,
    lines: bool,
    next_line: u64,
    steps: u64,
    /// Mean steps to goal and success rate of the runner's recent episodes, at the last update.
    recent: (f64, f64),
    episodes: usize,
    rate: f64,
}

impl TrainWatcher {
    fn new(steps: u64, show_progress: bool) -> Self {
        let bar = if show_progress {
            indicatif::ProgressBar::new(steps)
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} steps  {msg}  eta {eta}")
                .expect("template"),
        );
        Self {
            lines: show_progress && bar.is_hidden(),
            bar,
            next_line: steps / 10,
            steps,
            recent: (0.0, 0.0),
            episodes: 0,
            rate: 0.0,
        }
    }
}

impl crate::learner::stage_runner::StageWatcher for TrainWatcher {
    fn update(
        &mut self,
        p: &crate::learner::Progress,
        recent: &crate::learner::stage_runner::RecentEpisodes,
    ) {
        self.recent = (recent.mean_steps(), recent.success_rate());
        self.episodes += p.episodes.len();
        self.rate = p.steps_per_second;
        self.bar.set_position(p.stage_step);
        let message = format!(
            "{:.0} steps/s, last {} episodes: {:.1} steps, {:.0}% success, entropy {:.2}",
            self.rate,
            recent.len(),
            self.recent.0,
            100.0 * self.recent.1,
            p.stats.entropy
        );
        if self.lines && p.stage_step >= self.next_line {
            eprintln!("{}/{} steps: {message}", p.stage_step, self.steps);
            self.next_line += self.steps / 10;
        }
        self.bar.set_message(message);
    }
}

/// `--print-config`: the resolved config of every job (or of job `index`) as YAML, each under
/// a comment with its index, id and labels.
pub fn print_configs(sweep: &crate::sweep::Sweep, index: Option<usize>) -> Result<()> {
    if let Some(i) = index {
        sweep.job(i)?;
    }
    for job in sweep.jobs.iter().filter(|j| index.is_none_or(|i| i == j.index)) {
        let labels: Vec<String> = job.labels.iter().map(|(k, v)| format!("{k}={v}")).collect();
        println!("# job {} ({}): {}", job.index, job.id, labels.join(" "));
        print!("{}", serde_norway::to_string(&job.config)?);
    }
    Ok(())
}

/// ` (the piece of seeds 1, 2)` for a `--seeds` piece, else nothing.
fn piece_note(sweep: &crate::sweep::Sweep) -> String {
    if sweep.piece_seeds.is_empty() {
        return String::new();
    }
    let seeds: Vec<String> = sweep.piece_seeds.iter().map(u64::to_string).collect();
    format!(" (the piece of seeds {})", seeds.join(", "))
}

/// `obslearn sweep --dry-run`: the job table. Returns how many jobs are not done.
pub fn print_job_table(sweep: &crate::sweep::Sweep, runs_dir: &Path) -> usize {
    use crate::sweep::job::{JobState, is_running, job_dir, job_state, resume_point};
    println!(
        "sweep {} (profile {}): {} jobs{}",
        sweep.name,
        sweep.profile.as_deref().unwrap_or("none"),
        sweep.jobs.len(),
        piece_note(sweep)
    );
    // Each label column as wide as its longest value or name, at least 10.
    let columns: Vec<&str> = sweep.axes.iter().map(String::as_str).chain(["seed"]).collect();
    let widths: Vec<usize> = columns
        .iter()
        .enumerate()
        .map(|(k, axis)| {
            sweep
                .jobs
                .iter()
                .filter_map(|j| j.labels.get(k).map(|(_, v)| v.len()))
                .chain([axis.len(), 10])
                .max()
                .unwrap_or(10)
        })
        .collect();
    let mut header = format!("{:>5}  {:<12}", "index", "id");
    for (axis, width) in columns.iter().zip(&widths) {
        header.push_str(&format!("  {axis:<width$}"));
    }
    println!("{header}  {:>10}  stages  state", "steps");
    let mut counts = std::collections::BTreeMap::new();
    for job in &sweep.jobs {
        let mut line = format!("{:>5}  {:<12}", job.index, job.id);
        for ((_, value), width) in job.labels.iter().zip(&widths) {
            line.push_str(&format!("  {value:<width$}"));
        }
        let stages: Vec<String> = job
            .config
            .curriculum
            .iter()
            .map(|s| {
                // L1 for built-in level 1; a map by its name.
                let level = match s.level.map() {
                    None => format!("L{}", s.level),
                    Some(map) => map.name.clone(),
                };
                if s.learn { level } else { format!("eval:{level}") }
            })
            .collect();
        let dir = job_dir(runs_dir, sweep, job);
        let state = job_state(&dir, job);
        let running = matches!(state, JobState::Pending | JobState::Partial { .. }) && is_running(&dir);
        *counts
            .entry(if running { "running" } else { state.kind() })
            .or_insert(0usize) += 1;
        let resumes = match resume_point(&dir) {
            Some((stage, step)) if state != JobState::Done => {
                format!(", resumes stage {stage} at step {step}")
            }
            _ => String::new(),
        };
        println!(
            "{line}  {:>10}  {}  {state}{resumes}{}",
            job.config.total_steps(),
            stages.join(">"),
            if running { ", running" } else { "" }
        );
    }
    let counts_done = counts.get("done").copied().unwrap_or(0);
    let counts: Vec<String> = counts.iter().map(|(k, n)| format!("{n} {k}")).collect();
    println!("{}", counts.join(", "));
    for warning in status_warnings(sweep, runs_dir) {
        println!("warning: {warning}");
    }
    sweep.jobs.len() - counts_done
}

/// What `status` should warn of: job folders the sweep no longer expands to (an older
/// numerics version, or a changed config), and finished jobs made by different builds.
fn status_warnings(sweep: &crate::sweep::Sweep, runs_dir: &Path) -> Vec<String> {
    let mut warnings = Vec::new();
    // The jobs of the sweep's other profiles (and seeds, for a piece) share its runs folder
    // and are not stale.
    let mut ids: std::collections::BTreeSet<String> = sweep.jobs.iter().map(|j| j.id.clone()).collect();
    if !sweep.piece_seeds.is_empty()
        && let Ok(whole) =
            crate::sweep::load_sweep_with(&sweep.path, sweep.profile.as_deref(), &sweep.overrides)
    {
        ids.extend(whole.jobs.into_iter().map(|j| j.id));
    }
    for profile in sweep
        .profiles
        .iter()
        .filter(|p| Some(*p) != sweep.profile.as_ref())
    {
        if let Ok(other) = crate::sweep::load_sweep_with(&sweep.path, Some(profile), &sweep.overrides) {
            ids.extend(other.jobs.into_iter().map(|j| j.id));
        }
    }
    let stale = std::fs::read_dir(runs_dir.join(&sweep.name))
        .map(|entries| {
            entries
                .filter_map(|e| e.ok())
                .filter(|e| e.path().join("config.json").exists())
                .filter(|e| !ids.contains(e.file_name().to_str().unwrap_or("")))
                .count()
        })
        .unwrap_or(0);
    if stale > 0 {
        warnings.push(format!(
            "{stale} job folders under {} are not jobs of this sweep as it expands now nor of its other profiles (made under another numerics version than {}, with --set, or with another config); they are ignored",
            runs_dir.join(&sweep.name).display(),
            crate::learner::NUMERICS_VERSION
        ));
    }
    let mut builds = std::collections::BTreeSet::new();
    for job in &sweep.jobs {
        let manifest = crate::sweep::job::job_dir(runs_dir, sweep, job).join("manifest.json");
        if let Some(m) = std::fs::read_to_string(manifest)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        {
            // Older manifests have no diff hash; a clean tree's is empty: the same build.
            let diff = m["diff_hash"].as_str().unwrap_or("");
            builds.insert(format!(
                "commit {} (dirty {}, diff \"{diff}\", numerics {})",
                m["commit"], m["dirty"], m["numerics_version"]
            ));
        }
    }
    if builds.len() > 1 {
        warnings.push(format!(
            "the finished jobs come from {} builds: {}",
            builds.len(),
            builds.into_iter().collect::<Vec<_>>().join(", ")
        ));
    }
    warnings
}

/// `obslearn sweep`: runs the jobs not done; an error if any failed.
/// Refuses a results folder that cannot be written (read-only, full, not ours) before any job
/// starts, instead of every job failing on it.
fn ensure_writable(runs_dir: &Path) -> Result<()> {
    std::fs::create_dir_all(runs_dir)
        .and_then(|()| tempfile::tempfile_in(runs_dir).map(drop))
        .map_err(|e| anyhow::anyhow!("--runs-dir {}: cannot write there: {e}", runs_dir.display()))
}

/// A sweep's live display on stderr: a bar per running job and one for the sweep on a
/// terminal, else (in a log file, where indicatif hides the bars) a line per job that ends.
struct SweepBars {
    multi: indicatif::MultiProgress,
    overall: indicatif::ProgressBar,
    steps: std::sync::Mutex<SweepSteps>,
}

/// Training steps of the jobs ended, and each running job's bar (its position: its steps).
#[derive(Default)]
struct SweepSteps {
    ended: u64,
    running: std::collections::BTreeMap<usize, indicatif::ProgressBar>,
}

impl SweepBars {
    fn new() -> Self {
        let multi = indicatif::MultiProgress::new();
        let overall = multi.add(indicatif::ProgressBar::new(1));
        overall.set_style(bar_style("sweep {prefix} [{bar:30}] {percent}% {msg} eta {eta}"));
        Self {
            multi,
            overall,
            steps: Default::default(),
        }
    }

    /// The counts, also after a reader thread panicked holding them (they are only shown).
    fn steps(&self) -> std::sync::MutexGuard<'_, SweepSteps> {
        self.steps
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn show_overall(&self, steps: &SweepSteps) {
        self.overall
            .set_position(steps.ended + steps.running.values().map(|bar| bar.position()).sum::<u64>());
    }
}

fn bar_style(template: &str) -> indicatif::ProgressStyle {
    indicatif::ProgressStyle::with_template(template)
        .expect("valid template")
        .progress_chars("=> ")
}

impl crate::sweep::launcher::SweepDisplay for SweepBars {
    fn begin(&self, launch: &crate::sweep::launcher::Launch) {
        self.overall.set_length(launch.steps.max(1));
        self.overall.set_prefix(launch.sweep.name.clone());
        if self.multi.is_hidden() {
            self.say(format!(
                "sweep {}: {} jobs to run, {} at a time, {} already done, {} copied from other sweeps",
                launch.sweep.name, launch.to_run, launch.parallel, launch.skipped, launch.copied
            ));
        }
    }

    fn job_started(&self, job: &crate::sweep::Job) {
        let bar = self
            .multi
            .add(indicatif::ProgressBar::new(job.config.total_steps().max(1)));
        bar.set_style(bar_style("  job {prefix} [{bar:25}] {pos}/{len} {msg}"));
        bar.set_prefix(format!(
            "{:>3} {}",
            job.index,
            crate::sweep::launcher::labels_line(job)
        ));
        self.steps().running.insert(job.index, bar);
    }

    fn job_progress(&self, job: &crate::sweep::Job, progress: &crate::sweep::job::JobProgress) {
        let steps = self.steps();
        if let Some(bar) = steps.running.get(&job.index) {
            bar.set_position(progress.step);
            bar.set_message(progress.message());
        }
        self.show_overall(&steps);
    }

    fn job_ended(&self, job: &crate::sweep::Job, line: String, counts: String) {
        let mut steps = self.steps();
        if let Some(bar) = steps.running.remove(&job.index) {
            bar.finish_and_clear();
        }
        steps.ended += job.config.total_steps();
        self.show_overall(&steps);
        drop(steps);
        self.say(format!("{line}; {counts}"));
        self.overall.set_message(counts);
    }

    /// Above the bars on a terminal, alone in a log file.
    fn say(&self, line: String) {
        if self.multi.is_hidden() {
            eprintln!("{line}");
        } else {
            let _ = self.multi.println(line);
        }
    }

    fn end(&self) {
        self.overall.finish_and_clear();
    }
}

pub fn run_sweep(sweep: &crate::sweep::Sweep, runs_dir: &Path, parallel: usize) -> Result<()> {
    ensure_writable(runs_dir)?;
    crate::sweep::folder::claim_runs_folder(sweep, runs_dir)?;
    let started = std::time::Instant::now();
    let summary = crate::sweep::launcher::run_sweep(sweep, runs_dir, parallel, &SweepBars::new())?;
    println!(
        "sweep {}: {} done, {} skipped (already done), {} copied (done in another sweep), {} running elsewhere, {} failed, in {:.1} s",
        sweep.name,
        summary.done,
        summary.skipped,
        summary.copied,
        summary.elsewhere,
        summary.failed.len(),
        started.elapsed().as_secs_f64()
    );
    for (index, why) in &summary.failed {
        println!("  job {index} failed: {why}");
    }
    if let Some(signal) = summary.stopped_by {
        println!(
            "stopped by {}: {} job(s) stopped with a resume point saved (jobs {}), {} not started; `{}` resumes the sweep",
            crate::sweep::launcher::signal_name(signal),
            summary.stopped.len(),
            summary
                .stopped
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", "),
            summary.not_started,
            sweep.command_line("sweep", runs_dir)
        );
        return Err(Interrupted(signal).into());
    }
    if summary.failed.is_empty() {
        // Every job is done here or by another launcher still at it.
        for line in next_steps(sweep, runs_dir, summary.elsewhere) {
            println!("{line}");
        }
    }
    if !summary.failed.is_empty() {
        anyhow::bail!(
            "{} of {} jobs failed; `{}` shows them",
            summary.failed.len(),
            sweep.jobs.len(),
            sweep.command_line("status", runs_dir)
        );
    }
    Ok(())
}

/// A command stopped by a signal; it exits with status 128 + the signal, as a shell reports it.
#[derive(Debug)]
pub struct Interrupted(pub i32);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "stopped by {}", crate::sweep::launcher::signal_name(self.0))
    }
}

impl std::error::Error for Interrupted {}

/// `obslearn run-job`: one job alone, as a scheduler's array task runs it.
pub fn run_job(
    sweep: &crate::sweep::Sweep,
    index: usize,
    runs_dir: &Path,
    progress_json: bool,
) -> Result<()> {
    use std::io::Write;
    ensure_writable(runs_dir)?;
    // No claim here: the launcher or the Slurm submit made it, and a cluster's nodes may see
    // the sweep file under another path than the login node.
    crate::sweep::job::stop_at_signals();
    let job = sweep.job(index)?;
    let bar = if progress_json {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(job.config.total_steps())
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} {msg} eta {eta}").expect("template"),
    );
    let mut report = |p: &crate::sweep::job::JobProgress| {
        if progress_json {
            let mut out = std::io::stdout().lock();
            // The launcher reads these lines; if it is gone, stop.
            if writeln!(out, "{}", serde_json::to_string(p).expect("json"))
                .and_then(|()| out.flush())
                .is_err()
            {
                std::process::exit(3);
            }
        } else {
            bar.set_position(p.step);
            bar.set_message(p.message());
        }
    };
    // To the log (never a panic on a full disk), and with the launcher to its display.
    let mut say = |note: String| {
        let _ = writeln!(std::io::stderr(), "job {index} ({}): {note}", job.id);
        if progress_json {
            let line = serde_json::to_string(&crate::sweep::job::JobNote { note }).expect("json");
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "{line}").and_then(|()| out.flush());
        }
    };
    crate::sweep::job::run_job(sweep, job, runs_dir, &mut report, &mut say)?;
    bar.finish_and_clear();
    let _ = writeln!(
        std::io::stderr(),
        "job {index} ({}) done: {}",
        job.id,
        crate::sweep::job::job_dir(runs_dir, sweep, job).display()
    );
    Ok(())
}

/// `obslearn train FILE`: the experiment file as one job in `runs_dir` (a sweep of one,
/// `sweep::load_experiment_job`), resumed if it was stopped and not rerun if it is done, then
/// each stage's final evaluation.
pub fn train_experiment(sweep: &crate::sweep::Sweep, runs_dir: &Path) -> Result<()> {
    use crate::sweep::job::{EVALUATIONS_FILE, JobState, job_dir, job_state, stage_dir};
    let job = &sweep.jobs[0];
    let dir = job_dir(runs_dir, sweep, job);
    if job_state(&dir, job) == JobState::Done {
        println!(
            "already done in {} (the same config and seed); remove the folder to train again",
            dir.display()
        );
    } else {
        run_job(sweep, 0, runs_dir, false)?;
    }
    println!(
        "final evaluations ({} episodes each):",
        job.config.evaluation.episodes
    );
    for (k, stage) in job.config.curriculum.iter().enumerate() {
        let table = crate::results::read_parquet(&stage_dir(&dir, k).join(EVALUATIONS_FILE))?;
        for crate::results::Evaluated {
            teacher_shown,
            mean_steps: steps,
            success_rate: success,
        } in crate::results::last_evaluation(&table)?
        {
            let teacher = match teacher_shown {
                true if job.config.channels.shows_teacher() => ", teacher shown",
                true => "",
                false => ", teacher hidden",
            };
            println!(
                "  stage {k} (level {}{teacher}): {:.2} steps to goal, {:.0}% success",
                stage.level,
                steps,
                100.0 * success
            );
        }
    }
    println!("job folder: {}", dir.display());
    Ok(())
}

/// What to run after `sweep` (or `status`): the jobs not done, else where the results are and
/// the commands that make tables and figures of them.
pub fn next_steps(sweep: &crate::sweep::Sweep, runs_dir: &Path, left: usize) -> Vec<String> {
    if left > 0 {
        let mut lines = vec![format!(
            "{left} of {} jobs not done; `{}` runs them (finished ones are skipped)",
            sweep.jobs.len(),
            sweep.command_line("sweep", runs_dir)
        )];
        // The repository's own results of this sweep, which need no training to draw.
        if sweep.overrides.is_empty()
            && let Ok(manifest) = crate::shipped::read_manifest(Path::new("results"), sweep)
        {
            lines.push(format!(
                "the repository ships this sweep's results ({} of {} jobs, results/{}/{}.*): `obslearn report` and `obslearn verify` with{} read them without training",
                manifest["jobs_done"],
                manifest["jobs"],
                sweep.profile.as_deref().unwrap_or("default"),
                sweep.name,
                sweep.profile.as_ref().map(|p| format!(" --profile {p}")).unwrap_or_else(|| " no --runs-dir".into())
            ));
        }
        return lines;
    }
    let mut lines = vec![
        format!(
            "results: {} ({} jobs{}, each in its own folder)",
            runs_dir.join(&sweep.name).display(),
            sweep.jobs.len(),
            piece_note(sweep)
        ),
        format!("  tables:  {}", sweep.command_line("collect", runs_dir)),
    ];
    if !sweep.piece_seeds.is_empty() {
        lines.push(format!(
            "  publish: {} --publish (adds this piece to the shipped results, keeping the other seeds' jobs there)",
            sweep.command_line("collect", runs_dir)
        ));
    }
    let name = sweep.path.file_name();
    // (figure, `--sweep FILE` where the sweep is not the figure's own file)
    let figures: Vec<(&str, String)> = crate::report::FIGURES
        .iter()
        .filter_map(|f| {
            let own = Path::new(f.sweep?);
            (own.file_name() == name).then(|| {
                let other = if own == sweep.path {
                    String::new()
                } else {
                    format!(
                        " --sweep {}",
                        crate::provenance::shell_line([sweep.path.to_string_lossy().as_ref()])
                    )
                };
                (f.id, other)
            })
        })
        .collect();
    let profile = sweep
        .profile
        .as_ref()
        .map(|p| format!(" --profile {p}"))
        .unwrap_or_default();
    let runs = crate::provenance::shell_line([runs_dir.to_string_lossy().as_ref()]);
    for (figure, other) in &figures {
        lines.push(format!(
            "  figure:  obslearn report --figure {figure}{other}{profile} --runs-dir {runs}"
        ));
    }
    // Any sweep: its curves by its first axis (the paper's sweeps too). plot and table read
    // the jobs without `--set` overrides, so they are not offered for a sweep that has any.
    if let Some(axis) = sweep.axes.first().filter(|_| sweep.overrides.is_empty()) {
        let file = crate::provenance::shell_line([sweep.path.to_string_lossy().as_ref()]);
        let facet = sweep
            .axes
            .get(1)
            .map(|f| format!(" --facet {f}"))
            .unwrap_or_default();
        lines.push(format!(
            "  curves:  obslearn plot {file} --by {axis}{facet}{profile} --runs-dir {runs}"
        ));
        lines.push(format!(
            "  table:   obslearn table {file} --by {axis}{facet}{profile} --runs-dir {runs}"
        ));
    }
    lines
}

/// `obslearn status`: each job's state, then what to run next.
pub fn print_status(sweep: &crate::sweep::Sweep, runs_dir: &Path) {
    let left = print_job_table(sweep, runs_dir);
    for line in next_steps(sweep, runs_dir, left) {
        println!("{line}");
    }
    let slurm = crate::sweep::slurm::submitted(sweep, runs_dir);
    if !slurm.is_empty() {
        println!(
            "Slurm array jobs submitted for this sweep: {} (task logs in {}/{}/slurm/)",
            slurm.join(", "),
            runs_dir.display(),
            sweep.name
        );
    }
}

/// `obslearn collect`: the runs tables, and with `publish` the shipped results. Jobs not done
/// make it fail after writing the runs tables (their finished stages are in them), and keep it
/// from publishing, unless `allow_incomplete`.
pub fn collect(
    sweep: &crate::sweep::Sweep,
    runs_dir: &Path,
    publish: Option<&Path>,
    allow_incomplete: bool,
) -> Result<()> {
    crate::sweep::folder::claim_runs_folder(sweep, runs_dir)?;
    let c = crate::sweep::collect::collect(sweep, runs_dir)?;
    println!(
        "{} episode rows -> {}",
        c.episodes.height(),
        c.paths.episodes.display()
    );
    println!(
        "{} curve bins ({} per stage) -> {}",
        c.curves.height(),
        crate::results::CURVE_BINS,
        c.paths.curves.display()
    );
    println!(
        "{} evaluation rows -> {}",
        c.evaluations.height(),
        c.paths.evaluations.display()
    );
    if !c.incomplete.is_empty() {
        println!(
            "{} of {} jobs are not done (their finished stages are included):",
            c.incomplete.len(),
            sweep.jobs.len()
        );
        for (index, state) in &c.incomplete {
            println!("  job {index}: {state}");
        }
        if !allow_incomplete {
            let mut command = vec!["obslearn".to_owned(), "sweep".to_owned()];
            command.push(sweep.path.to_string_lossy().into_owned());
            command.extend(sweep.selection_args());
            if runs_dir != Path::new("runs") {
                command.extend(["--runs-dir".to_owned(), runs_dir.to_string_lossy().into_owned()]);
            }
            bail!(
                "{} of {} jobs of {} are not done{}; `{}` finishes them (or collect with --allow-incomplete)",
                c.incomplete.len(),
                sweep.jobs.len(),
                sweep.name,
                if publish.is_some() {
                    ", so nothing was published"
                } else {
                    ""
                },
                crate::provenance::shell_line(command.iter().map(String::as_str))
            );
        }
    }
    if let Some(results_dir) = publish {
        if !sweep.overrides.is_empty() {
            bail!(
                "the shipped results are the sweep files' own: not publishing jobs run with --set {}",
                sweep.overrides.join(" --set ")
            );
        }
        for path in crate::shipped::publish(sweep, &c, runs_dir, results_dir, |lock| {
            eprintln!(
                "waiting for another publish into the same results (it holds {})",
                lock.display()
            )
        })? {
            println!("published -> {}", path.display());
        }
    }
    Ok(())
}

/// `obslearn record`: loads a learner from a job folder or checkpoint and records episodes.
pub fn record(
    source: &Path,
    level: Option<Level>,
    view: Option<View>,
    episodes: usize,
    no_teacher: bool,
    seed: u64,
    output: &Path,
) -> Result<()> {
    use anyhow::Context;
    if let Some(job) = crate::sweep::folder::job_folder_holding(output) {
        anyhow::bail!(
            "-o {}: inside the job folder {}, whose files are the job's own (checked against the hashes recorded when written); write the recording elsewhere",
            output.display(),
            job.display()
        );
    }
    // A checkpoint lives in runs/<sweep>/<job>/stage-K/checkpoint; the job folder holds config.json.
    let (job_dir, checkpoint) = if source.join("checkpoint.json").exists() {
        let job = source
            .parent()
            .and_then(Path::parent)
            .ok_or_else(|| anyhow::anyhow!("{}: not inside a job folder", source.display()))?;
        (job.to_owned(), source.to_owned())
    } else {
        let mut stages: Vec<usize> = std::fs::read_dir(source)
            .with_context(|| format!("reading {}", source.display()))?
            .filter_map(|e| e.ok()?.file_name().to_str()?.strip_prefix("stage-")?.parse().ok())
            .filter(|k| {
                crate::sweep::job::stage_dir(source, *k)
                    .join("checkpoint/checkpoint.json")
                    .exists()
            })
            .collect();
        stages.sort();
        let last = stages.last().ok_or_else(|| {
            anyhow::anyhow!(
                "{}: no finished stage with a checkpoint (is it a job folder?)",
                source.display()
            )
        })?;
        (
            source.to_owned(),
            crate::sweep::job::stage_dir(source, *last).join("checkpoint"),
        )
    };
    let config_path = job_dir.join("config.json");
    let stored: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&config_path)
            .with_context(|| format!("reading {}", config_path.display()))?,
    )?;
    let mut experiment: crate::sweep::Experiment = serde_json::from_value(stored["config"].clone())
        .with_context(|| format!("{}: not an obslearn job config", config_path.display()))?;
    let stage_index: usize = checkpoint
        .parent()
        .and_then(|p| p.file_name()?.to_str()?.strip_prefix("stage-")?.parse().ok())
        .unwrap_or(0);
    let mut stage = experiment.curriculum[stage_index.min(experiment.curriculum.len() - 1)].clone();
    if let Some(level) = level {
        stage.level = level;
        stage.step_limit = None;
    }
    if let Some(view) = view {
        experiment.view = view;
    }
    experiment.curriculum = vec![stage.clone()];
    experiment
        .validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", source.display()))?;
    let world = experiment.world(&stage);
    let device = crate::learner::backend::device(experiment.backend)?;
    let obs_shape = BatchEnv::new(world.clone(), 1, 0).obs_shape();
    let agent =
        crate::learner::checkpoint::load(&checkpoint, experiment.learner.clone(), obs_shape, device.clone())?;
    let acting = agent.acting_model();
    let summary =
        crate::recording::record_episodes(&acting, &device, &world, episodes, no_teacher, seed, output)?;
    println!(
        "wrote {}: {} episodes, {} steps, {} reached the goal (level {}, {:?} view, teacher {})",
        output.display(),
        summary.episodes,
        summary.steps,
        summary.successes,
        world.level,
        world.view,
        if no_teacher { "hidden" } else { "shown" }
    );
    println!(
        "open it with the rerun viewer {v}: pip install rerun-sdk=={v} && rerun {}",
        output.display(),
        v = crate::recording::RERUN_VERSION
    );
    Ok(())
}

/// What `obslearn report` draws, from where and into where.
pub struct ReportRequest<'a> {
    /// One figure's id, or every figure (`None`).
    pub figure: Option<&'a str>,
    pub sweep: Option<&'a Path>,
    /// The profile named on the command line; `None`: `report::default_profile`.
    pub profile: Option<&'a str>,
    pub source: crate::report::Source,
    /// `--output-dir`; `None`: `report::figures_folder` of each figure's profile.
    pub output_dir: Option<&'a Path>,
    /// The sweep files, for the checks on the results page (`--all`).
    pub sweeps_dir: &'a Path,
}

/// `obslearn report`: draws the figures asked for; with every figure, also the results page
/// (`README.md`) of the folder they went to.
pub fn report(request: &ReportRequest) -> Result<()> {
    use crate::report::{default_profile, figure_ids, figures_folder, profile_of};
    let profile = request.profile.or(default_profile(&request.source));
    println!(
        "drawing from {} at {}",
        request.source.describe(),
        profile.map_or("each sweep's default profile".to_owned(), |p| format!(
            "the {p} profile"
        ))
    );
    let figures: Vec<&str> = match request.figure {
        Some(figure) => vec![figure],
        None => figure_ids().collect(),
    };
    let sweep = if request.figure.is_some() {
        request.sweep
    } else {
        None
    };
    let mut missing = 0;
    let mut folders = Vec::new();
    for f in &figures {
        let drawn = profile_of(f, sweep, profile).and_then(|figure_profile| {
            let folder = match request.output_dir {
                Some(dir) => dir.to_owned(),
                None => figures_folder(&request.source, figure_profile.as_deref()),
            };
            if !folders.contains(&(folder.clone(), figure_profile.clone())) && figure_profile.is_some() {
                folders.push((folder.clone(), figure_profile.clone()));
            }
            crate::report::draw_figure(f, sweep, &request.source, &folder, figure_profile.as_deref())
        });
        match drawn {
            Ok((files, notes)) => {
                print_notes(&notes);
                println!(
                    "figure {f}: {}",
                    files
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            }
            Err(e) if request.figure.is_none() => {
                missing += 1;
                println!("figure {f}: not drawn: {e:#}");
            }
            Err(e) => return Err(e),
        }
    }
    if request.figure.is_none() {
        for (folder, figure_profile) in &folders {
            let page = crate::report::page::write(
                folder,
                &request.source,
                request.sweeps_dir,
                figure_profile.as_deref(),
            )?;
            println!("results page: {}", page.display());
        }
    }
    if missing > 0 {
        anyhow::bail!("{missing} of {} figures could not be drawn", figures.len());
    }
    Ok(())
}

/// `obslearn sweep --launcher slurm`: submits the jobs not done as an array job (or, with
/// `dry_run`, prints its script).
pub fn submit_to_slurm(
    sweep: &crate::sweep::Sweep,
    runs_dir: &Path,
    options: &crate::sweep::slurm::SlurmOptions,
    dry_run: bool,
) -> Result<()> {
    use crate::sweep::slurm::{Submission, submit};
    if !dry_run {
        crate::sweep::folder::claim_runs_folder(sweep, runs_dir)?;
    }
    match submit(sweep, runs_dir, options, dry_run)? {
        Submission::NothingToSubmit => println!("every job of {} is done; nothing to submit", sweep.name),
        Submission::Script(script) => print!("{script}"),
        Submission::Submitted { id, script } => println!(
            "submitted Slurm array job {id} ({}); `{}` follows it",
            script.display(),
            sweep.command_line("status", runs_dir)
        ),
    }
    Ok(())
}

/// `verify`'s outcome, as its exit status.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Verdict {
    /// Every check ran and holds.
    AllHold = 0,
    /// Every check ran, and some fail.
    SomeFail = 1,
    /// Something could not be checked: a sweep not run or not finished, results missing or
    /// unreadable (whatever the checks that did run found).
    NotChecked = 2,
}

/// `obslearn verify`: the paper's findings as checks, printed, and their verdict. With no
/// `profile`, the shipped paper results where every paper sweep is shipped
/// (`report::default_profile`).
pub fn verify(
    sweeps_dir: &Path,
    source: &crate::report::Source,
    results_dir: &Path,
    profile: Option<&str>,
    allow_incomplete: bool,
) -> Result<Verdict> {
    let profile = profile.or(crate::report::default_profile(source));
    println!(
        "the paper's findings against {} (sweeps in {}, {}):",
        source.describe(),
        sweeps_dir.display(),
        profile.map_or("each sweep's default profile".to_owned(), |p| format!(
            "the {p} profile"
        ))
    );
    let (checks, notes) = crate::report::verify::verify(sweeps_dir, source, profile, allow_incomplete);
    print_notes(&notes);
    let paper_checks = if profile == Some("paper") {
        Vec::new()
    } else {
        let shipped = crate::report::Source::Shipped(results_dir.to_owned());
        crate::report::verify::verify(sweeps_dir, &shipped, Some("paper"), true).0
    };
    Ok(print_checks(&checks, &paper_checks))
}

/// `obslearn compare`: your runs' final values beside the shipped ones.
pub fn compare(
    runs_dir: &Path,
    results_dir: &Path,
    sweeps_dir: &Path,
    profile: Option<&str>,
    seeds: &[u64],
) -> Result<()> {
    use crate::report::{Source, compare};
    let report = compare::compare(
        &Source::Shipped(results_dir.to_owned()),
        &Source::Runs(runs_dir.to_owned()),
        sweeps_dir,
        profile,
        seeds,
    );
    print_notes(&report.notes);
    if !print_comparison(&report) {
        anyhow::bail!("your runs do not match the shipped results (or nothing could be compared)");
    }
    Ok(())
}

/// Notes on the data a figure, check or comparison was drawn from, on stderr.
fn print_notes(notes: &[String]) {
    for note in notes {
        eprintln!("note: {note}");
    }
}

/// Prints the checks, each with what `paper_checks` say of it where they disagree, and their
/// verdict.
fn print_checks(
    checks: &[crate::report::verify::Check],
    paper_checks: &[crate::report::verify::Check],
) -> Verdict {
    use crate::report::verify::{Outcome, against_paper_scale};
    let (mut passed, mut failed, mut not_run) = (0, 0, 0);
    for c in checks {
        match &c.outcome {
            Outcome::Pass => passed += 1,
            Outcome::Fail => failed += 1,
            Outcome::NotRun(_) => not_run += 1,
        }
        let tag = match c.outcome {
            Outcome::Pass => "PASS",
            Outcome::Fail => "FAIL",
            Outcome::NotRun(_) => "NOT RUN",
        };
        println!("{tag:<8} {}", c.claim);
        match &c.outcome {
            Outcome::NotRun(why) => {
                for line in why.lines() {
                    println!("         {line}");
                }
            }
            _ => println!("         {}", c.evidence),
        }
        if let Some(note) = against_paper_scale(c, paper_checks) {
            println!("         {note}");
        }
    }
    println!("{passed} passed, {failed} failed, {not_run} sweep(s) not run");
    if not_run > 0 || passed + failed == 0 {
        println!("not every finding could be checked (exit status 2); see the NOT RUN lines");
        Verdict::NotChecked
    } else if failed > 0 {
        println!("not every finding holds (exit status 1); see the FAIL lines");
        Verdict::SomeFail
    } else {
        Verdict::AllHold
    }
}

/// Prints the report; true when nothing differs and something was compared.
fn print_comparison(report: &crate::report::compare::Report) -> bool {
    let value =
        |v: &crate::report::FinalValue| format!("{:>8.2} +- {:<6.2} (n={})", v.mean, v.std(), v.seeds);
    println!(
        "{:<9} {:<44} {:<22} {:>25} {:>25}",
        "figure", "panel", "curve", "shipped: mean +- sd", "yours: mean +- sd"
    );
    use crate::report::compare::{ALPHA, Verdict};
    let count = |v: Verdict| report.comparisons.iter().filter(|c| c.verdict == v).count();
    for c in &report.comparisons {
        let yours = c.yours.as_ref().map_or("not in your runs".to_owned(), value);
        let p = c.p_value.map(|p| format!(", p {p:.3}")).unwrap_or_default();
        let verdict = match c.verdict {
            Verdict::Identical => "  identical".to_owned(),
            Verdict::WithinNoise | Verdict::Missing => String::new(),
            Verdict::Differs => format!("  DIFFERS{p}"),
            Verdict::CannotJudge => "  too few seeds: cannot tell from seed noise".to_owned(),
        };
        println!(
            "{:<9} {:<44} {:<22} {:>25} {:>25}{verdict}",
            c.figure,
            c.panel,
            c.curve,
            value(&c.shipped),
            yours
        );
    }
    for (figure, why) in &report.skipped {
        println!(
            "figure {figure}: not compared: {}",
            why.lines().next().unwrap_or("")
        );
    }
    for check in &report.exact {
        match &check.first_difference {
            None => println!(
                "{}: the {} portable jobs on both sides are equal in every value of their tables",
                check.sweep, check.jobs
            ),
            Some(difference) => println!(
                "{}: DIFFERS: portable jobs must match value for value on any machine, and {difference}",
                check.sweep
            ),
        }
    }
    let compared = report.comparisons.len() - count(Verdict::Missing);
    let tested = report.comparisons.iter().filter(|c| c.p_value.is_some()).count();
    println!(
        "{compared} curves compared: {} identical, {} within seed noise, {} differ, {} cannot be judged (too few seeds). Seed noise: Welch's t-test, Holm-corrected over the {tested} curves tested at {ALPHA}; where neither side has any spread, more than 1% apart differs.",
        count(Verdict::Identical),
        count(Verdict::WithinNoise),
        count(Verdict::Differs),
        count(Verdict::CannotJudge),
    );
    let exact_differences = report
        .exact
        .iter()
        .filter(|c| c.first_difference.is_some())
        .count();
    compared > 0 && count(Verdict::Differs) == 0 && exact_differences == 0
}

/// The first line of `plot` and `table`: what they read.
fn print_analysed(grouped: &crate::report::by_axis::Grouped) {
    println!(
        "{} from {} at {}",
        grouped.sweep,
        grouped.source.describe(),
        grouped
            .profile
            .as_deref()
            .map_or("no profile".to_owned(), |p| format!("the {p} profile"))
    );
    print_notes(&grouped.notes);
}

/// `obslearn plot`: a sweep's curves grouped by its axes, drawn to SVG, PNG and CSV.
pub fn plot(analysis: &crate::report::by_axis::Analysis, output_dir: Option<&Path>) -> Result<()> {
    let grouped = analysis.group()?;
    print_analysed(&grouped);
    let folder = output_dir
        .map(Path::to_owned)
        .unwrap_or_else(|| crate::report::by_axis::Analysis::default_folder(&grouped));
    let files = analysis.draw(&grouped, &folder)?;
    for file in files {
        println!("{}", file.display());
    }
    Ok(())
}

/// `obslearn table`: each curve's final value and the differences between them, printed (and
/// written as CSV to `csv`).
pub fn table(analysis: &crate::report::by_axis::Analysis, csv: Option<&Path>) -> Result<()> {
    use crate::report::by_axis::{differences, table_csv};
    let grouped = analysis.group()?;
    print_analysed(&grouped);
    let diffs = differences(&grouped.table);
    println!(
        "{} at the end of training: per job the mean over the last 10% of its training, then the mean over jobs with a 95% bootstrap interval",
        analysis.metric.label()
    );
    let interval = |mean: f64, low: f64, high: f64| format!("{mean:.3} [{low:.3}, {high:.3}]");
    let mut panels: Vec<&str> = grouped.table.0.iter().map(|r| r.panel.as_str()).collect();
    panels.dedup();
    for panel in panels {
        println!("\n{panel}");
        let rows: Vec<_> = grouped.table.0.iter().filter(|r| r.panel == panel).collect();
        let width = rows
            .iter()
            .map(|r| r.curve.len())
            .chain([analysis.by.len()])
            .max()
            .unwrap_or(0);
        println!("  {:width$}  final (n jobs)", analysis.by);
        for r in rows {
            let v = &r.value;
            let value = if v.seeds < 2 {
                format!("{:.3}", v.mean)
            } else {
                interval(v.mean, v.ci_low, v.ci_high)
            };
            println!("  {:width$}  {value} (n={})", r.curve, v.seeds);
        }
        let panel_diffs: Vec<_> = diffs.iter().filter(|d| d.panel == panel).collect();
        if panel_diffs.is_empty() {
            continue;
        }
        let names: Vec<String> = panel_diffs
            .iter()
            .map(|d| format!("{} - {}", d.curve, d.versus))
            .collect();
        let width = names.iter().map(String::len).max().unwrap_or(0);
        println!("  difference");
        for (d, name) in panel_diffs.iter().zip(&names) {
            // `differences` gives no interval where a side has one job.
            if d.ci_low.is_nan() {
                println!("  {name:width$}  {:.3} (one job a side: no interval)", d.mean);
                continue;
            }
            let verdict = if d.ci_low > 0.0 || d.ci_high < 0.0 {
                "  (the interval excludes 0)"
            } else {
                ""
            };
            println!(
                "  {name:width$}  {}{verdict}",
                interval(d.mean, d.ci_low, d.ci_high)
            );
        }
    }
    if let Some(path) = csv {
        let text = table_csv(&grouped.table, &diffs)?;
        crate::atomic::replace_file(path, |file| Ok(std::io::Write::write_all(file, text.as_bytes())?))?;
        println!("\n{}", path.display());
    }
    Ok(())
}
