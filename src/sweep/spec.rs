//! Sweep files (`sweeps/*.yaml`): a base experiment and axes, expanded as a cartesian product
//! into jobs with stable ids.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use obslearn_core::keys::InvalidKey;
use serde::Deserialize;
use serde_json::Value as Json;
use serde_norway::{Mapping, Value as Yaml};
use sha2::{Digest, Sha256};

use super::experiment::Experiment;
use crate::world::map;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    /// Base experiment, relative to the sweep file.
    experiment: PathBuf,
    /// Axis name -> values. A value is either plain (sets the key named by the axis) or
    /// `{label: NAME, set: {key: value, ...}}` (sets several keys at once).
    #[serde(default)]
    axes: Mapping,
    #[serde(default = "default_seeds")]
    seeds: Vec<u64>,
    /// Overrides applied to every job.
    #[serde(default)]
    set: Mapping,
    #[serde(default)]
    profiles: BTreeMap<String, Profile>,
    /// Profile used when the command line names none.
    #[serde(default)]
    default_profile: Option<String>,
    /// Extra `#SBATCH` lines for the Slurm launcher.
    #[serde(default)]
    pub sbatch: Vec<String>,
}

fn default_seeds() -> Vec<u64> {
    vec![1]
}

#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields)]
struct Profile {
    /// Multiplies every stage's steps and the evaluation interval.
    #[serde(default = "one")]
    steps_scale: f64,
    /// Replaces the sweep's seeds.
    #[serde(default)]
    seeds: Option<Vec<u64>>,
    #[serde(default)]
    set: Mapping,
}

fn one() -> f64 {
    1.0
}

/// One fully resolved run of a sweep.
#[derive(Clone, Debug)]
pub struct Job {
    pub index: usize,
    /// Stable hash of the resolved config and the numerics version (`learner::NUMERICS_VERSION`).
    pub id: String,
    /// (axis, value label) in axis order, then ("seed", seed).
    pub labels: Vec<(String, String)>,
    pub config: Experiment,
}

#[derive(Clone, Debug)]
pub struct Sweep {
    pub name: String,
    pub path: PathBuf,
    pub profile: Option<String>,
    pub axes: Vec<String>,
    pub jobs: Vec<Job>,
    pub sbatch: Vec<String>,
    /// `--set KEY=VALUE` overrides from the command line, applied last to every job; passed
    /// on to the jobs a launcher starts.
    pub overrides: Vec<String>,
    /// The profiles the sweep file names (their jobs may share a runs folder).
    pub profiles: Vec<String>,
    /// The seeds a `--seeds` piece keeps (`retain_seeds`); empty for the whole sweep.
    pub piece_seeds: Vec<u64>,
}

impl Sweep {
    /// Keeps only the jobs of `seeds`, each one of the sweep's own (a piece of it, run on one
    /// machine while others run the rest; job ids and indices stay the whole sweep's).
    pub fn retain_seeds(&mut self, seeds: &[u64]) -> Result<()> {
        let ours: Vec<u64> = self
            .jobs
            .iter()
            .map(|j| j.config.seed)
            .fold(Vec::new(), |mut v, s| {
                if !v.contains(&s) {
                    v.push(s);
                }
                v
            });
        if let Some(stranger) = seeds.iter().find(|s| !ours.contains(s)) {
            bail!(
                "--seeds: {stranger} is not a seed of {}{} (its seeds: {})",
                self.path.display(),
                self.profile
                    .as_ref()
                    .map(|p| format!(" in profile {p}"))
                    .unwrap_or_default(),
                ours.iter().map(u64::to_string).collect::<Vec<_>>().join(", ")
            );
        }
        self.jobs.retain(|j| seeds.contains(&j.config.seed));
        // In the sweep's own order, once each: `--seeds 2,1,1` is the piece `--seeds 1,2` is.
        self.piece_seeds = ours.into_iter().filter(|s| seeds.contains(s)).collect();
        Ok(())
    }

