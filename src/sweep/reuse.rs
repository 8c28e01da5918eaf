//! Work already done elsewhere in the runs folder, copied instead of trained again. Training is
//! deterministic given the config, and a stage depends only on the config and the stages
//! before it, so a copy is what running the job here would write:
//! - a *twin*: a finished job with the same config (so the same id) in another sweep;
//! - a *prefix*: the finished first stages of a job whose config differs only in the stages
//!   after them (e.g. `transfer_rooms9` and `teacher_masking` start with `local_view`'s four
//!   levels, `curriculum` with `global_view`'s level 1). The job then trains from the first
//!   stage it does not share.
//!
//! Every copied file is checked against the SHA-256 its folder recorded when it was written;
//! the tables are relabelled with this sweep's labels.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use super::job::{
    EPISODES_FILE, EVALUATIONS_FILE, JobState, ProgressFile, StageFiles, config_matches, files_under,
    job_dir, job_state, lock, read_progress, sha256_file, stage_dir, stored_config, stored_labels,
    verified_stages, write_atomic,
};
use super::spec::{Job, Sweep};
use crate::results::{read_parquet, relabel, write_parquet};

/// The record of a copied prefix, in the job folder: where from, and how many stages.
pub const COPIED_STAGES_FILE: &str = "copied-stages.json";

#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct CopiedStages {
    pub from: PathBuf,
    pub stages: usize,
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
    let recorded = verified_stages(&twin, &mut |_| {})?.stages;
    let progress = ProgressFile {
        stages: copy_stages(&twin, &dir, job, &recorded)?,
    };
    write_atomic(&dir.join("progress.json"), &serde_json::to_vec_pretty(&progress)?)?;
    let mut manifest: Value = serde_json::from_str(&fs::read_to_string(twin.join("manifest.json"))?)?;
    manifest["copied_from"] = json!(twin.display().to_string());
    write_atomic(&dir.join("manifest.json"), &serde_json::to_vec_pretty(&manifest)?)?;
    write_atomic(&dir.join("DONE"), b"done\n")?;
    Ok(Some(twin))
}

/// The job folder under `runs_dir` (any sweep's but `own`) with the most finished first stages
/// in common with `job`: the same config but for the curriculum, and the same first stages.
/// Returns it with the files it recorded for those stages.
fn finished_prefix(runs_dir: &Path, job: &Job, own: &Path) -> Option<(PathBuf, Vec<StageFiles>)> {
    let split = |config: &Value| {
        let mut rest = config.clone();
        let stages = rest.as_object_mut()?.remove("curriculum")?.as_array()?.clone();
        Some((rest, stages))
    };
    let (our_rest, our_stages) = split(&serde_json::to_value(&job.config).ok()?)?;
    let mut best: Option<(PathBuf, Vec<StageFiles>)> = None;
    for dir in job_folders(runs_dir).into_iter().filter(|dir| dir != own) {
        let Some(stored) = fs::read(dir.join("config.json"))
            .ok()
            .and_then(|bytes| serde_json::from_slice::<Value>(&bytes).ok())
        else {
            continue;
        };
        let Some((rest, stages)) = split(&stored["config"]) else {
            continue;
        };
        let common = our_stages.iter().zip(&stages).take_while(|(a, b)| a == b).count();
        let best_so_far = best.as_ref().map_or(0, |(_, stages)| stages.len());
        if rest != our_rest || common <= best_so_far {
            continue;
        }
        let Ok(mut finished) = verified_stages(&dir, &mut |_| {}) else {
            continue;
        };
        finished.stages.truncate(common);
        if finished.stages.len() > best_so_far {
            best = Some((dir, finished.stages));
        }
    }
    best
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
    let copied = CopiedStages {
        from,
        stages: progress.stages.len(),
    };
    // The record first: a job killed between the two writes resumes after the copied stages
    // and still says where they came from.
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
            fs::remove_dir_all(&target_dir)?;
        }
        fs::create_dir_all(&target_dir)?;
        let names = files_under(&source)?;
        if names.len() != files.len() {
            bail!("{} changed since it was written", source.display());
        }
        let mut copies = Vec::new();
        for (name, hash) in files {
            let (file, target) = (source.join(name), target_dir.join(name));
            if sha256_file(&file)? != *hash {
                bail!("{} changed since it was written", file.display());
            }
            if let Some(parent) = target.parent() {
                fs::create_dir_all(parent)?;
            }
            if name == EPISODES_FILE || name == EVALUATIONS_FILE {
                let table = read_parquet(&file)?;
                write_parquet(&mut relabel(&table, &from_labels, &job.id, &job.labels)?, &target)?;
            } else {
                fs::copy(&file, &target).with_context(|| format!("copying into {}", target.display()))?;
            }
            copies.push((name.clone(), sha256_file(&target)?));
        }
        stages.push(copies);
    }
    Ok(stages)
}
