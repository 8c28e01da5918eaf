//! Results shipped in the repository, so that figures and checks work on a fresh clone with no
//! training: `results/<profile>/<sweep>.curves.parquet` (episodes binned per job and stage),
//! `<sweep>.evaluations.parquet` and `<sweep>.manifest.json` (what produced them, how long it
//! took). `obslearn collect --publish` writes them from a runs folder.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use polars::prelude::{ChunkCompareEq, DataFrame};
use serde_json::{Value, json};

use crate::results::CURVE_BINS;
use crate::sweep::Sweep;
use crate::sweep::collect::{Collected, TablePaths};
use crate::sweep::job::job_dir;
use crate::sweep::spec::job_id;

pub mod transaction;
use transaction::NewFile;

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
    /// What a reader of these results should know (e.g. an older numerics version).
    pub notes: Vec<String>,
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
///
/// A publish stopped after its commit point is finished first; each table must match the
/// SHA-256 its manifest names (older manifests, which name none, are read with a note).
pub fn read(results_dir: &Path, sweep: &Sweep) -> Result<Shipped> {
    let dir = profile_dir(results_dir, sweep.profile.as_deref());
    let mut notes = Vec::new();
    let _lock = if transaction::interrupted(&dir, &sweep.name) {
        let lock = transaction::lock(&dir, &sweep.name, |_| {})?;
        if transaction::recover(&dir, &sweep.name, &lock)? {
            notes.push(format!(
                "an interrupted publish of {} into {} was finished (or, if stopped before its commit point, removed)",
                sweep.name,
                dir.display()
            ));
        }
        Some(lock)
    } else if dir.is_dir() {
        transaction::lock_shared(&dir, &sweep.name)
    } else {
        None
    };
    read_unlocked(results_dir, sweep, notes)
}

/// `read` for a caller that holds the results' lock (a publish).
fn read_unlocked(results_dir: &Path, sweep: &Sweep, mut notes: Vec<String>) -> Result<Shipped> {
    let dir = profile_dir(results_dir, sweep.profile.as_deref());
    let manifest = read_manifest(results_dir, sweep)?;
    let paths = TablePaths::new(&dir, &sweep.name);
    let manifest_file = manifest_path(results_dir, sweep);
    // Each table read once: the bytes checked are the bytes parsed.
    let mut tables = Vec::new();
    for (kind, path) in [("curves", &paths.curves), ("evaluations", &paths.evaluations)] {
        let bytes = fs::read(path).with_context(|| format!("opening {}", path.display()))?;
        match &manifest["tables"] {
            Value::Null => {}
            listed => {
                let expected = listed[kind]["sha256"].as_str().ok_or_else(|| {
                    anyhow!("{}: `tables.{kind}.sha256` is missing", manifest_file.display())
                })?;
                transaction::verify_table(path, &bytes, expected, &manifest_file)?;
            }
        }
        tables.push(crate::results::parquet_from_bytes(bytes, path)?);
    }
    if manifest["tables"].is_null() {
        notes.push(format!(
            "{} names no SHA-256 of its tables (published by an older build): they are read unverified",
            manifest_file.display()
        ));
    }
    let evaluations = tables.pop().expect("two tables");
    let curves = tables.pop().expect("two tables");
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
        notes.push(format!(
            "the shipped results of {} were made with numerics version {numerics}, this build has {}: a rerun matches them statistically, not to the digit",
            sweep.name,
            crate::learner::NUMERICS_VERSION
        ));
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
        notes,
    })
}

