//! Running one job: its stages in order, results and checkpoints in the job folder, resuming
//! from the last good stage after an interruption.
//!
//! Folder `runs/<sweep>/<job-id>/`: `config.json` (resolved config), `stage-K/` (episodes and
//! evaluations as parquet, checkpoint, recording), `progress.json` (finished stages with the
//! SHA-256 of each of their files), `resume/` (the stage in progress at its last evaluation,
//! A2C only), `manifest.json`, `training/run-<start>-<pid>.rrd` (the training curves of each run of
//! the job, for the rerun viewer), and `DONE`, written last.

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use polars::prelude::DataFrame;
use serde::{Deserialize, Serialize};
use serde_json::json;
use sha2::{Digest, Sha256};

use super::reuse::{self, CopiedStages};
use super::spec::{Job, Sweep};
use crate::learner::resume::{self, StageResume};
use crate::learner::stage_runner::{
    EvaluationPlan, EvaluationRow, RecentEpisodes, ResumePoint, StageEnd, StagePlan, StageRows, StageStart,
    StageWatcher, run_stage,
};
use crate::learner::{Agent, Progress, StageSpec, backend, checkpoint};
use crate::recording::{TrainingCurves, TrainingPoint};
use crate::results::{episodes_frame, evaluations_frame, read_parquet, write_parquet};
use crate::world::{BatchEnv, Rng};

pub const EPISODES_FILE: &str = "episodes.parquet";
pub const EVALUATIONS_FILE: &str = "evaluations.parquet";
pub const RECORDING_FILE: &str = "recording.rrd";

pub fn job_dir(runs_dir: &Path, sweep: &Sweep, job: &Job) -> PathBuf {
    runs_dir.join(&sweep.name).join(&job.id)
}

pub fn stage_dir(dir: &Path, stage: usize) -> PathBuf {
    dir.join(format!("stage-{stage}"))
}

/// A finished stage's files (relative to its folder) with their SHA-256.
pub(super) type StageFiles = Vec<(String, String)>;

#[derive(Serialize, Deserialize, Default, Debug)]
pub(super) struct ProgressFile {
    /// Finished stages in order, each with its files and their SHA-256.
    pub(super) stages: Vec<StageFiles>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum JobState {
    Pending,
    /// `done` of `stages` finished.
    Partial {
        done: usize,
        stages: usize,
    },
    Done,
    /// Marked done, but a finished stage's files no longer match the SHA-256 recorded when they
    /// were written (truncated, altered, missing): the stages before `good` are intact, and the
    /// next run redoes the job from there.
    Damaged {
        good: usize,
        stages: usize,
    },
    Failed(String),
    /// The folder holds a job with another config under this id (never mixed).
    Mismatch,
}

impl std::fmt::Display for JobState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            JobState::Pending => write!(f, "pending"),
            JobState::Partial { done, stages } => write!(f, "partial ({done}/{stages} stages)"),
            JobState::Done => write!(f, "done"),
            JobState::Damaged { good, stages } => write!(
                f,
                "damaged (finished, but a file changed since it was written; {good}/{stages} stages intact, the next run redoes the rest)"
            ),
            JobState::Failed(why) => write!(f, "failed: {}", why.lines().next().unwrap_or("")),
            JobState::Mismatch => write!(f, "config mismatch"),
        }
    }
}

impl JobState {
    /// One word for counts: pending, partial, done, failed, mismatch.
    pub fn kind(&self) -> &'static str {
        match self {
            JobState::Pending => "pending",
            JobState::Partial { .. } => "partial",
            JobState::Done => "done",
            JobState::Damaged { .. } => "damaged",
            JobState::Failed(_) => "failed",
            JobState::Mismatch => "mismatch",
        }
    }
}

/// Whether a process holds the job folder's lock right now (the job is being run).
pub fn is_running(dir: &Path) -> bool {
    match File::options().write(true).open(dir.join("lock")) {
        Ok(file) => file.try_lock().is_err(),
        Err(_) => false,
    }
}

