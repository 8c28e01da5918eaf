//! `compare`'s exact check: where a job of your runs and a shipped job have the same id (the
//! same config and numerics version) and trained in the portable numerics, their tables must
//! be equal value for value on any x86-64 machine, so seed noise does not come into it.

use std::collections::BTreeSet;
use std::path::Path;

use anyhow::Result;
use polars::prelude::*;

use super::{Source, load};
use crate::learner::Numerics;

/// One sweep's portable jobs present on both sides, compared value by value.
pub struct ExactCheck {
    pub sweep: String,
    /// Jobs compared.
    pub jobs: usize,
    /// The first value that differs: table, job, row and column, both values.
    pub first_difference: Option<String>,
}

/// The rows' order within a job: the columns that tell a job's rows apart.
const CURVE_KEYS: [&str; 2] = ["stage", "bin"];
const EVALUATION_KEYS: [&str; 3] = ["stage", "global_step", "teacher_shown"];

/// `sweep_file`'s portable jobs in both sources (only `seeds`, where it names any), compared;
/// `None` where no portable job is on both sides.
pub fn exact_check(
    sweep_file: &Path,
    shipped: &Source,
    yours: &Source,
    profile: Option<&str>,
    seeds: &[u64],
) -> Result<Option<ExactCheck>> {
    let (theirs, ours) = (
        load(sweep_file, shipped, profile, seeds)?,
        load(sweep_file, yours, profile, seeds)?,
    );
    let portable: BTreeSet<&str> = (theirs.sweep.jobs.iter())
        .filter(|job| job.config.learner.numerics == Numerics::Portable)
        .map(|job| job.id.as_str())
        .collect();
    let (in_theirs, in_ours) = (job_ids(&theirs.evaluations)?, job_ids(&ours.evaluations)?);
    let both: Vec<&str> = (portable.iter().copied())
        .filter(|id| in_theirs.contains(*id) && in_ours.contains(*id))
        .collect();
    if both.is_empty() {
        return Ok(None);
    }
    let mut first_difference = None;
    'jobs: for id in &both {
        for (table, keys, a, b) in [
            ("curves", &CURVE_KEYS[..], &theirs.curves, &ours.curves),
            (
                "evaluations",
                &EVALUATION_KEYS[..],
                &theirs.evaluations,
                &ours.evaluations,
            ),
        ] {
            if let Some(difference) = first_difference_of(&rows_of(a, id, keys)?, &rows_of(b, id, keys)?)? {
                first_difference = Some(format!("{table} of job {id}: {difference}"));
                break 'jobs;
            }
        }
    }
    Ok(Some(ExactCheck {
        sweep: theirs.sweep.name.clone(),
        jobs: both.len(),
        first_difference,
    }))
}

fn job_ids(table: &DataFrame) -> Result<BTreeSet<String>> {
    let ids = table.column("job_id")?.str()?;
    Ok(ids.iter().flatten().map(str::to_owned).collect())
}

/// Job `id`'s rows of `table`, in the order of `keys`.
fn rows_of(table: &DataFrame, id: &str, keys: &[&str]) -> Result<DataFrame> {
    let mine = table.column("job_id")?.str()?.equal(id);
    let rows = table.filter(&mine)?;
    Ok(rows.sort(keys.to_vec(), SortMultipleOptions::default())?)
}

/// Where `a` and `b` first differ: their row counts, or a row's column; two NaNs are equal.
fn first_difference_of(a: &DataFrame, b: &DataFrame) -> Result<Option<String>> {
    if a.height() != b.height() {
        return Ok(Some(format!(
            "{} rows shipped, {} in yours",
            a.height(),
            b.height()
        )));
    }
    for column in a.columns() {
        let name = column.name().as_str();
        let (x, y) = (
            column.as_materialized_series(),
            b.column(name)?.as_materialized_series(),
        );
        for row in 0..a.height() {
            let (u, v) = (x.get(row)?, y.get(row)?);
            let both_nan = matches!((u.extract::<f64>(), v.extract::<f64>()), (Some(p), Some(q)) if p.is_nan() && q.is_nan());
            if u != v && !both_nan {
                return Ok(Some(format!(
                    "row {row}, `{name}`: {u:?} shipped, {v:?} in yours"
                )));
            }
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(steps: &[f64]) -> DataFrame {
        let n = steps.len();
        df!(
            "job_id" => vec!["a"; n],
            "stage" => vec![0i64; n],
            "bin" => (0..n as i64).collect::<Vec<_>>(),
            "mean_steps" => steps,
        )
        .unwrap()
    }

    #[test]
    fn the_first_differing_value_is_named() {
        let shipped = table(&[10.0, f64::NAN, 12.5]);
        assert_eq!(
            first_difference_of(&shipped, &table(&[10.0, f64::NAN, 12.5])).unwrap(),
            None
        );
        let difference = first_difference_of(&shipped, &table(&[10.0, f64::NAN, 12.500001])).unwrap();
        let difference = difference.expect("a difference");
        assert!(difference.starts_with("row 2, `mean_steps`"), "{difference}");
        let shorter = first_difference_of(&shipped, &table(&[10.0])).unwrap();
        assert_eq!(shorter.as_deref(), Some("3 rows shipped, 1 in yours"));
    }

    #[test]
    fn a_jobs_rows_are_compared_in_key_order() {
        let shuffled = df!(
            "job_id" => ["b", "a", "a"],
            "stage" => [0i64, 0, 0],
            "bin" => [0i64, 1, 0],
            "mean_steps" => [1.0, 3.0, 2.0],
        )
        .unwrap();
        let rows = rows_of(&shuffled, "a", &CURVE_KEYS).unwrap();
        let steps: Vec<f64> = rows
            .column("mean_steps")
            .unwrap()
            .f64()
            .unwrap()
            .iter()
            .flatten()
            .collect();
        assert_eq!(steps, [2.0, 3.0]);
    }
}