/// Training steps per second of wall time; none where the time is unknown or nothing trained
/// (every stage copied, or evaluation only).
fn steps_per_second(steps: u64, wall: Option<u64>) -> Option<f64> {
    wall.filter(|_| steps > 0).map(|w| steps as f64 / w.max(1) as f64)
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

/// The rows of `table` that belong to job `id`.
fn rows_of(table: &DataFrame, id: &str) -> Result<DataFrame> {
    if table.height() == 0 {
        return Ok(table.clone());
    }
    let mask = table.column("job_id")?.str()?.equal(id);
    Ok(table.filter(&mask)?)
}

fn job_ids_in(table: &DataFrame) -> Result<BTreeSet<String>> {
    if table.height() == 0 {
        return Ok(BTreeSet::new());
    }
    let ids = table.column("job_id")?.str()?;
    Ok((0..ids.len())
        .filter_map(|i| ids.get(i))
        .map(str::to_owned)
        .collect())
}

fn id_list(value: &Value) -> Option<BTreeSet<String>> {
    Some(
        value
            .as_array()?
            .iter()
            .filter_map(|v| Some(v.as_str()?.to_owned()))
            .collect(),
    )
}

/// Writes `collected` (`sweep` collected from `runs_dir`): its curves, evaluations and manifest
/// under `results_dir/<profile>/`.
///
/// Pieces add up: where the sweep's shipped results hold jobs this publish does not bring done
/// (another `--seeds` piece, run on another machine), their rows are kept, and the manifest
/// lists each piece (the build, machine and wall time of the jobs it brought) under `pieces`,
/// its top level joining them (distinct values, so mixed builds show; wall time and steps
/// summed). A piece's manifest joins its job manifests: the sweep's wall time from the first
/// job's start to the last one's end, and its machine steps/s.
///
/// It is a transaction (`transaction`): one publish into a results folder at a time (a second
/// waits, `waiting` told the lock's path), and the tables and manifest change together or not
/// at all, whatever stops it.
pub fn publish(
    sweep: &Sweep,
    collected: &Collected,
    runs_dir: &Path,
    results_dir: &Path,
    waiting: impl FnOnce(&Path),
) -> Result<Vec<PathBuf>> {
    let dir = profile_dir(results_dir, sweep.profile.as_deref());
    let lock = transaction::lock(&dir, &sweep.name, waiting)?;
    transaction::recover(&dir, &sweep.name, &lock)?;
    // The whole sweep (a `--seeds` piece holds only some of its jobs).
    let mut whole = sweep.clone();
    if !sweep.piece_seeds.is_empty() {
        whole = crate::sweep::load_sweep(&sweep.path, sweep.profile.as_deref())?;
    }
    let not_done: BTreeSet<usize> = collected.incomplete.iter().map(|(i, _)| *i).collect();
    let done_here: BTreeSet<String> = sweep
        .jobs
        .iter()
        .filter(|j| !not_done.contains(&j.index))
        .map(|j| j.id.clone())
        .collect();
    // The shipped results matter only where this publish leaves jobs out; a publish of every
    // job replaces them, whatever made them.
    let leaves_out = whole.jobs.iter().any(|j| !done_here.contains(&j.id));
    let earlier = if leaves_out && manifest_path(results_dir, sweep).exists() {
        let shipped = read_unlocked(results_dir, &whole, Vec::new()).context(format!(
            "the shipped results this publish would add to are not of the sweep as it expands now: publish every job of it afresh, or remove {}/{}.* first",
            profile_dir(results_dir, sweep.profile.as_deref()).display(),
            sweep.name
        ))?;
        if shipped.manifest["numerics_version"] != json!([crate::learner::NUMERICS_VERSION]) {
            bail!(
                "{}: made with numerics version {}, this build has {}: pieces of both cannot be joined; publish every job afresh, or remove them first",
                manifest_path(results_dir, sweep).display(),
                shipped.manifest["numerics_version"],
                crate::learner::NUMERICS_VERSION
            );
        }
        Some(shipped)
    } else {
        None
    };
    let (shipped_ids, shipped_done) = match &earlier {
        Some(shipped) => {
            let ids = job_ids_in(&shipped.evaluations)?;
            // Manifests published before pieces existed had every job done or said how many.
            let done = id_list(&shipped.manifest["jobs_done_ids"]).unwrap_or_else(|| {
                if shipped.manifest["jobs_done"] == shipped.manifest["jobs"] {
                    ids.clone()
                } else {
                    BTreeSet::new()
                }
            });
            (ids, done)
        }
        None => (BTreeSet::new(), BTreeSet::new()),
    };
    // Each job's rows from here where it is done here; else the shipped ones where the job is
    // done there or has no rows here; else (part done on both sides) here's, the later run.
    let here_ids = job_ids_in(&collected.evaluations)?;
    let from_shipped: BTreeSet<String> = shipped_ids
        .iter()
        .filter(|id| !done_here.contains(*id) && (shipped_done.contains(*id) || !here_ids.contains(*id)))
        .cloned()
        .collect();
    let (mut curves, mut evaluations) = (Vec::new(), Vec::new());
    let mut brought = BTreeSet::new();
    for job in &whole.jobs {
        let (source_curves, source_evaluations) = match &earlier {
            Some(shipped) if from_shipped.contains(&job.id) => (&shipped.curves, &shipped.evaluations),
            _ => (&collected.curves, &collected.evaluations),
        };
        let rows = rows_of(source_evaluations, &job.id)?;
        if rows.height() == 0 {
            continue;
        }
        if !from_shipped.contains(&job.id) {
            brought.insert(job.id.clone());
        }
        evaluations.push(rows);
        let job_curves = rows_of(source_curves, &job.id)?;
        if job_curves.height() > 0 {
            curves.push(job_curves);
        }
    }

    let mut job_manifests = Vec::new();
    for job in sweep.jobs.iter().filter(|j| brought.contains(&j.id)) {
        let path = job_dir(runs_dir, sweep, job).join("manifest.json");
        if let Ok(text) = fs::read_to_string(&path) {
            let mut manifest = serde_json::from_str::<Value>(&text)
                .with_context(|| format!("{}: corrupted", path.display()))?;
            // From the job's config, which its id hashes (and which job manifests written
            // before the numerics were recorded have too).
            manifest["numerics"] = json!(job.config.learner.numerics);
            job_manifests.push(manifest);
        }
    }
    let mut piece = piece_manifest(&job_manifests);
    piece["job_ids"] = json!(brought);
    // The earlier pieces, less the jobs this publish brings again: a piece all of whose jobs
    // came again is replaced; one that lost only some keeps the rest, its steps and time then
    // unknown (they were measured over all of its jobs).
    let mut pieces = Vec::new();
    let mut jobs_done: BTreeSet<String> = done_here;
    if let Some(shipped) = earlier.filter(|_| !from_shipped.is_empty()) {
        let manifest = shipped.manifest;
        let earlier_pieces = match manifest["pieces"].as_array() {
            Some(list) => list.clone(),
            None => {
                let mut only = manifest.clone();
                only["job_ids"] = json!(shipped_ids);
                vec![only]
            }
        };
        for mut earlier_piece in earlier_pieces {
            let ids = id_list(&earlier_piece["job_ids"]).unwrap_or_default();
            let kept: BTreeSet<String> = ids.intersection(&from_shipped).cloned().collect();
            if kept.is_empty() {
                continue;
            }
            if let Some(fields) = earlier_piece.as_object_mut() {
                for key in SWEEP_KEYS {
                    fields.remove(key);
                }
            }
            if kept.len() < ids.len() {
                earlier_piece["job_ids"] = json!(kept);
                for key in [
                    "training_steps",
                    "wall_seconds",
                    "machine_steps_per_second",
                    "jobs_at_once",
                ] {
                    earlier_piece[key] = Value::Null;
                }
            }
            pieces.push(earlier_piece);
        }
        jobs_done.extend(shipped_done.intersection(&from_shipped).cloned());
    }
    // A piece that brings no rows (a machine that has finished nothing yet) is no piece.
    if !brought.is_empty() || pieces.is_empty() {
        pieces.push(piece);
    }
    let mut manifest = join_pieces(&pieces);
    let top = json!({
        "sweep": sweep.path.display().to_string(),
        "profile": sweep.profile,
        "jobs": whole.jobs.len(),
        "jobs_done": jobs_done.len(),
        "jobs_done_ids": jobs_done,
        "curve_bins_per_stage": CURVE_BINS,
        "published_by": crate::provenance::describe(),
    });
    for (key, value) in top.as_object().expect("an object") {
        manifest[key] = value.clone();
    }
    if pieces.len() > 1 {
        manifest["pieces"] = json!(pieces);
    } else if let Some(fields) = manifest.as_object_mut() {
        fields.remove("job_ids");
    }

    let paths = TablePaths::new(&dir, &sweep.name);
    let mut files = Vec::new();
    for (frame, path) in [(curves, &paths.curves), (evaluations, &paths.evaluations)] {
        let bytes = parquet_bytes(&mut crate::results::concat(frame)?)?;
        let name = file_name(path);
        manifest["tables"][table_kind(&name)] =
            json!({ "file": name, "sha256": transaction::sha256_hex(&bytes) });
        files.push(NewFile { name, bytes });
    }
    let manifest_file = manifest_path(results_dir, sweep);
    let mut bytes = serde_json::to_vec_pretty(&manifest)?;
    bytes.push(b'\n');
    files.push(NewFile {
        name: file_name(&manifest_file),
        bytes,
    });
    transaction::commit(&dir, &sweep.name, &files, &lock)?;
    Ok(vec![paths.curves, paths.evaluations, manifest_file])
}

/// A table as the bytes of its parquet file.
fn parquet_bytes(frame: &mut DataFrame) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    crate::results::write_parquet_to(frame, &mut bytes)?;
    Ok(bytes)
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// `curves` or `evaluations`, from a table's file name `<sweep>.<kind>.parquet`.
fn table_kind(name: &str) -> &str {
    name.trim_end_matches(".parquet")
        .rsplit('.')
        .next()
        .unwrap_or(name)
}

/// The keys of a manifest that describe the whole sweep, not a piece of it.
const SWEEP_KEYS: [&str; 8] = [
    "tables",
    "sweep",
    "profile",
    "jobs",
    "jobs_done",
    "jobs_done_ids",
    "curve_bins_per_stage",
    "pieces",
];

/// The keys of a manifest that hold the distinct values of a job-manifest key.
const DISTINCT_KEYS: [&str; 11] = [
    "commit",
    "dirty",
    "diff_hash",
    "cargo_lock",
    "numerics_version",
    "numerics",
    "features",
    "cpu",
    "gemm_kernels",
    "threads",
    "host",
];

/// What one run of jobs (a piece of the sweep) was: its builds and machines, and its time.
fn piece_manifest(job_manifests: &[Value]) -> Value {
    let mut piece = json!({});
    for key in DISTINCT_KEYS {
        let mut values: Vec<Value> = Vec::new();
        for m in job_manifests {
            let v = m.get(key).cloned().unwrap_or(Value::Null);
            if !values.contains(&v) {
                values.push(v);
            }
        }
        piece[key] = json!(values);
    }
    // Only jobs that ran in one go: a resumed job's manifest covers its last run only. A job
    // whose first stages were copied from another's folder ran in one go from there.
    let in_one_go = |m: &&Value| {
        let copied = m.get("stages_copied").and_then(Value::as_u64).unwrap_or(0);
        let resumed_after = m.get("resumed_after_stage").and_then(Value::as_u64);
        m.get("copied_from").is_none()
            && m.get("resumed_at").is_none_or(Value::is_null)
            && resumed_after.map_or(copied == 0, |stage| stage + 1 == copied)
    };
    let intervals: Vec<(u64, u64)> = job_manifests
        .iter()
        .filter(in_one_go)
        .filter_map(|m| Some((m.get("started_at")?.as_u64()?, m.get("ended_at")?.as_u64()?)))
        .collect();
    let steps: u64 = job_manifests
        .iter()
        .filter(|m| m.get("copied_from").is_none())
        .filter_map(|m| {
            let copied = m
                .get("training_steps_copied")
                .and_then(Value::as_u64)
                .unwrap_or(0);
            Some(m.get("training_steps")?.as_u64()?.saturating_sub(copied))
        })
        .sum();
    // The time some job was running (the union of the jobs' intervals, so gaps between
    // launches do not count), where every job trained here ran in one go (a twin copied from
    // another sweep took no training time).
    let twins = job_manifests
        .iter()
        .filter(|m| m.get("copied_from").is_some())
        .count();
    let wall = (intervals.len() + twins == job_manifests.len() && !intervals.is_empty())
        .then(|| busy_seconds(&intervals));
    piece["jobs_copied_from_other_sweeps"] = json!(
        job_manifests
            .iter()
            .filter(|m| m.get("copied_from").is_some())
            .count()
    );
    piece["jobs_with_stages_copied"] = json!(
        job_manifests
            .iter()
            .filter(|m| m.get("copied_from").is_none())
            .filter(|m| m.get("stages_copied").and_then(Value::as_u64).unwrap_or(0) > 0)
            .count()
    );
    piece["jobs_at_once"] = json!(wall.map(|_| peak_overlap(&intervals)));
    piece["training_steps"] = json!(steps);
    // Only where every job trained here ran in one go (none resumed part-way): else it is not one run's.
    piece["wall_seconds"] = json!(wall);
    piece["jobs_resumed_or_copied"] = json!(job_manifests.len() - intervals.len());
    piece["machine_steps_per_second"] = json!(steps_per_second(steps, wall));
    piece["first_start"] = json!(intervals.iter().map(|i| i.0).min());
    piece["last_end"] = json!(intervals.iter().map(|i| i.1).max());
    piece["published_by"] = crate::provenance::describe();
    piece
}

/// The pieces joined: distinct values of each build and machine key, steps and wall time
/// summed (the wall time only where every piece has one), the earliest start, the latest end.
fn join_pieces(pieces: &[Value]) -> Value {
    if let [only] = pieces {
        return only.clone();
    }
    let mut joined = json!({});
    for key in DISTINCT_KEYS {
        let mut values: Vec<Value> = Vec::new();
        for v in pieces.iter().filter_map(|p| p[key].as_array()).flatten() {
            if !values.contains(v) {
                values.push(v.clone());
            }
        }
        joined[key] = json!(values);
    }
    let sum = |key: &str| pieces.iter().filter_map(|p| p[key].as_u64()).sum::<u64>();
    let all = |key: &str| -> Option<Vec<u64>> { pieces.iter().map(|p| p[key].as_u64()).collect() };
    let steps = sum("training_steps");
    let wall = all("wall_seconds").map(|w| w.iter().sum::<u64>());
    joined["training_steps"] = json!(steps);
    joined["wall_seconds"] = json!(wall);
    joined["machine_steps_per_second"] = json!(steps_per_second(steps, wall));
    joined["jobs_at_once"] = json!(all("jobs_at_once").and_then(|n| n.into_iter().max()));
    joined["jobs_copied_from_other_sweeps"] = json!(sum("jobs_copied_from_other_sweeps"));
    joined["jobs_with_stages_copied"] = json!(sum("jobs_with_stages_copied"));
    joined["jobs_resumed_or_copied"] = json!(sum("jobs_resumed_or_copied"));
    joined["first_start"] = json!(pieces.iter().filter_map(|p| p["first_start"].as_u64()).min());
    joined["last_end"] = json!(pieces.iter().filter_map(|p| p["last_end"].as_u64()).max());
    joined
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
