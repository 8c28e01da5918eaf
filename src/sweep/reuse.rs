//! Work already done elsewhere in the runs folder, copied instead of trained again. A2C training
//! on flex is deterministic given the config (on one kind of CPU: gemm's kernels round
//! differently elsewhere), and a stage depends only on the config and the stages before it, so
//! a copy is what running the job here would write (for A3C, one valid run of it):
//! - a *twin*: a finished job with the same config (so the same id) in another sweep;
//! - a *prefix*: the finished first stages of a job whose config differs only in the stages
//!   after them (e.g. `transfer_rooms9` and `teacher_masking` start with `local_view`'s four
//!   levels, `curriculum` with `global_view`'s level 1). The job then trains from the first
//!   stage it does not share.
//!
//! Only folders whose id is their config's under this build's numerics version are used (so
//! never stages of an older arithmetic). Every copied file is checked against the SHA-256 its
//! folder recorded when it was written; the tables are relabelled with this sweep's labels.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use super::experiment::Experiment;
use super::folder::{
    EPISODES_FILE, EVALUATIONS_FILE, JobState, ProgressFile, StageFiles, config_matches, files_under,
    job_dir, job_state, lock, read_progress, sha256_file, stage_dir, stored_config, stored_labels,
    write_atomic,
};
use super::spec::{Job, Sweep, job_id};
use crate::results::{read_parquet, relabel, write_parquet};

/// The record of a copied prefix, in the job folder: where from, and how many stages.
pub const COPIED_STAGES_FILE: &str = "copied-stages.json";

#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct CopiedStages {
    pub from: PathBuf,
    pub stages: usize,
    /// The build and machine that trained them (the donor's manifest: commit, CPU, gemm
    /// kernels, ...); null where the donor had not finished, so has no manifest yet.
    pub trained_by: Value,
}

impl CopiedStages {
    /// The copy recorded in job folder `dir`, if its first stages were copied.
    pub fn of(dir: &Path) -> Option<Self> {
        serde_json::from_slice(&fs::read(dir.join(COPIED_STAGES_FILE)).ok()?).ok()
    }
}

/// Every job folder under `runs_dir` (`<sweep>/<id>`), sorted, for a stable choice.
fn job_folders(runs_dir: &Path) -> Vec<PathBuf> {
    let folders = |dir: &Path| -> Vec<PathBuf> {
        let mut found: Vec<PathBuf> = fs::read_dir(dir)
            .into_iter()
            .flatten()
            .filter_map(|e| Some(e.ok()?.path()))
            .filter(|p| p.is_dir())
            .collect();
        found.sort();
        found
    };
    folders(runs_dir)
        .iter()
        .flat_map(|sweep| folders(sweep))
        .collect()
}

/// A finished job with `job`'s config (so the same id) in another sweep's folder under `runs_dir`.
fn finished_twin(runs_dir: &Path, sweep: &Sweep, job: &Job) -> Option<PathBuf> {
    let own = job_dir(runs_dir, sweep, job);
    job_folders(runs_dir)
        .into_iter()
        .filter(|dir| *dir != own && dir.file_name() == own.file_name())
        .find(|twin| job_state(twin, job) == JobState::Done)
}

/// Copies a finished twin of `job` from another sweep (`finished_twin`) into `job`'s folder and
/// marks the job done. Returns the twin, or `None` when there is none or the job has already
/// started here.
pub fn adopt_twin(runs_dir: &Path, sweep: &Sweep, job: &Job) -> Result<Option<PathBuf>> {
    let Some(twin) = finished_twin(runs_dir, sweep, job) else {
        return Ok(None);
    };
    let dir = job_dir(runs_dir, sweep, job);
    fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let _lock = lock(&dir)?;
    // An unreadable config.json is left to `run_job`, which writes it again.
    if dir.join("config.json").exists()
        && (!config_matches(&dir, job).unwrap_or(false) || dir.join("DONE").exists())
    {
        return Ok(None);
    }
    if !read_progress(&dir).is_ok_and(|p| p.stages.is_empty()) {
        return Ok(None);
    }
    write_atomic(
        &dir.join("config.json"),
        &serde_json::to_vec_pretty(&stored_config(sweep, job))?,
    )?;
    // `finished_twin` has checked every file (`job_state`); the copy checks them once more,
    // against a donor damaged or being redone since: then nothing is marked done here, and
    // `run_job` trains the job (it clears the stage folders it trains).
    let recorded = read_progress(&twin)?.stages;
    if recorded.len() != job.config.curriculum.len() {
        return Ok(None);
    }
    let Ok(stages) = copy_stages(&twin, &dir, job, &recorded) else {
        return Ok(None);
    };
    let progress = ProgressFile { stages };
    write_atomic(&dir.join("progress.json"), &serde_json::to_vec_pretty(&progress)?)?;
    let mut manifest: Value =
        serde_json::from_str(&crate::files::read_to_string(&twin.join("manifest.json"))?)?;
    manifest["copied_from"] = json!(twin.display().to_string());
    write_atomic(&dir.join("manifest.json"), &serde_json::to_vec_pretty(&manifest)?)?;
    write_atomic(&dir.join("DONE"), b"done\n")?;
    Ok(Some(twin))
}

