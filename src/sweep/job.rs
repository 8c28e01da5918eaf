//! Running one job: its stages in order, results and checkpoints in the job folder (`folder`),
//! resuming from the last good stage after an interruption: `resume/` (the stage in progress at
//! its last evaluation, A2C only), `manifest.json`, and `training/run-<start>-<pid>.rrd` (the
//! training curves of each run of the job, for the rerun viewer) are written here.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use polars::prelude::DataFrame;
use serde::{Deserialize, Serialize};
use serde_json::json;

pub use super::folder::{
    EPISODES_FILE, EVALUATIONS_FILE, JobState, RECORDING_FILE, is_running, job_dir, job_state, stage_dir,
    stored_labels,
};
use super::folder::{
    STOPPED, config_matches, files_under, lock, read_progress, sha256_file, stored_config, verified_stages,
    write_atomic,
};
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

/// A line a job run by a launcher writes on its stdout beside its progress: something the
/// launcher shows the user (a damaged stage redone, stages copied), as the job's log has it.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct JobNote {
    pub note: String,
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

/// Runs (or resumes) `job`; `report` hears progress. Finished jobs return at once, a job
/// finished in another sweep of `runs_dir` is copied from there (`reuse::adopt_twin`), and a
/// job starting afresh first copies the stages another job has finished with the same config
/// up to there (`reuse::adopt_prefix`).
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
            let mut why = Vec::new();
            let _ = verified_stages(&dir, &mut |reason| why.push(reason));
            say(format!(
                "the files of a finished stage changed since they were written ({}); redoing the job from its last intact stage",
                why.join("; ")
            ));
            // The intact stages first, so that a run killed during the redo never counts the
            // damaged ones as finished.
            let intact = verified_stages(&dir, &mut |_| {})?;
            write_atomic(&dir.join("progress.json"), &serde_json::to_vec_pretty(&intact)?)?;
            crate::files::remove_file(&dir.join("DONE"))?;
        }
    } else {
        write_atomic(
            &dir.join("config.json"),
            &serde_json::to_vec_pretty(&stored_config(sweep, job))?,
        )?;
    }
    let _ = fs::remove_file(dir.join("FAILED"));
    let _ = fs::remove_file(dir.join(STOPPED));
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
            // Nothing is lost: the record and progress are written only after a whole copy, and
            // `run_stages` clears any stage folder it is about to train.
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
        // Stopped by a signal (a preemption, a Ctrl-C at the launcher) is no failure: it
        // resumes from the point it saved.
        let note = if preempted_by().is_some() {
            STOPPED
        } else {
            "FAILED"
        };
        write_atomic(&dir.join(note), format!("{e:#}\n").as_bytes())?;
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
    // Of the stages copied from another job, those still intact (a damaged one was redone here).
    let copied = CopiedStages::of(dir).map(|c| CopiedStages {
        stages: c.stages.min(resume_from),
        ..c
    });
    let copied_stages = copied.as_ref().map_or(0, |c| c.stages);
    let resumed_at = mid_stage
        .as_ref()
        .map(|m| json!({ "stage": resume_from, "stage_step": m.resume.stage_step }));
    let total = config.total_steps();
    let mut steps_before = config.steps_before(resume_from);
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
            crate::files::remove_dir_all(&out)?;
        }
        crate::files::create_dir_all(&out)?;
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
            "numerics": config.learner.numerics,
            "threads": config.threads,
            "started_at": started_at,
            "ended_at": unix_seconds(),
            "wall_seconds_this_run": wall,
            "resumed_after_stage": resume_from.checked_sub(1),
            "resumed_at": resumed_at,
            // Stages copied from another job's folder (`sweep::reuse`) before this run trained.
            "stages_copied": copied_stages,
            "stages_copied_from": copied.as_ref().map(|c| c.from.display().to_string()),
            "stages_copied_trained_by": copied.as_ref().map(|c| c.trained_by.clone()),
            "training_steps_copied": config.steps_before(copied_stages),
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
        crate::files::remove_dir_all(&tmp)?;
    }
    save_resume(&tmp.join("state"))?;
    write_parquet(&mut episodes, &tmp.join(EPISODES_FILE))?;
    write_parquet(&mut evaluations, &tmp.join(EVALUATIONS_FILE))?;
    crate::files::write(
        &tmp.join("stage.json"),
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
        let file: MidStageFile = serde_json::from_slice(&crate::files::read(&path.join("stage.json"))?)?;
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