pub(super) fn stored_config(sweep: &Sweep, job: &Job) -> serde_json::Value {
    json!({ "sweep": sweep.name, "profile": sweep.profile, "index": job.index, "id": job.id, "labels": job.labels, "config": job.config })
}

/// The labels a job folder's tables carry: those of the sweep that ran it, as its
/// `config.json` stores them. Another sweep with the same config, or the same sweep file with
/// an axis added since, labels the job otherwise (`results::relabel`).
pub fn stored_labels(dir: &Path) -> Result<Vec<(String, String)>> {
    let path = dir.join("config.json");
    let stored: serde_json::Value = serde_json::from_str(
        &fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?,
    )
    .with_context(|| format!("{} is corrupted", path.display()))?;
    serde_json::from_value(stored["labels"].clone()).with_context(|| format!("{}: no labels", path.display()))
}

pub(super) fn config_matches(dir: &Path, job: &Job) -> Result<bool> {
    let text = fs::read_to_string(dir.join("config.json"))?;
    let stored: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}/config.json is corrupted", dir.display()))?;
    Ok(stored["config"] == serde_json::to_value(&job.config)?)
}

pub fn job_state(dir: &Path, job: &Job) -> JobState {
    if !dir.join("config.json").exists() {
        return JobState::Pending;
    }
    // An unreadable config.json is damage, not another config: the id is the config's hash.
    let config_intact = match config_matches(dir, job) {
        Ok(true) => true,
        Ok(false) => return JobState::Mismatch,
        Err(_) => false,
    };
    if dir.join("DONE").exists() {
        // Every stage's files against the hashes recorded when they were written: a finished
        // job is used only as it was written.
        let stages = job.config.curriculum.len();
        let good = verified_stages(dir, &mut |_| {}).map_or(0, |p| p.stages.len());
        return if good == stages && config_intact {
            JobState::Done
        } else {
            JobState::Damaged { good, stages }
        };
    }
    if let Ok(why) = fs::read_to_string(dir.join("FAILED")) {
        return JobState::Failed(why);
    }
    let done = verified_stages(dir, &mut |_| {}).map_or(0, |p| p.stages.len());
    if done == 0 {
        JobState::Pending
    } else {
        JobState::Partial {
            done,
            stages: job.config.curriculum.len(),
        }
    }
}

pub(super) fn read_progress(dir: &Path) -> Result<ProgressFile> {
    let path = dir.join("progress.json");
    if !path.exists() {
        return Ok(ProgressFile::default());
    }
    serde_json::from_str(&fs::read_to_string(&path)?)
        .with_context(|| format!("{} is corrupted", path.display()))
}

pub(super) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    crate::atomic::replace_file(path, |file| Ok(std::io::Write::write_all(file, bytes)?))
}

pub(super) fn sha256_file(path: &Path) -> Result<String> {
    let bytes = fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// Every file under `dir`, relative, sorted.
pub(super) fn files_under(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            out.extend(
                files_under(&path)?
                    .into_iter()
                    .map(|p| Path::new(path.file_name().expect("name")).join(p)),
            );
        } else {
            out.push(PathBuf::from(path.file_name().expect("name")));
        }
    }
    out.sort();
    Ok(out)
}

/// Stages whose files are all intact, from the first; a damaged stage and those after it are
/// removed so the job goes back to its last good state.
pub(super) fn verified_stages(dir: &Path, say: &mut dyn FnMut(String)) -> Result<ProgressFile> {
    let mut progress = read_progress(dir).unwrap_or_else(|e| {
        say(format!("{e:#}; starting the job over"));
        ProgressFile::default()
    });
    let good = progress
        .stages
        .iter()
        .enumerate()
        .position(|(k, files)| {
            let bad = files
                .iter()
                .find(|(name, hash)| sha256_file(&stage_dir(dir, k).join(name)).ok().as_ref() != Some(hash));
            if let Some((name, _)) = bad {
                say(format!(
                    "stage {k}: {name} is missing or corrupted; redoing from stage {k}"
                ));
            }
            bad.is_some()
        })
        .unwrap_or(progress.stages.len());
    progress.stages.truncate(good);
    Ok(progress)
}

