//! The results store: per-job parquet tables (written whole, `atomic`), and the collected sweep table.

use std::fs::File;
use std::path::Path;

use anyhow::{Context, Result, anyhow};
use polars::prelude::*;

use crate::learner::stage_runner::{EpisodeRow, EvaluationRow};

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
        column("teacher_distance", rows, |r| r.behaviour.teacher_distance),
        column("teacher_in_window", rows, |r| r.behaviour.teacher_in_window),
        column("first_sight_step", rows, |r| r.behaviour.first_sight_step),
        column("left_spawn_room", rows, |r| r.behaviour.left_spawn_room),
        column("steps_after_teacher", rows, |r| r.behaviour.steps_after_teacher),
    ]);
    Ok(DataFrame::new(rows.len(), columns)?)
}

/// Bins per stage of the curves table: fine enough for every figure (40 points per curve) and
/// every check (the last 10% of a stage is its last 20 bins).
pub const CURVE_BINS: u64 = 200;

/// A column of `df` as f64 values (a missing value as NaN).
pub fn column_f64(df: &DataFrame, name: &str) -> Result<Vec<f64>> {
    let s = df
        .column(name)
        .map_err(|_| anyhow::anyhow!("the table has no column `{name}`"))?
        .as_materialized_series()
        .cast(&DataType::Float64)?;
    let ca = s.f64()?;
    Ok((0..ca.len()).map(|i| ca.get(i).unwrap_or(f64::NAN)).collect())
}

/// One condition of an evaluation (the teacher shown or masked).
#[derive(Clone, Copy, Debug)]
pub struct Evaluated {
    pub teacher_shown: bool,
    pub mean_steps: f64,
    pub success_rate: f64,
}

/// The last evaluation in one stage's evaluations table: each condition evaluated at its last
/// step.
pub fn last_evaluation(table: &DataFrame) -> Result<Vec<Evaluated>> {
    let (step, steps, success) = (
        column_f64(table, "global_step")?,
        column_f64(table, "mean_steps")?,
        column_f64(table, "success_rate")?,
    );
    let shown = table.column("teacher_shown")?.bool()?;
    let last = step.iter().copied().fold(f64::MIN, f64::max);
    (0..table.height())
        .filter(|&i| step[i] == last)
        .map(|i| {
            let shown = shown
                .get(i)
                .ok_or_else(|| anyhow!("an evaluation row without `teacher_shown`"))?;
            Ok(Evaluated {
                teacher_shown: shown,
                mean_steps: steps[i],
                success_rate: success[i],
            })
        })
        .collect()
}

/// One stage's episodes binned by stage step: bin `k` holds the episodes that ended in
/// `[k, k + 1) * steps / CURVE_BINS` (an unroll past the stage's end falls into the last bin).
/// This is what the reports and shipped results are drawn from: a few hundred rows a stage
/// instead of one row an episode. `episodes` is one stage's table of `episodes_frame`.
pub fn curves_frame(episodes: &DataFrame, stage_steps: u64) -> Result<DataFrame> {
    let n = episodes.height();
    let int = |name: &str| -> Result<Vec<u64>> {
        let s = episodes
            .column(name)?
            .as_materialized_series()
            .cast(&DataType::UInt64)?;
        let ca = s.u64()?;
        Ok((0..ca.len()).map(|i| ca.get(i).unwrap_or(0)).collect())
    };
    let (stage_step, steps_to_goal) = (int("stage_step")?, int("steps_to_goal")?);
    let success = episodes.column("success")?.bool()?;
    let success: Vec<bool> = (0..n).map(|i| success.get(i).unwrap_or(false)).collect();
    let mut sums = vec![(0u32, 0u64, 0u32); CURVE_BINS as usize];
    for i in 0..n {
        let bin = (stage_step[i] * CURVE_BINS / stage_steps.max(1)).min(CURVE_BINS - 1) as usize;
        sums[bin].0 += 1;
        sums[bin].1 += steps_to_goal[i];
        sums[bin].2 += u32::from(success[i]);
    }
    let bins: Vec<u32> = (0..CURVE_BINS as u32)
        .filter(|&b| sums[b as usize].0 > 0)
        .collect();
    // The key columns: everything before `stage` in the episodes table (job id and labels),
    // then stage and level, taken from the first row.
    let keys: Vec<Column> = episodes
        .columns()
        .iter()
        .take_while(|c| c.name() != "stage")
        .chain([episodes.column("stage")?, episodes.column("level")?])
        .map(|c| c.new_from_index(0, bins.len()))
        .collect();
    let mut columns = keys;
    columns.extend([
        Column::new("stage_steps".into(), vec![stage_steps; bins.len()]),
        column("bin", &bins, |&b| b),
        column("episodes", &bins, |&b| sums[b as usize].0),
        column("mean_steps", &bins, |&b| {
            let (count, steps, _) = sums[b as usize];
            steps as f64 / f64::from(count)
        }),
        column("success_rate", &bins, |&b| {
            let (count, _, successes) = sums[b as usize];
            f64::from(successes) / f64::from(count)
        }),
    ]);
    Ok(DataFrame::new(bins.len(), columns)?)
}

/// Writes `frame` to `path` through a temporary file and a rename, so a reader never sees a
/// partly written table under the final name.
pub fn write_parquet(frame: &mut DataFrame, path: &Path) -> Result<()> {
    crate::atomic::replace_file(path, |file| write_parquet_to(frame, file))
}

/// `frame` as parquet into `out`, as every table of the project is written.
pub fn write_parquet_to(frame: &mut DataFrame, out: impl std::io::Write) -> Result<()> {
    ParquetWriter::new(out)
        .with_compression(ParquetCompression::Zstd(None))
        .finish(frame)
        .map(|_| ())
        .map_err(|e| anyhow!("{e}"))
}

/// A parquet table from its file's bytes (`path` names it in errors).
pub fn parquet_from_bytes(bytes: Vec<u8>, path: &Path) -> Result<DataFrame> {
    ParquetReader::new(std::io::Cursor::new(bytes))
        .finish()
        .map_err(|e| anyhow!("{}: not a readable parquet table: {e}", path.display()))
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
