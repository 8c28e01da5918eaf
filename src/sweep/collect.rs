//! `obslearn collect`: every finished stage of every job of a sweep, in one table per kind.

use std::path::{Path, PathBuf};

use anyhow::Result;
use polars::prelude::DataFrame;

use super::job::{EPISODES_FILE, EVALUATIONS_FILE, JobState, job_dir, job_state, stage_dir, stored_labels};
use super::spec::Sweep;
use crate::results::{concat, curves_frame, read_parquet, relabel, write_parquet};

pub struct Collected {
    pub episodes: DataFrame,
    /// The episodes binned per job and stage (`results::curves_frame`).
    pub curves: DataFrame,
    pub evaluations: DataFrame,
    pub paths: TablePaths,
    /// Jobs not (or not fully) done, with their state.
    pub incomplete: Vec<(usize, JobState)>,
}

/// Where the collected tables of a sweep live.
pub struct TablePaths {
    pub episodes: PathBuf,
    pub curves: PathBuf,
    pub evaluations: PathBuf,
}

impl TablePaths {
    /// `DIR/STEM.episodes.parquet` and its siblings.
    pub fn new(dir: &Path, stem: &str) -> Self {
        let path = |kind: &str| dir.join(format!("{stem}.{kind}.parquet"));
        Self {
            episodes: path("episodes"),
            curves: path("curves"),
            evaluations: path("evaluations"),
        }
    }

    /// Under `runs_dir/<sweep>/`, named by the profile, by a hash of the `--set` overrides if
    /// any (their jobs are others than the sweep file's own), and by the seeds of a piece.
    pub fn in_runs(runs_dir: &Path, sweep: &Sweep) -> Self {
        let mut stem = sweep.profile.clone().unwrap_or_else(|| "default".into());
        if !sweep.overrides.is_empty() {
            use sha2::{Digest, Sha256};
            let hash = Sha256::digest(sweep.overrides.join("\n").as_bytes());
            stem.push_str("-set-");
            stem.extend(hash.iter().take(4).map(|b| format!("{b:02x}")));
        }
        for seed in &sweep.piece_seeds {
            stem.push_str(&format!("-seed{seed}"));
        }
        Self::new(&runs_dir.join(&sweep.name), &stem)
    }
}

/// `gather`, then the tables written under the runs folder (`Collected::paths`).
pub fn collect(sweep: &Sweep, runs_dir: &Path) -> Result<Collected> {
    let mut c = gather(sweep, runs_dir)?;
    crate::files::create_dir_all(&runs_dir.join(&sweep.name))?;
    write_parquet(&mut c.episodes, &c.paths.episodes)?;
    write_parquet(&mut c.curves, &c.paths.curves)?;
    write_parquet(&mut c.evaluations, &c.paths.evaluations)?;
    Ok(c)
}

/// Every finished stage of the sweep's jobs, read into tables, writing nothing (so reports
/// can read a runs folder they may not write).
pub fn gather(sweep: &Sweep, runs_dir: &Path) -> Result<Collected> {
    let (mut episodes, mut curves, mut evaluations) = (Vec::new(), Vec::new(), Vec::new());
    let mut incomplete = Vec::new();
    for job in &sweep.jobs {
        let dir = job_dir(runs_dir, sweep, job);
        let state = job_state(&dir, job);
        let stages_done = match &state {
            JobState::Done => job.config.curriculum.len(),
            JobState::Partial { done, .. } => *done,
            JobState::Damaged { good, .. } => *good,
            _ => 0,
        };
        if state != JobState::Done {
            incomplete.push((job.index, state));
        }
        if stages_done == 0 {
            continue;
        }
        // A job run before an axis was added to the sweep file carries the labels it had then
        // (an unreadable config.json is damage that job_state reports; its tables are read as
        // they are).
        let stored = stored_labels(&dir).unwrap_or_else(|_| job.labels.clone());
        let read = |path: &Path| -> Result<DataFrame> {
            let table = read_parquet(path)?;
            if stored == job.labels {
                return Ok(table);
            }
            let old: Vec<String> = stored.iter().map(|(axis, _)| axis.clone()).collect();
            relabel(&table, &old, &job.id, &job.labels)
        };
        for (k, stage) in job.config.curriculum.iter().enumerate().take(stages_done) {
            let stage_episodes = read(&stage_dir(&dir, k).join(EPISODES_FILE))?;
            if stage.learn && stage_episodes.height() > 0 {
                curves.push(curves_frame(&stage_episodes, stage.steps)?);
            }
            episodes.push(stage_episodes);
            evaluations.push(read(&stage_dir(&dir, k).join(EVALUATIONS_FILE))?);
        }
    }
    Ok(Collected {
        episodes: concat(episodes)?,
        curves: concat(curves)?,
        evaluations: concat(evaluations)?,
        paths: TablePaths::in_runs(runs_dir, sweep),
        incomplete,
    })
}