    /// The arguments that select this sweep again: `--profile`, each `--set`, `--seeds`.
    pub fn selection_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        if let Some(profile) = &self.profile {
            args.extend(["--profile".to_owned(), profile.clone()]);
        }
        for set in &self.overrides {
            args.extend(["--set".to_owned(), set.clone()]);
        }
        if !self.piece_seeds.is_empty() {
            let seeds: Vec<String> = self.piece_seeds.iter().map(u64::to_string).collect();
            args.extend(["--seeds".to_owned(), seeds.join(",")]);
        }
        args
    }

    /// The job with `index` (its index in the whole sweep, also in a `--seeds` piece).
    pub fn job(&self, index: usize) -> Result<&Job> {
        self.jobs.iter().find(|j| j.index == index).ok_or_else(|| {
            if self.piece_seeds.is_empty() {
                anyhow!(
                    "{} has jobs 0..{}; there is no job {index}",
                    self.path.display(),
                    self.jobs.len()
                )
            } else {
                let indices: Vec<String> = self.jobs.iter().map(|j| j.index.to_string()).collect();
                anyhow!(
                    "job {index} is not one of the jobs of seeds {:?} of {} (their indices: {})",
                    self.piece_seeds,
                    self.path.display(),
                    indices.join(", ")
                )
            }
        })
    }

    /// The command line of `obslearn COMMAND` on this sweep (its file, profile and `--set`s)
    /// under `runs_dir`, to print as a hint.
    pub fn command_line(&self, command: &str, runs_dir: &Path) -> String {
        let path = self.path.to_string_lossy();
        let mut words = vec!["obslearn", command, &path];
        let selection = self.selection_args();
        words.extend(selection.iter().map(String::as_str));
        let runs = runs_dir.to_string_lossy();
        if runs_dir != Path::new("runs") {
            words.extend(["--runs-dir", &runs]);
        }
        crate::provenance::shell_line(words.iter().copied())
    }
}

/// Line (1-based) of the first `key:` in `text`, for error messages: a line that starts with
/// it, else one that holds it inside a flow mapping (`set: { learner.beta: 1 }`).
fn line_of(text: &str, key: &str) -> Option<usize> {
    let pattern = format!("{key}:");
    let inside = |l: &str| {
        l.match_indices(&pattern)
            .any(|(i, _)| i == 0 || matches!(l.as_bytes()[i - 1], b' ' | b'{' | b','))
    };
    text.lines()
        .position(|l| l.trim_start().starts_with(&pattern))
        .or_else(|| text.lines().position(inside))
        .map(|i| i + 1)
}

fn at_line(file: &Path, text: &str, key: &str) -> String {
    match line_of(text, key) {
        Some(line) => format!("{}: line {line}: `{key}`", file.display()),
        None => format!("{}: `{key}`", file.display()),
    }
}

/// A YAML error with the key path; serde_norway's message carries the line and column.
fn yaml_error(file: &Path, e: serde_path_to_error::Error<serde_norway::Error>) -> anyhow::Error {
    let key = e.path().to_string();
    let inner = e.into_inner().to_string();
    // serde names a repeated key but not where: the line of its second occurrence.
    if let Some(field) = inner
        .strip_prefix("duplicate field `")
        .and_then(|rest| rest.split('`').next())
        && let Ok(text) = fs::read_to_string(file)
        && let Some(line) = text
            .lines()
            .enumerate()
            .filter(|(_, l)| l.trim_start().starts_with(&format!("{field}:")))
            .nth(1)
            .map(|(i, _)| i + 1)
    {
        return anyhow!("{}: line {line}: `{field}` is given twice", file.display());
    }
    if key == "." || inner.starts_with(&key) {
        anyhow!("{}: {inner}", file.display())
    } else {
        anyhow!("{}: `{key}`: {inner}", file.display())
    }
}

