//! `obslearn collect`: every finished stage of every job of a sweep, in one table per kind.

use std::path::{Path, PathBuf};

use anyhow::Result;
use polars::prelude::DataFrame;

use super::job::{EPISODES_FILE, EVALUATIONS_FILE, JobState, job_dir, job_state, stage_dir};
use super::spec::Sweep;
use crate::results::{concat, read_parquet, write_parquet};

pub struct Collected {
    pub episodes: DataFrame,
    pub evaluations: DataFrame,
    pub episodes_path: PathBuf,
    pub evaluations_path: PathBuf,
    /// Jobs not (or not fully) done, with their state.
    pub incomplete: Vec<(usize, JobState)>,
}

/// Where the collected tables of `sweep` (under its profile) live.
pub fn table_paths(runs_dir: &Path, sweep_name: &str, profile: Option<&str>) -> (PathBuf, PathBuf) {
    let dir = runs_dir.join(sweep_name);
    let p = profile.unwrap_or("default");
    (
        dir.join(format!("{p}.episodes.parquet")),
        dir.join(format!("{p}.evaluations.parquet")),
    )
}

pub fn collect(sweep: &Sweep, runs_dir: &Path) -> Result<Collected> {
    let (mut episodes, mut evaluations, mut incomplete) = (Vec::new(), Vec::new(), Vec::new());
    for job in &sweep.jobs {
        let dir = job_dir(runs_dir, sweep, job);
        let state = job_state(&dir, job);
        let stages_done = match &state {
            JobState::Done => job.config.curriculum.len(),
            JobState::Partial { done, .. } => *done,
            _ => 0,
        };
        if state != JobState::Done {
            incomplete.push((job.index, state));
        }
        for k in 0..stages_done {
            episodes.push(read_parquet(&stage_dir(&dir, k).join(EPISODES_FILE))?);
            evaluations.push(read_parquet(&stage_dir(&dir, k).join(EVALUATIONS_FILE))?);
        }
    }
    let (episodes_path, evaluations_path) = table_paths(runs_dir, &sweep.name, sweep.profile.as_deref());
    let mut episodes = concat(episodes)?;
    let mut evaluations = concat(evaluations)?;
    std::fs::create_dir_all(runs_dir.join(&sweep.name))?;
    write_parquet(&mut episodes, &episodes_path)?;
    write_parquet(&mut evaluations, &evaluations_path)?;
    Ok(Collected {
        episodes,
        evaluations,
        episodes_path,
        evaluations_path,
        incomplete,
    })
}