/// The job folder under `runs_dir` (any sweep's but `own`) with the most finished first stages
/// in common with `job`: the same config but for the curriculum, and the same first stages.
/// Returns it with the files it recorded for those stages, unchecked: `copy_stages` checks
/// each file it copies, so they are hashed once.
fn finished_prefix(runs_dir: &Path, job: &Job, own: &Path) -> Option<(PathBuf, Vec<StageFiles>)> {
    let without_stages = |config: &Experiment| Experiment {
        curriculum: Vec::new(),
        ..config.clone()
    };
    let ours = without_stages(&job.config);
    let mut best: Option<(PathBuf, Vec<StageFiles>)> = None;
    for dir in job_folders(runs_dir).into_iter().filter(|dir| dir != own) {
        let Some(theirs) = stored_experiment(&dir) else {
            continue;
        };
        let common = (job.config.curriculum.iter())
            .zip(&theirs.curriculum)
            .take_while(|(a, b)| a == b)
            .count();
        let best_so_far = best.as_ref().map_or(0, |(_, stages)| stages.len());
        if common <= best_so_far || without_stages(&theirs) != ours {
            continue;
        }
        let Ok(mut finished) = read_progress(&dir) else {
            continue;
        };
        finished.stages.truncate(common);
        if finished.stages.len() > best_so_far {
            best = Some((dir, finished.stages));
        }
    }
    best
}

/// The config a job folder holds, if the folder's name is that config's id under this build's
/// numerics version (else its stages are another arithmetic's, or the folder is not a job's).
fn stored_experiment(dir: &Path) -> Option<Experiment> {
    let stored: Value = serde_json::from_slice(&fs::read(dir.join("config.json")).ok()?).ok()?;
    let config: Experiment = serde_json::from_value(stored["config"].clone()).ok()?;
    let id = job_id(&config, crate::learner::NUMERICS_VERSION);
    (dir.file_name()? == id.as_str()).then_some(config)
}

/// Copies the longest finished prefix of `job`'s stages found under `runs_dir`
/// (`finished_prefix`) into its folder `dir`, which holds no finished stage yet, and records
/// the copy (`COPIED_STAGES_FILE`). The caller holds the folder's lock; the job's run then
/// resumes after the copied stages. Returns what was copied.
pub fn adopt_prefix(runs_dir: &Path, job: &Job, dir: &Path) -> Result<Option<CopiedStages>> {
    let Some((from, recorded)) = finished_prefix(runs_dir, job, dir) else {
        return Ok(None);
    };
    let progress = ProgressFile {
        stages: copy_stages(&from, dir, job, &recorded)?,
    };
    let trained_by = fs::read(from.join("manifest.json"))
        .ok()
        .and_then(|bytes| serde_json::from_slice(&bytes).ok())
        .unwrap_or(Value::Null);
    let copied = CopiedStages {
        from,
        stages: progress.stages.len(),
        trained_by,
    };
    // The record before the progress: a job never resumes after copied stages without a
    // record of where they came from (killed between the two, it copies them again).
    write_atomic(
        &dir.join(COPIED_STAGES_FILE),
        &serde_json::to_vec_pretty(&copied)?,
    )?;
    write_atomic(&dir.join("progress.json"), &serde_json::to_vec_pretty(&progress)?)?;
    Ok(Some(copied))
}

/// Copies stages `0..recorded.len()` of job folder `from` into `to`, the tables relabelled with
/// `job`'s id and labels, each file checked against the SHA-256 `from` recorded for it.
/// Returns the copies' entries for `to`'s `progress.json`.
fn copy_stages(from: &Path, to: &Path, job: &Job, recorded: &[StageFiles]) -> Result<Vec<StageFiles>> {
    let from_labels: Vec<String> = stored_labels(from)?.into_iter().map(|(axis, _)| axis).collect();
    let mut stages = Vec::new();
    for (k, files) in recorded.iter().enumerate() {
        let (source, target_dir) = (stage_dir(from, k), stage_dir(to, k));
        if target_dir.exists() {
            crate::files::remove_dir_all(&target_dir)?;
        }
        crate::files::create_dir_all(&target_dir)?;
        let names: Vec<String> = files_under(&source)?
            .iter()
            .map(|name| name.to_string_lossy().into_owned())
            .collect();
        if !names.iter().eq(files.iter().map(|(name, _)| name)) {
            bail!("{} changed since it was written", source.display());
        }
        let mut copies = Vec::new();
        for (name, hash) in files {
            let target = target_dir.join(name);
            if let Some(parent) = target.parent() {
                crate::files::create_dir_all(parent)?;
            }
            // The copy is what is checked, so a donor rewriting the file meanwhile is caught.
            fs::copy(source.join(name), &target)
                .with_context(|| format!("copying into {}", target.display()))?;
            if sha256_file(&target)? != *hash {
                bail!("{} changed since it was written", source.join(name).display());
            }
            if name == EPISODES_FILE || name == EVALUATIONS_FILE {
                let table = read_parquet(&target)?;
                write_parquet(&mut relabel(&table, &from_labels, &job.id, &job.labels)?, &target)?;
            }
            copies.push((name.clone(), sha256_file(&target)?));
        }
        stages.push(copies);
    }
    Ok(stages)
}