/// A value out of its bounds, with the line of its top-level key.
fn validation_error(file: &Path, text: &str, invalid: &InvalidKey) -> anyhow::Error {
    let top = invalid.key.split(['[', '.', ' ']).next().unwrap_or(&invalid.key);
    match line_of(text, top) {
        Some(line) => anyhow!("{}: line {line}: {invalid}", file.display()),
        None => anyhow!("{}: {invalid}", file.display()),
    }
}

/// Reads and checks an experiment file; errors name the file, line and key.
pub fn load_experiment(path: &Path) -> Result<Experiment> {
    let text = fs::read_to_string(path)
        .with_context(|| format!("cannot read experiment file {}", path.display()))?;
    let de = serde_norway::Deserializer::from_str(&text);
    let experiment: Experiment = map::reading_from(folder_of(path), || serde_path_to_error::deserialize(de))
        .map_err(|e| yaml_error(path, e))?;
    experiment
        .validate()
        .map_err(|e| validation_error(path, &text, &e))?;
    Ok(experiment)
}

fn yaml_to_json(value: &Yaml) -> Result<Json> {
    serde_json::to_value(value).map_err(|e| anyhow!("{e}"))
}

/// Sets `path` (dotted; `memory`, and `level` and `steps` of every learning stage, are
/// shorthands) in the serialised experiment.
fn set_path(config: &mut Json, path: &str, value: Json) -> Result<()> {
    match path {
        "memory" => return set_path(config, "learner.memory", value),
        // Every learning stage's; an evaluation-only stage (a transfer) keeps its own.
        "level" | "steps" => {
            let stages = config["curriculum"]
                .as_array_mut()
                .ok_or_else(|| anyhow!("the experiment has no curriculum"))?;
            for stage in stages.iter_mut().filter(|s| s["learn"] != Json::Bool(false)) {
                stage[path] = value.clone();
            }
            return Ok(());
        }
        "seed" => bail!("set seeds with the sweep's `seeds` list, not as an axis"),
        _ => {}
    }
    let mut node = config;
    let parts: Vec<&str> = path.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        let last = i + 1 == parts.len();
        node = match node {
            Json::Object(map) => {
                if !map.contains_key(*part) {
                    let known: Vec<&String> = map.keys().collect();
                    let nearest = known
                        .iter()
                        .min_by_key(|k| strsim::levenshtein(k, part))
                        .map(|k| format!("did you mean `{k}`? "))
                        .unwrap_or_default();
                    bail!("unknown key `{part}` ({nearest}known here: {known:?})");
                }
                if last {
                    map.insert((*part).to_owned(), value);
                    return Ok(());
                }
                map.get_mut(*part).expect("checked")
            }
            Json::Array(items) => {
                let k: usize = part
                    .parse()
                    .map_err(|_| anyhow!("`{part}` should be a list index"))?;
                let len = items.len();
                let item = items
                    .get_mut(k)
                    .ok_or_else(|| anyhow!("index {k} is past the end of a list of {len}"))?;
                if last {
                    *item = value;
                    return Ok(());
                }
                item
            }
            _ => bail!("`{part}`: the value above it is not a mapping"),
        };
    }
    Ok(())
}

/// One choice along an axis: a label and the keys it sets.
struct Choice {
    label: String,
    sets: Vec<(String, Json)>,
}

fn label_of(value: &Yaml) -> String {
    match value {
        // A map level (`{map: levels/corridor.txt}`) by the name it will have.
        Yaml::Mapping(m) if m.contains_key("map") => match (m.get("name"), m.get("map")) {
            (Some(name), _) => label_of(name),
            (None, Some(Yaml::String(map))) if !map.contains('\n') => map::default_name(map),
            _ => "map".to_owned(),
        },
        Yaml::String(s) => s.clone(),
        Yaml::Number(n) => n.to_string(),
        Yaml::Bool(b) => b.to_string(),
        other => serde_json::to_string(other).unwrap_or_default(),
    }
}

