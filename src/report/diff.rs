//! `obslearn diff A B`: what differs between two job folders, or two sweeps' runs folders: the
//! config keys that differ (nothing else), then the final evaluations side by side.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde_json::Value as Json;

use crate::sweep::job::{EVALUATIONS_FILE, stage_dir};

/// A job folder as `diff` reads it: its labels, its config flattened to dotted keys, and its
/// last stage's final evaluation (when the job is done).
struct JobRun {
    seed: String,
    keys: BTreeMap<String, String>,
    last: Option<Final>,
}

/// The last evaluation of a job's last stage.
#[derive(Clone, Copy)]
struct Final {
    steps_shown: f64,
    success_shown: f64,
    /// With the teacher hidden, where the variant sees it.
    hidden: Option<(f64, f64)>,
}

/// `config.json` flattened: `learner.network.hidden`, `curriculum.0.level`, ...
fn flatten(prefix: &str, value: &Json, out: &mut BTreeMap<String, String>) {
    let join = |key: &str| {
        if prefix.is_empty() {
            key.to_owned()
        } else {
            format!("{prefix}.{key}")
        }
    };
    match value {
        Json::Object(map) => map.iter().for_each(|(k, v)| flatten(&join(k), v, out)),
        Json::Array(items) => items
            .iter()
            .enumerate()
            .for_each(|(i, v)| flatten(&join(&i.to_string()), v, out)),
        other => {
            out.insert(prefix.to_owned(), other.to_string());
        }
    }
}

fn final_evaluation(dir: &Path, stages: usize) -> Result<Option<Final>> {
    if !dir.join("DONE").exists() || stages == 0 {
        return Ok(None);
    }
    let table = crate::results::read_parquet(&stage_dir(dir, stages - 1).join(EVALUATIONS_FILE))?;
    let last = crate::results::last_evaluation(&table)?;
    let at = |teacher_shown: bool| {
        last.iter()
            .find(|e| e.teacher_shown == teacher_shown)
            .map(|e| (e.mean_steps, e.success_rate))
    };
    Ok(at(true).map(|(steps_shown, success_shown)| Final {
        steps_shown,
        success_shown,
        hidden: at(false),
    }))
}

fn read_job(dir: &Path) -> Result<JobRun> {
    let path = dir.join("config.json");
    let stored: Json = serde_json::from_str(
        &fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?,
    )
    .with_context(|| format!("{} is corrupted", path.display()))?;
    let seed = stored["config"]["seed"].to_string();
    let mut keys = BTreeMap::new();
    flatten("", &stored["config"], &mut keys);
    let stages = stored["config"]["curriculum"].as_array().map_or(0, Vec::len);
    Ok(JobRun {
        seed,
        keys,
        last: final_evaluation(dir, stages)?,
    })
}

/// The jobs of `path`: the folder itself if it is a job (`config.json`), else every job folder
/// in it (a sweep's runs folder, `runs/<sweep>`).
fn read_jobs(path: &Path) -> Result<Vec<JobRun>> {
    if !path.exists() {
        bail!("{}: no such folder", path.display());
    }
    if path.join("config.json").exists() {
        return Ok(vec![read_job(path)?]);
    }
    let entries = fs::read_dir(path).with_context(|| {
        format!(
            "{}: neither a job folder (config.json) nor a sweep's runs folder",
            path.display()
        )
    })?;
    let mut dirs: Vec<PathBuf> = entries
        .filter_map(|e| Some(e.ok()?.path()))
        .filter(|p| p.join("config.json").exists())
        .collect();
    dirs.sort();
    if dirs.is_empty() {
        bail!("{}: no job folders in it", path.display());
    }
    dirs.iter().map(|d| read_job(d)).collect()
}

/// Every value a key takes over `jobs`, joined; absent where no job has the key.
fn values_of(jobs: &[JobRun], key: &str) -> String {
    let values: BTreeSet<&str> = jobs
        .iter()
        .map(|j| j.keys.get(key).map_or("(absent)", String::as_str))
        .collect();
    values.into_iter().collect::<Vec<_>>().join(" | ")
}

fn format_final(last: Option<Final>) -> [String; 2] {
    match last {
        None => ["not done".into(), String::new()],
        Some(f) => [
            format!("{:.2} steps, {:.0}%", f.steps_shown, 100.0 * f.success_shown),
            f.hidden.map_or(String::new(), |(steps, success)| {
                format!("{steps:.2} steps, {:.0}%", 100.0 * success)
            }),
        ],
    }
}