/// Takes the job folder's lock, waiting a little for a process that is just dying.
pub(super) fn lock(dir: &Path) -> Result<File> {
    let file = File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(dir.join("lock"))?;
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        match file.try_lock() {
            Ok(()) => return Ok(file),
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(100)),
            Err(_) => bail!("{} is being run by another process", dir.display()),
        }
    }
}

/// What a running job reports, a few times a second.
#[derive(Serialize, Deserialize, Clone, Debug, Default)]
pub struct JobProgress {
    pub stage: usize,
    pub stages: usize,
    /// Training steps done over the whole job, and in all.
    pub step: u64,
    pub total: u64,
    pub steps_per_second: f64,
    /// Mean steps to goal of the last 100 episodes since the stage started or resumed; 0
    /// before the first.
    pub recent_steps: f64,
}

impl JobProgress {
    /// The progress bar's message.
    pub fn message(&self) -> String {
        let recent = if self.recent_steps > 0.0 {
            format!("recent {:.1} steps to goal", self.recent_steps)
        } else {
            "no episode ended yet since the stage (re)started".to_owned()
        };
        format!(
            "stage {}/{} {:.0} steps/s, {recent}",
            self.stage + 1,
            self.stages,
            self.steps_per_second,
        )
    }
}

/// Seconds since the Unix epoch, for a manifest's start and end.
fn unix_seconds() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// Runs (or resumes) `job`; `report` hears progress. Finished jobs return at once, and a job
/// finished in another sweep of `runs_dir` is copied from there (`adopt_twin`).
pub fn run_job(
    sweep: &Sweep,
    job: &Job,
    runs_dir: &Path,
    report: &mut dyn FnMut(&JobProgress),
    say: &mut dyn FnMut(String),
) -> Result<()> {
    if let Some(twin) = reuse::adopt_twin(runs_dir, sweep, job)? {
        say(format!("copied the same job, finished in {}", twin.display()));
        return Ok(());
    }
    let dir = job_dir(runs_dir, sweep, job);
    fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let _lock = lock(&dir)?;
    if dir.join("config.json").exists() {
        match config_matches(&dir, job) {
            Ok(true) => {}
            Ok(false) => bail!(
                "{} holds a job with a different config under id {}; move it away to rerun",
                dir.display(),
                job.id
            ),
            Err(e) => {
                say(format!(
                    "{e:#}; writing it again (the folder's id is this config's hash)"
                ));
                write_atomic(
                    &dir.join("config.json"),
                    &serde_json::to_vec_pretty(&stored_config(sweep, job))?,
                )?;
            }
        }
        if dir.join("DONE").exists() {
            if job_state(&dir, job) == JobState::Done {
                return Ok(());
            }
            say("the files of a finished stage changed since they were written; redoing the job from its last intact stage".into());
            // The intact stages first, so that a run killed during the redo never counts the
            // damaged ones as finished.
            let intact = verified_stages(&dir, &mut |_| {})?;
            write_atomic(&dir.join("progress.json"), &serde_json::to_vec_pretty(&intact)?)?;
            fs::remove_file(dir.join("DONE"))?;
        }
    } else {
        write_atomic(
            &dir.join("config.json"),
            &serde_json::to_vec_pretty(&stored_config(sweep, job))?,
        )?;
    }
    let _ = fs::remove_file(dir.join("FAILED"));
    if read_progress(&dir).is_ok_and(|p| p.stages.is_empty()) && !dir.join(MID_STAGE).exists() {
        let _ = fs::remove_file(dir.join(reuse::COPIED_STAGES_FILE));
        match reuse::adopt_prefix(runs_dir, job, &dir) {
            Ok(Some(copied)) => say(format!(
                "copied its first {} stage(s) from {} (the same config up to there); training from stage {}",
                copied.stages,
                copied.from.display(),
                copied.stages
            )),
            Ok(None) => {}
            Err(e) => say(format!(
                "could not copy finished stages from another job (training them here): {e:#}"
            )),
        }
    }
    remember_panic_places();
    // A panic is a failure of this job like any other: caught here, it writes FAILED also when
    // `run-job` runs alone (a Slurm task), where no launcher watches the process.
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run_stages(&dir, (sweep, job), report, say)
    }))
    .unwrap_or_else(|panic| {
        let message = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".into());
        let place = PANICKED_AT.lock().map(|at| at.clone()).unwrap_or_default();
        Err(anyhow!(
            "panicked at {}: {message}",
            place.as_deref().unwrap_or("an unknown place")
        ))
    });
    if let Err(e) = &result {
        write_atomic(&dir.join("FAILED"), format!("{e:#}\n").as_bytes())?;
    }
    result
}