/// The columns of the tables a sweep writes (`results`), which an axis's own column (its name)
/// must not shadow.
pub const TABLE_COLUMNS: [&str; 22] = [
    "job_id",
    "seed",
    "stage",
    "level",
    "global_step",
    "stage_step",
    "episode",
    "steps_to_goal",
    "success",
    "return",
    "teacher_masked",
    "teacher_shown",
    "episodes",
    "mean_steps",
    "success_rate",
    "teacher_distance",
    "teacher_in_window",
    "first_sight_step",
    "left_spawn_room",
    "steps_after_teacher",
    "stage_steps",
    "bin",
];

/// `name`, which becomes a file or folder name (a sweep's, a profile's, a label's), refused
/// where it would name another place: empty, `.` or `..`, a path separator, a control
/// character.
pub fn folder_name(what: &str, name: &str) -> Result<()> {
    if name.is_empty() || name == "." || name == ".." {
        bail!("{what} {name:?} cannot name a folder");
    }
    if let Some(c) = name.chars().find(|&c| c == '/' || c == '\\' || c.is_control()) {
        bail!("{what} {name:?} holds {c:?}, which cannot go into a file name");
    }
    Ok(())
}

/// An axis's values, checked before any job runs: its name is not a table column's, each
/// label can name a folder, and no two values share a label (figures would pool them).
fn checked_axis(axis: &str, choices: Vec<Choice>) -> Result<Vec<Choice>> {
    if TABLE_COLUMNS.contains(&axis) {
        bail!(
            "the axis `{axis}` would shadow the tables' own `{axis}` column; give it another name (a `{{label, set}}` axis sets any key under any name)"
        );
    }
    for (i, choice) in choices.iter().enumerate() {
        folder_name(&format!("the label of axis `{axis}`"), &choice.label)?;
        if choices[..i].iter().any(|c| c.label == choice.label) {
            bail!(
                "two values of the axis `{axis}` have the label `{}`",
                choice.label
            );
        }
    }
    Ok(choices)
}

fn choices(axis: &str, values: &Yaml) -> Result<Vec<Choice>> {
    let values = values
        .as_sequence()
        .ok_or_else(|| anyhow!("an axis needs a list of values"))?;
    if values.is_empty() {
        bail!("the axis expands to nothing (empty list)");
    }
    values
        .iter()
        .map(|v| match v {
            Yaml::Mapping(m) if m.contains_key("set") => {
                let label = m
                    .get("label")
                    .map(label_of)
                    .ok_or_else(|| anyhow!("a `set` value needs a `label`"))?;
                if let Some(extra) = m.keys().find(|k| !matches!(k.as_str(), Some("label" | "set"))) {
                    bail!(
                        "unknown key `{}` in an axis value (expected label, set)",
                        label_of(extra)
                    );
                }
                let sets = m["set"]
                    .as_mapping()
                    .ok_or_else(|| anyhow!("`set` must be a mapping of key: value"))?
                    .iter()
                    .map(|(k, v)| Ok((label_of(k), yaml_to_json(v)?)))
                    .collect::<Result<_>>()?;
                Ok(Choice { label, sets })
            }
            plain => Ok(Choice {
                label: label_of(plain),
                sets: vec![(axis.to_owned(), yaml_to_json(plain)?)],
            }),
        })
        .collect()
}

fn apply(config: &mut Json, sets: &Mapping) -> Result<(), (String, anyhow::Error)> {
    for (k, v) in sets {
        let key = label_of(k);
        let value = yaml_to_json(v).map_err(|e| (key.clone(), e))?;
        set_path(config, &key, value).map_err(|e| (key.clone(), e))?;
    }
    Ok(())
}

