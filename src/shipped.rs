//! Results shipped in the repository, so that figures and checks work on a fresh clone with no
//! training: `results/<profile>/<sweep>.curves.parquet` (episodes binned per job and stage),
//! `<sweep>.evaluations.parquet` and `<sweep>.manifest.json` (what produced them, how long it
//! took). `obslearn collect --publish` writes them from a runs folder.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use polars::prelude::DataFrame;
use serde_json::{Value, json};

use crate::results::{CURVE_BINS, read_parquet, write_parquet};
use crate::sweep::Sweep;
use crate::sweep::collect::{Collected, TablePaths};
use crate::sweep::job::job_dir;
use crate::sweep::spec::job_id;

/// The folder of one profile's shipped results.
pub fn profile_dir(results_dir: &Path, profile: Option<&str>) -> PathBuf {
    results_dir.join(profile.unwrap_or("default"))
}

fn manifest_path(results_dir: &Path, sweep: &Sweep) -> PathBuf {
    profile_dir(results_dir, sweep.profile.as_deref()).join(format!("{}.manifest.json", sweep.name))
}

pub struct Shipped {
    pub curves: DataFrame,
    pub evaluations: DataFrame,
    /// Jobs of the sweep that were done when the results were published.
    pub jobs_done: usize,
    pub manifest: Value,
}

/// The shipped manifest of `sweep` (under its profile).
pub fn read_manifest(results_dir: &Path, sweep: &Sweep) -> Result<Value> {
    let path = manifest_path(results_dir, sweep);
    let text = fs::read_to_string(&path).map_err(|_| {
        anyhow!(
            "no shipped results of {} (profile {}) in {}: publish them with `obslearn collect {}{} --publish`, or draw from your own runs with --runs-dir",
            sweep.name,
            sweep.profile.as_deref().unwrap_or("none"),
            profile_dir(results_dir, sweep.profile.as_deref()).display(),
            sweep.path.display(),
            sweep.profile.as_deref().map(|p| format!(" --profile {p}")).unwrap_or_default(),
        )
    })?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a results manifest", path.display()))
}

/// The shipped tables of `sweep`; refuses tables whose jobs are not the sweep's own (a sweep
/// file changed since they were published).
pub fn read(results_dir: &Path, sweep: &Sweep) -> Result<Shipped> {
    let manifest = read_manifest(results_dir, sweep)?;
    let paths = TablePaths::new(&profile_dir(results_dir, sweep.profile.as_deref()), &sweep.name);
    let curves = read_parquet(&paths.curves)?;
    let evaluations = read_parquet(&paths.evaluations)?;
    // Ids under the arithmetic the results were made with: results of an older numerics
    // version still draw (with a note), results of another config never do.
    let numerics = match manifest["numerics_version"].as_array().map(Vec::as_slice) {
        Some([version]) => version.as_u64().unwrap_or(0) as u32,
        _ => bail!(
            "{}: `numerics_version` should hold the one version all its jobs ran with",
            manifest_path(results_dir, sweep).display()
        ),
    };
    if numerics != crate::learner::NUMERICS_VERSION {
        eprintln!(
            "note: the shipped results of {} were made with numerics version {numerics}, this build has {}: a rerun matches them statistically, not to the digit",
            sweep.name,
            crate::learner::NUMERICS_VERSION
        );
    }
    let ours: BTreeSet<String> = sweep.jobs.iter().map(|j| job_id(&j.config, numerics)).collect();
    for (table, path) in [(&curves, &paths.curves), (&evaluations, &paths.evaluations)] {
        let ids = table.column("job_id")?.str()?;
        if let Some(stranger) = (0..ids.len())
            .filter_map(|i| ids.get(i))
            .find(|id| !ours.contains(*id))
        {
            bail!(
                "{}: job {stranger} is not a job of {} as it expands now (the sweep or its experiment changed since publishing); rerun the sweep and publish again",
                path.display(),
                sweep.path.display()
            );
        }
    }
    let jobs_done = manifest["jobs_done"]
        .as_u64()
        .ok_or_else(|| anyhow!("{}: no `jobs_done`", manifest_path(results_dir, sweep).display()))?
        as usize;
    Ok(Shipped {
        curves,
        evaluations,
        jobs_done,
        manifest,
    })
}

/// Seconds covered by at least one of the (start, end) intervals.
fn busy_seconds(intervals: &[(u64, u64)]) -> u64 {
    let mut sorted = intervals.to_vec();
    sorted.sort();
    let (mut total, mut reach) = (0, 0);
    for (start, end) in sorted {
        let start = start.max(reach);
        if end > start {
            total += end - start;
            reach = end;
        }
    }
    total
}