/// Where the last panic happened (`file:line`), for the FAILED note: a caught panic's payload
/// holds only its message.
static PANICKED_AT: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);

fn remember_panic_places() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if let (Some(place), Ok(mut at)) = (info.location(), PANICKED_AT.lock()) {
                *at = Some(format!("{}:{}", place.file(), place.line()));
            }
            previous(info);
        }));
    });
}

/// Set by SIGTERM or SIGUSR1 (what Slurm sends before a time limit or a preemption, e.g.
/// `#SBATCH --signal=B:USR1@120`): the running stage writes its resume point at its next update
/// and the job stops, so that a requeued or resubmitted run continues mid-stage.
static PREEMPTED: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(0);

extern "C" fn on_preemption(signal: libc::c_int) {
    // Only an atomic swap and _exit: what is safe inside a signal handler. A second signal
    // ends the job at once, as without the handler.
    if PREEMPTED.swap(signal, std::sync::atomic::Ordering::SeqCst) != 0 {
        // SAFETY: _exit is async-signal-safe.
        unsafe { libc::_exit(128 + signal) };
    }
}

/// Makes SIGTERM and SIGUSR1 stop the job at its next update with a resume point saved (or,
/// outside training, after the stage in progress); a second signal ends it at once.
pub fn stop_at_signals() {
    #[cfg(unix)]
    for signal in [libc::SIGTERM, libc::SIGUSR1] {
        // SAFETY: the handler only stores into an atomic.
        unsafe {
            libc::signal(signal, on_preemption as *const () as libc::sighandler_t);
        }
    }
}

fn preempted_by() -> Option<i32> {
    match PREEMPTED.load(std::sync::atomic::Ordering::SeqCst) {
        0 => None,
        signal => Some(signal),
    }
}

/// The environment variable that names a running rerun viewer to stream every job's training
/// curves to (`--connect` sets it; the jobs a launcher starts inherit it).
pub const VIEWER_VARIABLE: &str = "OBSLEARN_CONNECT";

/// Training curves of this run of the job: `training/run-<start>-<pid>.rrd` in its folder,
/// under the sweep's recording id, a point every 1/500 of its steps, and streamed to the viewer
/// `VIEWER_VARIABLE` names if one listens there. They are for watching: a failure to write them
/// is said and never stops the job.
fn training_curves(
    dir: &Path,
    (sweep, job): (&Sweep, &Job),
    started_at: u64,
    say: &mut dyn FnMut(String),
) -> Option<TrainingCurves> {
    let labels: Vec<String> = job.labels.iter().map(|(k, v)| format!("{k}={v}")).collect();
    let recording = format!("{}/{}", sweep.name, sweep.profile.as_deref().unwrap_or("-"));
    let file = format!("run-{started_at}-{}.rrd", std::process::id());
    let created = TrainingCurves::create(
        &dir.join("training").join(file),
        &recording,
        &format!("{} {}", labels.join(" "), job.id),
        job.config.total_steps() / 500,
    );
    let mut curves = match created {
        Ok(curves) => curves,
        Err(e) => {
            say(format!("no training curves: {e:#}"));
            return None;
        }
    };
    if let Ok(url) = std::env::var(VIEWER_VARIABLE)
        && let Err(e) = curves.connect(&url)
    {
        say(format!("training curves: {e:#}"));
    }
    Some(curves)
}