/// The id of a job with `config` under the training arithmetic of `numerics_version` (the
/// current one is `learner::NUMERICS_VERSION`): the version, not the crate's, since the crate
/// version has not moved when the numbers did.
pub fn job_id(config: &Experiment, numerics_version: u32) -> String {
    let mut hasher = Sha256::new();
    hasher.update(format!("numerics {numerics_version}").as_bytes());
    hasher.update(serde_json::to_vec(config).expect("serialisable config"));
    hasher
        .finalize()
        .iter()
        .take(6)
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn scale_steps(steps: u64, scale: f64) -> u64 {
    ((steps as f64 * scale).round() as u64).max(1)
}

/// Reads a sweep file and expands it under `profile` (or its default profile).
/// One `--set KEY=VALUE`: a dotted key and a YAML value. A float with no fraction (`2e5`)
/// becomes an integer, so that it can set a count such as a stage's steps.
fn parse_override(text: &str) -> Result<(String, Json)> {
    let (key, value) = text
        .split_once('=')
        .ok_or_else(|| anyhow!("--set {text}: expected KEY=VALUE, e.g. --set learner.beta=0.01"))?;
    let yaml: Yaml =
        serde_norway::from_str(value).map_err(|e| anyhow!("--set {text}: the value is not YAML: {e}"))?;
    let number = match &yaml {
        Yaml::String(s) => s.parse::<f64>().ok(),
        Yaml::Number(n) => n.as_f64().filter(|_| n.is_f64()),
        _ => None,
    };
    let json = match number {
        Some(x) if !x.is_finite() => bail!("--set {text}: {x} is not a finite number"),
        Some(x) if x.fract() == 0.0 && x.abs() < 9e15 => Json::from(x as i64),
        Some(x) => Json::from(x),
        None => yaml_to_json(&yaml)?,
    };
    Ok((key.trim().to_owned(), json))
}

/// `experiment` with the command line's `--set` overrides (`parsed`, from `texts`) applied,
/// then validated; a message names the overrides it was given.
fn with_overrides(experiment: Experiment, parsed: &[(String, Json)], texts: &[String]) -> Result<Experiment> {
    let mut experiment = experiment;
    if !parsed.is_empty() {
        let mut json = experiment.settable_json();
        for ((key, value), text) in parsed.iter().zip(texts) {
            set_path(&mut json, key, value.clone()).map_err(|e| anyhow!("--set {text}: {e}"))?;
        }
        experiment = serde_path_to_error::deserialize(json).map_err(|e| {
            let key = e.path().to_string();
            anyhow!("--set {}: `{key}`: {}", texts.join(" --set "), e.into_inner())
        })?;
    }
    experiment.validate().map_err(|e| {
        let after = if texts.is_empty() {
            String::new()
        } else {
            format!(" (after --set {})", texts.join(" --set "))
        };
        anyhow!("{e}{after}")
    })?;
    Ok(experiment)
}

/// The name of the one-job sweep that `obslearn train FILE` runs an experiment file as: its
/// jobs live in `runs/train-<file stem>/<id>`, apart from every sweep's.
pub const TRAIN_PREFIX: &str = "train-";

/// An experiment file run alone (`obslearn train FILE`), as a sweep of one job: `overrides`
/// (`KEY=VALUE`, as `--set`) applied to the file, then `seed` (the file's own if `None`). The
/// job is a sweep's job like any other: the same id for the same config, folder, resume and
/// tables.
pub fn load_experiment_job(path: &Path, overrides: &[String], seed: Option<u64>) -> Result<Sweep> {
    let mut parsed = Vec::new();
    let mut texts = Vec::new();
    let mut seed = seed;
    for text in overrides {
        match parse_override(text)? {
            // A single run's seed is one of its keys (a sweep's come from its `seeds` list).
            (key, value) if key == "seed" => {
                seed = Some(
                    value
                        .as_u64()
                        .ok_or_else(|| anyhow!("--set {text}: a seed is a whole number of at least 0"))?,
                );
            }
            set => {
                parsed.push(set);
                texts.push(text.clone());
            }
        }
    }
    // A map an override names is found from the experiment file's folder, as the file's own.
    let mut experiment = map::reading_from(folder_of(path), || {
        with_overrides(load_experiment(path)?, &parsed, &texts)
    })
    .map_err(|e| anyhow!("{}: {e}", path.display()))?;
    if let Some(seed) = seed {
        experiment.seed = seed;
    }
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .ok_or_else(|| anyhow!("{}: no file name", path.display()))?;
    let job = Job {
        index: 0,
        id: job_id(&experiment, crate::learner::NUMERICS_VERSION),
        labels: vec![("seed".to_owned(), experiment.seed.to_string())],
        config: experiment,
    };
    Ok(Sweep {
        name: format!("{TRAIN_PREFIX}{stem}"),
        path: path.to_owned(),
        profile: None,
        axes: Vec::new(),
        jobs: vec![job],
        sbatch: Vec::new(),
        overrides: overrides.to_vec(),
        profiles: Vec::new(),
        piece_seeds: Vec::new(),
    })
}

pub fn load_sweep(path: &Path, profile: Option<&str>) -> Result<Sweep> {
    load_sweep_with(path, profile, &[])
}

/// `load_sweep`, then `overrides` (`KEY=VALUE`, the command line's `--set`) applied to every
/// job after its profile and axes, as the last word; they are part of the config, so they
/// change job ids, and the result is validated like the file itself.
pub fn load_sweep_with(path: &Path, profile: Option<&str>, overrides: &[String]) -> Result<Sweep> {
    // Maps the axes name are found from the sweep file's folder.
    map::reading_from(folder_of(path), || expand_sweep(path, profile, overrides))
}

/// The folder of `file`, from which the map files it names are looked for.
fn folder_of(file: &Path) -> &Path {
    match file.parent() {
        Some(folder) if !folder.as_os_str().is_empty() => folder,
        _ => Path::new("."),
    }
}

fn expand_sweep(path: &Path, profile: Option<&str>, overrides: &[String]) -> Result<Sweep> {
    let parsed = overrides
        .iter()
        .map(|o| parse_override(o))
        .collect::<Result<Vec<_>>>()?;
    let text =
        fs::read_to_string(path).with_context(|| format!("cannot read sweep file {}", path.display()))?;
    let de = serde_norway::Deserializer::from_str(&text);
    let file: SweepFile = serde_path_to_error::deserialize(de).map_err(|e| yaml_error(path, e))?;
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .ok_or_else(|| anyhow!("{}: no file name", path.display()))?
        .to_owned();
    folder_name("the sweep file's name", &name).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let base_path = path.parent().unwrap_or(Path::new(".")).join(&file.experiment);
    let base = load_experiment(&base_path)
        .with_context(|| format!("{}: the base experiment", at_line(path, &text, "experiment")))?;

    let profile_name = profile.map(str::to_owned).or(file.default_profile.clone());
    for p in file.profiles.keys().chain(profile_name.as_ref()) {
        folder_name("a profile", p).map_err(|e| anyhow!("{}: {e}", at_line(path, &text, "profiles")))?;
    }
    let chosen = match &profile_name {
        None => None,
        Some(p) => Some(file.profiles.get(p).cloned().ok_or_else(|| {
            anyhow!(
                "{}: no profile `{p}` (this sweep has: {:?})",
                at_line(path, &text, "profiles"),
                file.profiles.keys().collect::<Vec<_>>()
            )
        })?),
    };
    if file.seeds.is_empty()
        || chosen
            .as_ref()
            .and_then(|p| p.seeds.as_ref())
            .is_some_and(Vec::is_empty)
    {
        bail!(
            "{}: the seed list is empty, so the sweep expands to nothing",
            at_line(path, &text, "seeds")
        );
    }
    let seeds = chosen
        .as_ref()
        .and_then(|p| p.seeds.clone())
        .unwrap_or(file.seeds.clone());
    if let Some(p) = &chosen
        && !(p.steps_scale > 0.0 && p.steps_scale.is_finite())
    {
        bail!(
            "{}: profile `{}`: steps_scale {} must be a positive number",
            at_line(path, &text, "profiles"),
            profile_name.as_deref().unwrap_or(""),
            p.steps_scale
        );
    }

    let mut axes = Vec::new();
    let mut axis_choices = Vec::new();
    for (k, v) in &file.axes {
        let axis = label_of(k);
        let c = choices(&axis, v)
            .and_then(|c| checked_axis(&axis, c))
            .map_err(|e| anyhow!("{}: {e}", at_line(path, &text, &axis)))?;
        axes.push(axis);
        axis_choices.push(c);
    }

    let mut base_json = base.settable_json();
    apply(&mut base_json, &file.set).map_err(|(k, e)| anyhow!("{}: {e}", at_line(path, &text, &k)))?;
    if let Some(p) = &chosen {
        apply(&mut base_json, &p.set).map_err(|(k, e)| anyhow!("{}: {e}", at_line(path, &text, &k)))?;
    }

    let mut jobs: Vec<Job> = Vec::new();
    let total: usize = axis_choices.iter().map(Vec::len).product::<usize>() * seeds.len();
    for flat in 0..total {
        // Mixed-radix counter over the axes (first axis slowest), seeds innermost.
        let mut rest = flat / seeds.len();
        let mut picks = vec![0; axis_choices.len()];
        for (a, c) in axis_choices.iter().enumerate().rev() {
            picks[a] = rest % c.len();
            rest /= c.len();
        }
        let seed = seeds[flat % seeds.len()];
        let mut config = base_json.clone();
        let mut labels = Vec::new();
        for (a, &pick) in picks.iter().enumerate() {
            let choice = &axis_choices[a][pick];
            for (key, value) in &choice.sets {
                set_path(&mut config, key, value.clone())
                    .map_err(|e| anyhow!("{}: {e}", at_line(path, &text, &axes[a])))?;
            }
            labels.push((axes[a].clone(), choice.label.clone()));
        }
        config["seed"] = Json::from(seed);
        labels.push(("seed".to_owned(), seed.to_string()));
        let describe = |key: &str| at_line(path, &text, key);
        let mut experiment: Experiment = serde_path_to_error::deserialize(config).map_err(|e| {
            let key = e.path().to_string();
            let axis = axes
                .iter()
                .find(|a| key.starts_with(a.as_str()) || (a.as_str() == "memory" && key == "learner.memory"));
            // A key the sweep's `set` (or a profile's) gives is blamed on that line.
            let set_here = |set: &Mapping| set.keys().any(|k| k.as_str() == Some(key.as_str()));
            let place = match axis {
                Some(axis) => describe(axis),
                None if set_here(&file.set) => describe(&key),
                None if chosen.as_ref().is_some_and(|p| set_here(&p.set)) => describe(&key),
                None => describe("axes"),
            };
            anyhow!("{place}: job {labels:?}: `{key}`: {}", e.into_inner())
        })?;
        if let Some(p) = &chosen {
            for stage in &mut experiment.curriculum {
                stage.steps = if stage.learn {
                    scale_steps(stage.steps, p.steps_scale)
                } else {
                    0
                };
            }
            experiment.evaluation.every = scale_steps(experiment.evaluation.every, p.steps_scale);
        }
        let experiment = with_overrides(experiment, &parsed, overrides)
            .map_err(|e| anyhow!("{}: job {labels:?}: {e}", describe("axes")))?;
        let id = job_id(&experiment, crate::learner::NUMERICS_VERSION);
        if let Some(twin) = jobs.iter().find(|j| j.id == id) {
            bail!(
                "{}: jobs {:?} and {labels:?} resolve to the same config",
                describe("axes"),
                twin.labels
            );
        }
        jobs.push(Job {
            index: flat,
            id,
            labels,
            config: experiment,
        });
    }
    Ok(Sweep {
        name,
        path: path.to_owned(),
        profile: profile_name,
        axes,
        jobs,
        sbatch: file.sbatch,
        overrides: overrides.to_vec(),
        profiles: file.profiles.keys().cloned().collect(),
        piece_seeds: Vec::new(),
    })
}