/// Mean over a variant's finished seeds of the final steps to goal (teacher shown, then
/// hidden), with the seed count.
fn mean_final(jobs: &[&JobRun]) -> String {
    let done: Vec<Final> = jobs.iter().filter_map(|j| j.last).collect();
    if done.is_empty() {
        return format!("not done (0/{} seeds)", jobs.len());
    }
    let mean = |f: &dyn Fn(&Final) -> Option<f64>| {
        let values: Vec<f64> = done.iter().filter_map(f).collect();
        (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
    };
    let shown = mean(&|f| Some(f.steps_shown)).expect("one");
    let hidden = mean(&|f| f.hidden.map(|h| h.0)).map_or(String::new(), |h| format!(", hidden {h:.2}"));
    format!("{shown:.2}{hidden} ({}/{} seeds)", done.len(), jobs.len())
}

/// Jobs grouped by their values of `varying` (the keys that take more than one value over both
/// sides, but the seed): a variant of one sweep meets the same variant of the other, whatever
/// the sweeps' axes are called.
fn by_variant<'a>(jobs: &'a [JobRun], varying: &[&String]) -> BTreeMap<String, Vec<&'a JobRun>> {
    let mut groups: BTreeMap<String, Vec<&JobRun>> = BTreeMap::new();
    for job in jobs {
        let variant: Vec<String> = varying
            .iter()
            .map(|k| format!("{k}={}", job.keys.get(*k).map_or("-", |v| v.trim_matches('"'))))
            .collect();
        groups.entry(variant.join(" ")).or_default().push(job);
    }
    groups
}

/// The report of `obslearn diff a b`.
pub fn diff(a: &Path, b: &Path) -> Result<String> {
    let (left, right) = (read_jobs(a)?, read_jobs(b)?);
    let mut out = String::new();
    let keys: BTreeSet<&String> = left.iter().chain(&right).flat_map(|j| j.keys.keys()).collect();
    let differing: Vec<(&String, String, String)> = keys
        .iter()
        .copied()
        .map(|k| (k, values_of(&left, k), values_of(&right, k)))
        .filter(|(_, l, r)| l != r)
        .collect();
    let width = differing.iter().map(|(k, ..)| k.len()).max().unwrap_or(0).max(24);
    let a_width = differing
        .iter()
        .map(|(_, l, _)| l.len())
        .max()
        .unwrap_or(0)
        .max(24);
    writeln!(out, "A: {} ({} jobs)", a.display(), left.len())?;
    writeln!(out, "B: {} ({} jobs)", b.display(), right.len())?;
    if differing.is_empty() {
        writeln!(out, "\nthe configs are the same")?;
    } else {
        writeln!(out, "\nconfig keys that differ:")?;
        writeln!(out, "  {:<width$}  {:<a_width$}  B", "key", "A")?;
        for (key, l, r) in &differing {
            writeln!(out, "  {key:<width$}  {l:<a_width$}  {r}")?;
        }
    }
    if let ([one], [other]) = (&left[..], &right[..]) {
        writeln!(out, "\nfinal evaluation (last stage):")?;
        let [a_shown, a_hidden] = format_final(one.last);
        let [b_shown, b_hidden] = format_final(other.last);
        writeln!(out, "  {:<24}  {:<24}  B", "", "A")?;
        writeln!(out, "  {:<24}  {a_shown:<24}  {b_shown}", "teacher shown")?;
        if !(a_hidden.is_empty() && b_hidden.is_empty()) {
            writeln!(out, "  {:<24}  {a_hidden:<24}  {b_hidden}", "teacher hidden")?;
        }
        return Ok(out);
    }
    // Two sweeps: each variant's mean final value over its seeds, side by side.
    // A key that differs only between the two sides (`view` of local_view against global_view)
    // is what is compared, not a variant: variants are told apart by what varies within a side.
    let varies_within = |jobs: &[JobRun], key: &String| {
        jobs.iter()
            .map(|j| j.keys.get(key))
            .collect::<BTreeSet<_>>()
            .len()
            > 1
    };
    let varying: Vec<&String> = keys
        .iter()
        .copied()
        .filter(|k| k.as_str() != "seed")
        .filter(|k| varies_within(&left, k) || varies_within(&right, k))
        .collect();
    let (l, r) = (by_variant(&left, &varying), by_variant(&right, &varying));
    let variants: BTreeSet<&String> = l.keys().chain(r.keys()).collect();
    let width = variants.iter().map(|v| v.len()).max().unwrap_or(0).max(8);
    writeln!(
        out,
        "\nfinal steps to goal, mean over seeds (last stage, teacher shown; hidden where seen):"
    )?;
    writeln!(out, "  {:<width$}  {:<36}  B", "variant", "A")?;
    for variant in variants {
        let cell = |g: &BTreeMap<String, Vec<&JobRun>>| {
            g.get(variant).map_or("-".to_owned(), |jobs| mean_final(jobs))
        };
        writeln!(out, "  {variant:<width$}  {:<36}  {}", cell(&l), cell(&r))?;
    }
    let seeds = |jobs: &[JobRun]| jobs.iter().map(|j| j.seed.clone()).collect::<BTreeSet<_>>();
    if seeds(&left) != seeds(&right) {
        writeln!(out, "\nseeds: A {:?}, B {:?}", seeds(&left), seeds(&right))?;
    }
    Ok(out)
}