fn run_stages(
    dir: &Path,
    (sweep, job): (&Sweep, &Job),
    report: &mut dyn FnMut(&JobProgress),
    say: &mut dyn FnMut(String),
) -> Result<()> {
    let config = &job.config;
    let started = Instant::now();
    let started_at = unix_seconds();
    let curves = training_curves(dir, (sweep, job), started_at, say);
    backend::set_threads(config.threads)?;
    let device = backend::device(config.backend)?;
    let mut progress = verified_stages(dir, say)?;
    let first_world = config.world(&config.curriculum[0]);
    let obs_shape = BatchEnv::new(first_world, 1, 0).obs_shape();
    let init_seed = |stage: usize| Rng::derive(config.seed, "init", stage as u64).next_u64();
    let resume_from = progress.stages.len();
    let (mut agent, mut mid_stage) = match mid_stage(dir, resume_from, job, obs_shape, &device, say) {
        Some((agent, mid)) => {
            say(format!(
                "resuming stage {resume_from} at step {}",
                mid.resume.stage_step
            ));
            (agent, Some(mid))
        }
        None if resume_from == 0 => (
            Agent::new(config.learner.clone(), obs_shape, device.clone(), init_seed(0)),
            None,
        ),
        None => {
            say(format!("resuming after stage {}", resume_from - 1));
            let agent = checkpoint::load(
                &stage_dir(dir, resume_from - 1).join("checkpoint"),
                config.learner.clone(),
                obs_shape,
                device.clone(),
            )?;
            (agent, None)
        }
    };
    let copied = CopiedStages::of(dir);
    let copied_steps: u64 = config.curriculum[..copied.as_ref().map_or(0, |c| c.stages)]
        .iter()
        .filter(|s| s.learn)
        .map(|s| s.steps)
        .sum();
    let resumed_at = mid_stage
        .as_ref()
        .map(|m| json!({ "stage": resume_from, "stage_step": m.resume.stage_step }));
    let total = config.total_steps();
    let mut steps_before: u64 = config.curriculum[..resume_from]
        .iter()
        .filter(|s| s.learn)
        .map(|s| s.steps)
        .sum();
    let steps_done_before = steps_before + mid_stage.as_ref().map_or(0, |m| m.resume.stage_step);
    // Episodes are numbered over the whole job, so a resumed job continues the count.
    let mut episode_count: u64 = 0;
    for k in 0..resume_from {
        episode_count +=
            crate::results::read_parquet(&stage_dir(dir, k).join(EPISODES_FILE))?.height() as u64;
    }
    for (k, stage) in config.curriculum.iter().enumerate().skip(resume_from) {
        let out = stage_dir(dir, k);
        if out.exists() {
            fs::remove_dir_all(&out)?;
        }
        fs::create_dir_all(&out)?;
        let world = config.world(stage);
        // Only the first stage run here can resume part-way.
        let mid = mid_stage.take();
        if stage.learn && k > 0 && !stage.carry && mid.is_none() {
            let fresh = Agent::new(
                config.learner.clone(),
                agent.obs_shape,
                device.clone(),
                init_seed(k),
            );
            agent = Agent {
                global_step: agent.global_step,
                ..fresh
            };
        }
        let plan = StagePlan {
            index: k,
            spec: StageSpec {
                world: world.clone(),
                steps: stage.steps,
                masking: stage.masking.clone(),
                seed: Rng::derive(config.seed, "stage", k as u64).next_u64(),
            },
            learn: stage.learn,
            recent_episodes: 100,
            evaluation: EvaluationPlan {
                every: config.evaluation.every,
                episodes: config.evaluation.episodes,
                seed: config.seed,
            },
        };
        // Rows written before the stage was resumed part-way, and where it stood.
        let (earlier_rows, start) = match mid {
            Some(m) => {
                let first_episode = episode_count + m.episodes.height() as u64;
                let start = StageStart {
                    resume: Some(m.resume),
                    next_evaluation: m.next_eval,
                    first_episode,
                };
                (Some((m.episodes, m.evaluations)), start)
            }
            None => (None, StageStart::beginning(&plan, episode_count)),
        };
        let mut watcher = JobWatcher {
            dir,
            job,
            curves: curves.as_ref(),
            report: &mut *report,
            say: &mut *say,
            earlier_rows,
            stage: k,
            stages: config.curriculum.len(),
            steps_before,
            total,
            last_report: Instant::now() - Duration::from_secs(1),
        };
        let rows = match run_stage(&mut agent, &plan, start, &mut watcher)? {
            StageEnd::Finished(rows) => rows,
            StageEnd::Stopped { stage_step, saved } => {
                let signal = preempted_by().unwrap_or(0);
                match saved {
                    Ok(()) => watcher.say(format!(
                        "signal {signal}: saved a resume point at step {stage_step} of stage {k}; stopping"
                    )),
                    Err(e) => watcher.say(format!("signal {signal}: no resume point ({e:#}); stopping")),
                }
                bail!("stopped by signal {signal} during stage {k}; running the job again resumes it");
            }
        };
        if stage.learn {
            steps_before += stage.steps;
        }
        let (mut episodes, mut evaluations) = watcher.frames(&rows)?;
        episode_count += episodes.height() as u64;
        write_parquet(&mut episodes, &out.join(EPISODES_FILE))?;
        write_parquet(&mut evaluations, &out.join(EVALUATIONS_FILE))?;
        checkpoint::save(&agent, &out.join("checkpoint"))?;
        if config.recorded_episodes > 0 {
            let acting = burn::module::Module::valid(&agent.model);
            let seed = Rng::derive(config.seed, "record", k as u64).next_u64();
            crate::recording::record_episodes(
                &acting,
                &device,
                &world,
                config.recorded_episodes,
                false,
                seed,
                &out.join(RECORDING_FILE),
            )?;
        }
        let files = files_under(&out)?
            .into_iter()
            .map(|f| Ok((f.to_string_lossy().into_owned(), sha256_file(&out.join(&f))?)))
            .collect::<Result<Vec<_>>>()?;
        progress.stages.push(files);
        write_atomic(&dir.join("progress.json"), &serde_json::to_vec_pretty(&progress)?)?;
        let _ = fs::remove_dir_all(dir.join(MID_STAGE));
        // A signal outside training (an evaluation-only stage, the recording) stops the job
        // once the stage is written.
        if let Some(signal) = preempted_by()
            && k + 1 < config.curriculum.len()
        {
            bail!(
                "stopped by signal {signal} after finishing stage {k}; running the job again goes on from stage {}",
                k + 1
            );
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let mut manifest = crate::provenance::describe();
    manifest.as_object_mut().expect("an object").extend(
        json!({
            "backend": config.backend,
            "threads": config.threads,
            "started_at": started_at,
            "ended_at": unix_seconds(),
            "wall_seconds_this_run": wall,
            "resumed_after_stage": resume_from.checked_sub(1),
            "resumed_at": resumed_at,
            // Stages copied from another job's folder (`sweep::reuse`) before this run trained.
            "stages_copied": copied.as_ref().map_or(0, |c| c.stages),
            "stages_copied_from": copied.as_ref().map(|c| c.from.display().to_string()),
            "training_steps_copied": copied_steps,
            "training_steps": total,
            "steps_per_second_this_run": (total - steps_done_before) as f64 / wall,
        })
        .as_object()
        .expect("an object")
        .clone(),
    );
    write_atomic(&dir.join("manifest.json"), &serde_json::to_vec_pretty(&manifest)?)?;
    if let Some(Err(e)) = curves.map(TrainingCurves::finish) {
        say(format!("training curves: {e:#}"));
    }
    write_atomic(&dir.join("DONE"), b"done\n")?;
    Ok(())
}

/// A job's side of a stage: its training curves, the launcher's progress line, resume points
/// in the job folder, and the preemption signals.
struct JobWatcher<'a> {
    dir: &'a Path,
    job: &'a Job,
    curves: Option<&'a TrainingCurves>,
    report: &'a mut dyn FnMut(&JobProgress),
    say: &'a mut dyn FnMut(String),
    /// The episodes and evaluations the stage wrote before it was resumed part-way.
    earlier_rows: Option<(DataFrame, DataFrame)>,
    stage: usize,
    stages: usize,
    /// Training steps of the job's stages before this one, and of all of them.
    steps_before: u64,
    total: u64,
    last_report: Instant,
}

impl JobWatcher<'_> {
    /// The stage's tables: the rows written before a resume, then this run's.
    fn frames(&self, rows: &StageRows) -> Result<(DataFrame, DataFrame)> {
        let (job_id, labels) = (&self.job.id, &self.job.labels);
        let mut new = (
            episodes_frame(job_id, labels, &rows.episodes)?,
            evaluations_frame(job_id, labels, &rows.evaluations)?,
        );
        if let Some((e, v)) = &self.earlier_rows {
            new = (e.vstack(&new.0)?, v.vstack(&new.1)?);
        }
        Ok(new)
    }
}

