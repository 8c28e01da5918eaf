//! A job's folder, `runs/<sweep>/<job-id>/`: where its files are, what state they say it is in,
//! and the checks that a finished stage is used only as it was written. `config.json`
//! (resolved config), `stage-K/` (episodes and evaluations as parquet, checkpoint, recording),
//! `progress.json` (finished stages with the SHA-256 of each of their files), `lock` (held
//! while a process runs the job), `DONE` (written last). Running a job is `job`'s; copying
//! another job's stages is `reuse`'s.

use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use serde_json::json;
use sha2::{Digest, Sha256};

use super::spec::{Job, Sweep};

pub const EPISODES_FILE: &str = "episodes.parquet";
pub const EVALUATIONS_FILE: &str = "evaluations.parquet";
pub const RECORDING_FILE: &str = "recording.rrd";

pub fn job_dir(runs_dir: &Path, sweep: &Sweep, job: &Job) -> PathBuf {
    runs_dir.join(&sweep.name).join(&job.id)
}

/// The note of a job stopped by a signal, with a resume point saved (`JobState::Stopped`).
pub const STOPPED: &str = "STOPPED";

/// The file in a sweep's runs folder (`runs/<sweep>/`) that names the sweep file it belongs to.
const SWEEP_FILE_MARK: &str = "sweep-file";

/// Claims `runs_dir/<sweep>/` for `sweep`'s file, or refuses when another sweep file of the
/// same name holds it: the two would share job folders and overwrite each other's collected
/// tables. A claim whose file is gone (the checkout moved) passes to this one.
pub fn claim_runs_folder(sweep: &Sweep, runs_dir: &Path) -> Result<()> {
    let dir = runs_dir.join(&sweep.name);
    let mark = dir.join(SWEEP_FILE_MARK);
    let ours =
        fs::canonicalize(&sweep.path).with_context(|| format!("resolving {}", sweep.path.display()))?;
    let read_mark = || fs::read_to_string(&mark).ok().filter(|text| !text.is_empty());
    // A mark just created by another launcher may not hold its path yet.
    let written = read_mark().or_else(|| {
        std::thread::sleep(Duration::from_millis(100));
        read_mark()
    });
    if let Some(text) = written {
        let theirs = PathBuf::from(text.trim_end_matches('\n'));
        if theirs == ours {
            return Ok(());
        }
        if theirs.is_file() {
            bail!(
                "{} holds the jobs of {}, another sweep file named {}: their job folders and tables would mix; rename one of the two files, or give this one its own --runs-dir",
                dir.display(),
                theirs.display(),
                sweep.name
            );
        }
    }
    fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let claim = format!("{}\n", ours.display());
    if mark.exists() {
        // A stale claim (its file is gone): this file takes the folder over.
        return write_atomic(&mark, claim.as_bytes());
    }
    // Of two launchers claiming at once, one creates the mark; the other reads it, and is
    // refused if it is another file's.
    match File::create_new(&mark) {
        Ok(mut file) => std::io::Write::write_all(&mut file, claim.as_bytes())
            .with_context(|| format!("writing {}", mark.display())),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => claim_runs_folder(sweep, runs_dir),
        Err(e) => Err(e).with_context(|| format!("creating {}", mark.display())),
    }
}

/// The job folder `path` lies in, if any: the nearest folder above it that holds a job's
/// `config.json` beside its progress or stages.
pub fn job_folder_holding(path: &Path) -> Option<PathBuf> {
    let absolute = std::path::absolute(path).ok()?;
    absolute
        .ancestors()
        .skip(1)
        .find(|dir| {
            dir.join("config.json").is_file()
                && (dir.join("progress.json").is_file()
                    || dir.join("DONE").is_file()
                    || stage_dir(dir, 0).is_dir())
        })
        .map(Path::to_owned)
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
    /// Stopped by a signal at a resume point (`job::STOPPED`): the next run goes on from there.
    Stopped(String),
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
            JobState::Stopped(why) => write!(f, "stopped: {}", why.lines().next().unwrap_or("")),
            JobState::Mismatch => write!(f, "config mismatch"),
        }
    }
}

impl JobState {
    /// One word for counts: pending, partial, done, damaged, failed, stopped, mismatch.
    pub fn kind(&self) -> &'static str {
        match self {
            JobState::Pending => "pending",
            JobState::Partial { .. } => "partial",
            JobState::Done => "done",
            JobState::Damaged { .. } => "damaged",
            JobState::Failed(_) => "failed",
            JobState::Stopped(_) => "stopped",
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
    let text = crate::files::read_to_string(&dir.join("config.json"))?;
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
    if let Ok(why) = fs::read_to_string(dir.join(STOPPED)) {
        return JobState::Stopped(why);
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
