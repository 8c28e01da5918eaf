//! The results store: per-job parquet tables written atomically, and the collected sweep table.

use std::fs::{self, File};
use std::path::Path;

use anyhow::{Context, Result, anyhow};
use polars::prelude::*;

/// One finished training episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeRow {
    pub stage: u32,
    pub level: String,
    pub global_step: u64,
    /// Steps into this stage when the episode ended.
    pub stage_step: u64,
    pub episode: u64,
    pub steps_to_goal: u32,
    pub success: bool,
    pub teacher_masked: bool,
}

/// One periodic evaluation: `episodes` fresh episodes under the current policy.
#[derive(Clone, Debug, PartialEq)]
pub struct EvaluationRow {
    pub stage: u32,
    pub level: String,
    pub global_step: u64,
    /// Whether the teacher's plane was shown (false: masked for every episode).
    pub teacher_shown: bool,
    pub episodes: u32,
    pub mean_steps: f64,
    pub success_rate: f64,
}

/// Columns every job table starts with: the job id and its sweep labels (axes and seed).
fn key_columns(job_id: &str, labels: &[(String, String)], height: usize) -> Vec<Column> {
    let mut columns = vec![Column::new("job_id".into(), vec![job_id.to_owned(); height])];
    for (axis, value) in labels {
        columns.push(Column::new(axis.as_str().into(), vec![value.clone(); height]));
    }
    columns
}

/// `frame` with its key columns (job id and the labels named `old_labels`) replaced by
/// `job_id` and `labels`: a finished job's table adopted by another sweep with the same config.
pub fn relabel(
    frame: &DataFrame,
    old_labels: &[String],
    job_id: &str,
    labels: &[(String, String)],
) -> Result<DataFrame> {
    let mut columns = key_columns(job_id, labels, frame.height());
    columns.extend(
        frame
            .columns()
            .iter()
            .filter(|c| c.name() != "job_id" && !old_labels.iter().any(|l| l == c.name().as_str()))
            .cloned(),
    );
    Ok(DataFrame::new(frame.height(), columns)?)
}

/// One column of `rows`, `value` of each.
fn column<R, T>(name: &str, rows: &[R], value: impl Fn(&R) -> T) -> Column
where
    Series: NamedFrom<Vec<T>, [T]>,
{
    Column::new(name.into(), rows.iter().map(value).collect::<Vec<T>>())
}

pub fn episodes_frame(job_id: &str, labels: &[(String, String)], rows: &[EpisodeRow]) -> Result<DataFrame> {
    let mut columns = key_columns(job_id, labels, rows.len());
    columns.extend([
        column("stage", rows, |r| r.stage),
        column("level", rows, |r| r.level.clone()),
        column("global_step", rows, |r| r.global_step),
        column("stage_step", rows, |r| r.stage_step),
        column("episode", rows, |r| r.episode),
        column("steps_to_goal", rows, |r| r.steps_to_goal),
        column("success", rows, |r| r.success),
        column("return", rows, |r| if r.success { 1.0 } else { 0.0 }),
        column("teacher_masked", rows, |r| r.teacher_masked),
    ]);
    Ok(DataFrame::new(rows.len(), columns)?)
}

pub fn evaluations_frame(
    job_id: &str,
    labels: &[(String, String)],
    rows: &[EvaluationRow],
) -> Result<DataFrame> {
    let mut columns = key_columns(job_id, labels, rows.len());
    columns.extend([
        column("stage", rows, |r| r.stage),
        column("level", rows, |r| r.level.clone()),
        column("global_step", rows, |r| r.global_step),
        column("teacher_shown", rows, |r| r.teacher_shown),
        column("episodes", rows, |r| r.episodes),
        column("mean_steps", rows, |r| r.mean_steps),
        column("success_rate", rows, |r| r.success_rate),
    ]);
    Ok(DataFrame::new(rows.len(), columns)?)
}

/// Writes `frame` to `path` through a temporary file and a rename, so a reader never sees a
/// partly written table under the final name.
pub fn write_parquet(frame: &mut DataFrame, path: &Path) -> Result<()> {
    let tmp = path.with_extension("parquet.tmp");
    {
        let file = File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        ParquetWriter::new(file)
            .finish(frame)
            .map_err(|e| anyhow!("writing {}: {e}", tmp.display()))?;
    }
    File::open(&tmp)?.sync_all()?;
    fs::rename(&tmp, path).with_context(|| format!("renaming {} into place", tmp.display()))?;
    Ok(())
}

pub fn read_parquet(path: &Path) -> Result<DataFrame> {
    let file = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    ParquetReader::new(file)
        .finish()
        .map_err(|e| anyhow!("{}: not a readable parquet table: {e}", path.display()))
}

/// Stacks tables with the same columns.
pub fn concat(frames: Vec<DataFrame>) -> Result<DataFrame> {
    let mut iter = frames.into_iter();
    let Some(mut out) = iter.next() else {
        return Ok(DataFrame::empty());
    };
    for f in iter {
        out.vstack_mut(&f)?;
    }
    out.rechunk_mut();
    Ok(out)
}