impl StageWatcher for JobWatcher<'_> {
    fn update(&mut self, p: &Progress, recent: &RecentEpisodes) {
        // The curves are for watching; a failure to log them never stops the job.
        if let Some(curves) = self.curves {
            let _ = curves.update(&TrainingPoint {
                global_step: p.global_step,
                recent_steps: recent.mean_steps(),
                recent_success: recent.success_rate(),
                steps_per_second: p.steps_per_second,
                stats: p.stats,
            });
        }
        if self.last_report.elapsed() > Duration::from_millis(250) {
            self.last_report = Instant::now();
            (self.report)(&JobProgress {
                stage: self.stage,
                stages: self.stages,
                step: self.steps_before + p.stage_step,
                total: self.total,
                steps_per_second: p.steps_per_second,
                recent_steps: recent.mean_steps(),
            });
        }
    }

    fn evaluated(&mut self, row: &EvaluationRow) {
        if let Some(curves) = self.curves {
            let _ = curves.evaluation(
                row.global_step,
                &row.level,
                row.teacher_shown,
                (row.mean_steps, row.success_rate),
            );
        }
    }

    fn save_resume_point(&mut self, point: &ResumePoint) -> Result<()> {
        let frames = self.frames(point.rows)?;
        save_mid_stage(
            self.dir,
            (point.stage, point.stage_step),
            point.next_evaluation,
            point.save,
            frames,
        )
    }

    fn stop_requested(&mut self) -> bool {
        preempted_by().is_some()
    }

    fn say(&mut self, note: String) {
        (self.say)(note)
    }
}