/// The largest number of jobs whose (start, end) intervals overlap.
fn peak_overlap(intervals: &[(u64, u64)]) -> usize {
    let mut events: Vec<(u64, i32)> = intervals.iter().flat_map(|&(s, e)| [(s, 1), (e, -1)]).collect();
    events.sort();
    let (mut now, mut peak) = (0i32, 0i32);
    for (_, delta) in events {
        now += delta;
        peak = peak.max(now);
    }
    peak as usize
}

/// Writes `collected` (`sweep` collected from `runs_dir`): its curves, evaluations and manifest under
/// `results_dir/<profile>/`. The manifest joins the job manifests: the build and machine
/// (distinct values, so mixed builds show), the sweep's wall time from the first job's start to
/// the last one's end, and its machine steps/s.
pub fn publish(
    sweep: &Sweep,
    collected: &Collected,
    runs_dir: &Path,
    results_dir: &Path,
) -> Result<Vec<PathBuf>> {
    let dir = profile_dir(results_dir, sweep.profile.as_deref());
    fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let paths = TablePaths::new(&dir, &sweep.name);
    let (mut curves, mut evaluations) = (collected.curves.clone(), collected.evaluations.clone());
    write_parquet(&mut curves, &paths.curves)?;
    write_parquet(&mut evaluations, &paths.evaluations)?;

    let mut job_manifests = Vec::new();
    for job in &sweep.jobs {
        let path = job_dir(runs_dir, sweep, job).join("manifest.json");
        if let Ok(text) = fs::read_to_string(&path) {
            job_manifests.push(
                serde_json::from_str::<Value>(&text)
                    .with_context(|| format!("{}: corrupted", path.display()))?,
            );
        }
    }
    let distinct = |key: &str| -> Vec<Value> {
        let mut values: Vec<Value> = Vec::new();
        for m in &job_manifests {
            let v = m.get(key).cloned().unwrap_or(Value::Null);
            if !values.contains(&v) {
                values.push(v);
            }
        }
        values
    };
    // Only jobs that ran in one go: a resumed job's manifest covers its last run only.
    let in_one_go = |m: &&Value| {
        m.get("copied_from").is_none()
            && m.get("resumed_at").is_none_or(Value::is_null)
            && m.get("resumed_after_stage").is_none_or(Value::is_null)
    };
    let intervals: Vec<(u64, u64)> = job_manifests
        .iter()
        .filter(in_one_go)
        .filter_map(|m| Some((m.get("started_at")?.as_u64()?, m.get("ended_at")?.as_u64()?)))
        .collect();
    let steps: u64 = job_manifests
        .iter()
        .filter(|m| m.get("copied_from").is_none())
        .filter_map(|m| m.get("training_steps")?.as_u64())
        .sum();
    // The time some job was running (the union of the jobs' intervals, so gaps between
    // launches do not count), where every job ran in one go.
    let wall =
        (intervals.len() == job_manifests.len() && !intervals.is_empty()).then(|| busy_seconds(&intervals));
    let manifest = json!({
        "sweep": sweep.path.display().to_string(),
        "profile": sweep.profile,
        "jobs": sweep.jobs.len(),
        "jobs_done": sweep.jobs.len() - collected.incomplete.len(),
        "jobs_copied_from_other_sweeps": job_manifests.iter().filter(|m| m.get("copied_from").is_some()).count(),
        "curve_bins_per_stage": CURVE_BINS,
        "commit": distinct("commit"),
        "dirty": distinct("dirty"),
        "diff_hash": distinct("diff_hash"),
        "cargo_lock": distinct("cargo_lock"),
        "numerics_version": distinct("numerics_version"),
        "features": distinct("features"),
        "cpu": distinct("cpu"),
        "gemm_kernels": distinct("gemm_kernels"),
        "threads": distinct("threads"),
        "host": distinct("host"),
        "jobs_at_once": wall.map(|_| peak_overlap(&intervals)),
        "training_steps": steps,
        // Only where every job ran in one go (none resumed or copied): else it is not one run's.
        "wall_seconds": wall,
        "jobs_resumed_or_copied": job_manifests.len() - intervals.len(),
        "machine_steps_per_second": wall.map(|w| steps as f64 / w.max(1) as f64),
        "first_start": intervals.iter().map(|i| i.0).min(),
        "last_end": intervals.iter().map(|i| i.1).max(),
        "published_by": crate::provenance::describe(),
    });
    let manifest_file = manifest_path(results_dir, sweep);
    let mut bytes = serde_json::to_vec_pretty(&manifest)?;
    bytes.push(b'\n');
    fs::write(&manifest_file, bytes).with_context(|| format!("writing {}", manifest_file.display()))?;
    Ok(vec![paths.curves, paths.evaluations, manifest_file])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn busy_time_and_overlap_of_job_intervals() {
        // Two jobs at once, then a gap (a second launch), then one job.
        let jobs = [(0, 10), (2, 12), (100, 105)];
        assert_eq!(busy_seconds(&jobs), 12 + 5);
        assert_eq!(peak_overlap(&jobs), 2);
    }
}