const MID_STAGE: &str = "resume";

/// A stage stopped part-way: the learner and actor at its last evaluation, and its rows so far.
struct MidStage {
    next_eval: u64,
    resume: StageResume,
    episodes: DataFrame,
    evaluations: DataFrame,
}

#[derive(Serialize, Deserialize)]
struct MidStageFile {
    stage: usize,
    stage_step: u64,
    next_eval: u64,
    /// SHA-256 of every other file of the resume point, by path relative to it: checked
    /// before the point is used, as a finished stage's files are.
    files: BTreeMap<String, String>,
}

/// The SHA-256 of every file under `dir` but `stage.json`.
fn resume_hashes(dir: &Path) -> Result<BTreeMap<String, String>> {
    files_under(dir)?
        .into_iter()
        .filter(|f| f != Path::new("stage.json"))
        .map(|f| Ok((f.to_string_lossy().into_owned(), sha256_file(&dir.join(&f))?)))
        .collect()
}

/// The stage and step a job's next run resumes at, if it stopped part-way through a stage.
pub fn resume_point(dir: &Path) -> Option<(usize, u64)> {
    let file: MidStageFile =
        serde_json::from_slice(&fs::read(dir.join(MID_STAGE).join("stage.json")).ok()?).ok()?;
    Some((file.stage, file.stage_step))
}

/// Writes the resume point of stage `stage` as a whole: a temporary folder, then moved into
/// place (`atomic::replace_dir`).
fn save_mid_stage(
    dir: &Path,
    (stage, stage_step): (usize, u64),
    next_eval: u64,
    save_resume: &dyn Fn(&Path) -> Result<()>,
    (mut episodes, mut evaluations): (DataFrame, DataFrame),
) -> Result<()> {
    let tmp = dir.join(format!("{MID_STAGE}.tmp"));
    if tmp.exists() {
        fs::remove_dir_all(&tmp)?;
    }
    save_resume(&tmp.join("state"))?;
    write_parquet(&mut episodes, &tmp.join(EPISODES_FILE))?;
    write_parquet(&mut evaluations, &tmp.join(EVALUATIONS_FILE))?;
    fs::write(
        tmp.join("stage.json"),
        serde_json::to_vec(&MidStageFile {
            stage,
            stage_step,
            next_eval,
            files: resume_hashes(&tmp)?,
        })?,
    )?;
    crate::atomic::replace_dir(&tmp, &dir.join(MID_STAGE))
}

/// The resume point of stage `stage`, if there is a good one; a stale or damaged one is removed
/// (the stage then restarts from its beginning, which gives the same results, only later).
fn mid_stage(
    dir: &Path,
    stage: usize,
    job: &Job,
    obs_shape: [usize; 3],
    device: &burn::prelude::Device,
    say: &mut dyn FnMut(String),
) -> Option<(Agent, MidStage)> {
    let path = dir.join(MID_STAGE);
    if !path.exists() {
        return None;
    }
    let load = || -> Result<Option<(Agent, MidStage)>> {
        let file: MidStageFile = serde_json::from_slice(&fs::read(path.join("stage.json"))?)?;
        if file.stage != stage {
            return Ok(None);
        }
        let found = resume_hashes(&path)?;
        if let Some(changed) = file.files.iter().find(|(f, hash)| found.get(*f) != Some(hash)) {
            bail!("{} changed since it was written", path.join(changed.0).display());
        }
        let (agent, resume) = resume::load(
            &path.join("state"),
            job.config.learner.clone(),
            obs_shape,
            device.clone(),
        )?;
        let mid = MidStage {
            next_eval: file.next_eval,
            resume,
            episodes: read_parquet(&path.join(EPISODES_FILE))?,
            evaluations: read_parquet(&path.join(EVALUATIONS_FILE))?,
        };
        Ok(Some((agent, mid)))
    };
    match load() {
        Ok(Some(found)) => Some(found),
        Ok(None) => {
            let _ = fs::remove_dir_all(&path);
            None
        }
        Err(e) => {
            say(format!(
                "ignoring the resume point in {} (the stage restarts): {e:#}",
                path.display()
            ));
            let _ = fs::remove_dir_all(&path);
            None
        }
    }
}

/// Marks a job that died without writing `FAILED` itself (a panic, a kill) as failed with `why`.
pub fn mark_failed(dir: &Path, why: &str) -> Result<()> {
    if !dir.join("DONE").exists() {
        write_atomic(&dir.join("FAILED"), why.as_bytes()).map_err(|e| anyhow!("{e:#}"))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_reads_as_running() {
        let dir = std::env::temp_dir().join(format!("obslearn-lock-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        assert!(!is_running(&dir), "no lock file yet");
        let held = lock(&dir).unwrap();
        assert!(is_running(&dir));
        drop(held);
        assert!(!is_running(&dir), "released");
        let _ = fs::remove_dir_all(dir);
    }
}
