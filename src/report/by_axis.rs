//! `obslearn plot` and `obslearn table`: the learning curves and final values of any sweep, one
//! curve per value of one of its axes (`--by`), one panel per value of another (`--facet`),
//! drawn from your runs or from the shipped results, as the paper's figures are.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use plotters::style::RGBColor;

use super::plot::{Content, Curve, Panel, panels_size, save};
use super::{
    BINS, BOOTSTRAP_RESAMPLES, FinalValue, Loaded, PerSeed, Source, Table, column_strings, csv_text,
    curve_points, load, references, variant_style, weighted_mean,
};
use crate::results::{CURVE_BINS, column_f64};
use crate::world::{Level, Rng};

/// What a curve measures, from the binned training episodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Metric {
    /// Mean steps to goal of the episodes (a failed episode counts its step limit).
    #[value(name = "steps_to_goal")]
    StepsToGoal,
    /// Fraction of episodes that reached the goal.
    #[value(name = "success")]
    Success,
}

impl Metric {
    /// Its column in the curves table.
    fn column(self) -> &'static str {
        match self {
            Metric::StepsToGoal => "mean_steps",
            Metric::Success => "success_rate",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Metric::StepsToGoal => "steps to goal",
            Metric::Success => "success rate",
        }
    }
}

/// A sweep's results grouped by its axes: what `plot` draws and `table` prints.
#[derive(clap::Args, Debug)]
pub struct Analysis {
    /// A sweep file, e.g. sweeps/global_view.yaml or your own.
    pub sweep: PathBuf,
    /// One curve (one row of the table) per value of this axis of the sweep, e.g. channels.
    #[arg(long, value_name = "AXIS")]
    pub by: String,
    /// One panel per value of this axis.
    #[arg(long, value_name = "AXIS")]
    pub facet: Option<String>,
    #[arg(long, value_enum, default_value = "steps_to_goal")]
    pub metric: Metric,
    /// The sweep's profile. Without it: paper where the shipped results hold this sweep at
    /// paper (and no --runs-dir is given), else the sweep's default_profile.
    #[arg(long)]
    pub profile: Option<String>,
    /// Read your runs in this folder. Without it: the shipped results where they hold the
    /// sweep at the profile, else the runs under runs/.
    #[arg(long)]
    pub runs_dir: Option<PathBuf>,
    /// The shipped results (the repository's `results/`).
    #[arg(long, default_value = "results")]
    pub results_dir: PathBuf,
}

/// The curves of an analysis, with what a reader should know about them.
pub struct Grouped {
    pub sweep: String,
    pub profile: Option<String>,
    pub source: Source,
    pub panels: Vec<Panel>,
    pub table: Table,
    pub caption: String,
    pub notes: Vec<String>,
}

impl Analysis {
    /// The profile and the results to read, as the flags' help says.
    fn source_and_profile(&self) -> Result<(Source, Option<String>)> {
        let stem = self.sweep.file_stem().unwrap_or_default().to_string_lossy();
        let shipped_at = |profile: &str| {
            self.results_dir
                .join(profile)
                .join(format!("{stem}.manifest.json"))
                .is_file()
        };
        let profile = match (&self.profile, &self.runs_dir) {
            (Some(profile), _) => Some(profile.clone()),
            (None, None) if shipped_at("paper") => Some("paper".to_owned()),
            (None, _) => crate::sweep::load_sweep(&self.sweep, None)?.profile,
        };
        let source = match &self.runs_dir {
            Some(runs) => Source::Runs(runs.clone()),
            None if profile.as_deref().is_some_and(shipped_at) => Source::Shipped(self.results_dir.clone()),
            None => Source::Runs(PathBuf::from("runs")),
        };
        Ok((source, profile))
    }

    /// Loads the sweep's results and groups its curves.
    pub fn group(&self) -> Result<Grouped> {
        let (source, profile) = self.source_and_profile()?;
        let loaded = load(&self.sweep, &source, profile.as_deref(), &[])?;
        let by_values = axis_values(&loaded, &self.by)?;
        let facet_values = match &self.facet {
            Some(facet) if *facet == self.by => bail!("--facet {facet} is also --by; give two axes"),
            Some(facet) => axis_values(&loaded, facet)?,
            None => vec![String::new()],
        };
        let mut notes = loaded.notes.clone();
        let pooled = pooled_axes(&loaded, &[Some(&self.by), self.facet.as_ref()]);
        notes.extend(pooled.iter().map(|(axis, values)| {
            format!(
                "each curve pools the jobs of every value of `{axis}` ({}): name it in --by or --facet to split them",
                values.join(", ")
            )
        }));
        let cells = self.cells(&loaded, &by_values, &facet_values)?;
        let mut table = Table::default();
        let panels = facet_values
            .iter()
            .enumerate()
            .map(|(f, facet_value)| self.panel(&loaded, f, facet_value, &by_values, &cells, &mut table))
            .collect::<Vec<_>>();
        let jobs = table.0.iter().map(|r| r.value.seeds).max().unwrap_or(0);
        let caption = format!(
            "{} ({}): {} against training steps, one curve per value of {}{}. each point: the mean over the episodes ending in a window of 1/{BINS} of training; line: mean over jobs; band: 95% bootstrap interval over the {jobs} job{} of a curve (one per seed{}).",
            loaded.sweep.name,
            profile.as_deref().unwrap_or("no profile"),
            self.metric.label(),
            self.by,
            self.facet
                .as_ref()
                .map(|f| format!(", one panel per value of {f}"))
                .unwrap_or_default(),
            if jobs == 1 { "" } else { "s" },
            if pooled.is_empty() {
                String::new()
            } else {
                format!(
                    " and value of {}",
                    pooled
                        .iter()
                        .map(|(a, _)| a.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            },
        );
        Ok(Grouped {
            sweep: loaded.sweep.name.clone(),
            profile,
            source,
            panels,
            table,
            caption,
            notes,
        })
    }

    /// Every row of the curves table in its (facet, curve) cell, per job: x is the step of
    /// training (stages one after another), y the metric, weighted by episodes.
    fn cells(&self, loaded: &Loaded, by_values: &[String], facet_values: &[String]) -> Result<Cells> {
        let e = &loaded.curves;
        let by = column_strings(e, &self.by)?;
        let facet = self.facet.as_deref().map(|f| column_strings(e, f)).transpose()?;
        let (jobs, levels) = (column_strings(e, "job_id")?, column_strings(e, "level")?);
        let seeds = column_strings(e, "seed")?;
        let (stages, stage_steps) = (column_f64(e, "stage")?, column_f64(e, "stage_steps")?);
        let (bins, weights) = (column_f64(e, "bin")?, column_f64(e, "episodes")?);
        let ys = column_f64(e, self.metric.column())?;
        let offsets = stage_offsets(loaded);
        let mut cells = Cells::default();
        for i in 0..e.height() {
            let f = facet
                .as_ref()
                .map_or(Some(0), |facet| position(facet_values, &facet[i]));
            let (Some(f), Some(b)) = (f, position(by_values, &by[i])) else {
                continue;
            };
            let offset = offsets
                .get(&(jobs[i].clone(), stages[i] as usize))
                .copied()
                .unwrap_or(0.0);
            let cell = cells.curves.entry((f, b)).or_default();
            // In seed order, as the paper's figures resample them (the same intervals).
            let job = format!("{} {}", seeds[i], jobs[i]);
            let extent = cell.extents.entry(job.clone()).or_default();
            *extent = extent.max(offset + stage_steps[i]);
            let x = offset + (bins[i] + 0.5) * stage_steps[i] / CURVE_BINS as f64;
            cell.jobs.entry(job).or_default().push((x, ys[i], weights[i]));
            cells.levels.entry(f).or_default().insert(levels[i].clone());
        }
        if let Some(unknown) = cells
            .levels
            .values()
            .flatten()
            .find(|l| l.parse::<Level>().is_err())
        {
            bail!(
                "{}: the curves table holds an unknown level `{unknown}`",
                self.sweep.display()
            );
        }
        Ok(cells)
    }

    /// Panel `f`: a curve per value of `--by` that has data, in the sweep's order, and the
    /// level's references where every curve is on one level and the metric is steps.
    fn panel(
        &self,
        loaded: &Loaded,
        f: usize,
        facet_value: &str,
        by_values: &[String],
        cells: &Cells,
        table: &mut Table,
    ) -> Panel {
        let title = match &self.facet {
            Some(facet) => format!("{facet} = {facet_value}"),
            None => loaded.sweep.name.clone(),
        };
        let curves = by_values
            .iter()
            .enumerate()
            .filter_map(|(b, label)| {
                let cell = cells.curves.get(&(f, b))?;
                let (points, value) = cell.points_and_final();
                table.row(&title, label, &value, points.clone());
                let (color, bold) = if paper_colours(&self.by, by_values) {
                    variant_style(label)
                } else {
                    (PALETTE[b % PALETTE.len()], false)
                };
                Some(Curve {
                    label: label.clone(),
                    color,
                    bold,
                    points,
                })
            })
            .collect();
        let one_level = match cells.levels.get(&f) {
            Some(levels) if levels.len() == 1 => levels.first().and_then(|l| l.parse::<Level>().ok()),
            _ => None,
        };
        let refs = match (self.metric, one_level) {
            (Metric::StepsToGoal, Some(level)) => references(level),
            _ => Vec::new(),
        };
        Panel {
            title,
            x_label: "environment steps".to_owned(),
            y_label: self.metric.label().to_owned(),
            curves,
            references: refs,
            marks: Vec::new(),
        }
    }

    /// Where `plot` draws without `--output-dir`: `plots/` in the profile's figures folder.
    pub fn default_folder(grouped: &Grouped) -> PathBuf {
        super::figures_folder(&grouped.source, grouped.profile.as_deref()).join("plots")
    }

    /// The file stem of this analysis's figure in `folder`.
    fn stem(&self, folder: &Path, grouped: &Grouped) -> PathBuf {
        let mut name = format!("{}-by-{}", grouped.sweep, self.by);
        if let Some(facet) = &self.facet {
            name.push_str(&format!("-per-{facet}"));
        }
        if self.metric == Metric::Success {
            name.push_str("-success");
        }
        folder.join(name)
    }

    /// Draws the figure (SVG, PNG) and its CSV of final values into `folder`; returns the
    /// files written.
    pub fn draw(&self, grouped: &Grouped, folder: &Path) -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(folder).with_context(|| format!("creating {}", folder.display()))?;
        let stem = self.stem(folder, grouped);
        let size = panels_size(grouped.panels.len());
        save(&stem, &grouped.caption, &Content::Panels(&grouped.panels), size)?;
        let csv = csv_text(grouped.table.to_frame()?)?;
        crate::atomic::replace_file(&stem.with_extension("csv"), |file| {
            Ok(std::io::Write::write_all(file, csv.as_bytes())?)
        })?;
        Ok(["png", "svg", "csv"]
            .iter()
            .map(|e| stem.with_extension(e))
            .collect())
    }
}

/// Whether a `--by` axis's curves take the paper's colours (red alone, green with the
/// teacher, bold where the goal shows): a channels axis whose values are variants the colours
/// tell apart. Otherwise (`[LAT, AT]` would draw two identical lines) the palette's.
fn paper_colours(by: &str, values: &[String]) -> bool {
    let styles: Vec<_> = values.iter().map(|v| variant_style(v)).collect();
    by == "channels"
        && values.iter().all(|v| v.parse::<crate::world::Channels>().is_ok())
        && styles.iter().enumerate().all(|(i, s)| !styles[..i].contains(s))
}

/// Colours of curves that are not the paper's variants, told apart at a glance.
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// One curve's samples per job, and how far each job's training goes.
#[derive(Default)]
struct Cell {
    jobs: PerSeed,
    extents: BTreeMap<String, f64>,
}

impl Cell {
    /// The curve's binned points, and its final value: per job the weighted mean over the
    /// last 10% of that job's own training (jobs of different lengths may share a curve).
    fn points_and_final(&self) -> (Vec<(f64, f64, f64, f64)>, FinalValue) {
        let extent = self.extents.values().copied().fold(0.0, f64::max);
        let (points, _) = curve_points(&self.jobs, Some(extent));
        let finals = self
            .jobs
            .iter()
            .filter_map(|(job, samples)| {
                let end = self.extents[job];
                weighted_mean(samples.iter().filter(|p| p.0 >= 0.9 * end).map(|p| (p.1, p.2)))
            })
            .collect();
        (points, FinalValue::of(finals))
    }
}

/// The curves table sorted into (facet index, curve index) cells, and each panel's levels.
#[derive(Default)]
struct Cells {
    curves: BTreeMap<(usize, usize), Cell>,
    levels: BTreeMap<usize, BTreeSet<String>>,
}

fn position(values: &[String], value: &str) -> Option<usize> {
    values.iter().position(|v| v == value)
}

/// The values of `axis` in the sweep's order (the order of its jobs); an error naming the
/// sweep's axes where it has no such axis.
fn axis_values(loaded: &Loaded, axis: &str) -> Result<Vec<String>> {
    let sweep = &loaded.sweep;
    if !sweep.axes.iter().any(|a| a == axis) {
        bail!(
            "{} has no axis `{axis}`; its axes are: {}",
            sweep.path.display(),
            if sweep.axes.is_empty() {
                "none".to_owned()
            } else {
                sweep.axes.join(", ")
            }
        );
    }
    let mut values: Vec<String> = Vec::new();
    for job in &sweep.jobs {
        if let Some((_, value)) = job.labels.iter().find(|(a, _)| a == axis)
            && !values.contains(value)
        {
            values.push(value.clone());
        }
    }
    Ok(values)
}

/// The sweep's axes other than `named` that take more than one value, with their values.
fn pooled_axes(loaded: &Loaded, named: &[Option<&String>]) -> Vec<(String, Vec<String>)> {
    loaded
        .sweep
        .axes
        .iter()
        .filter(|axis| !named.contains(&Some(axis)))
        .filter_map(|axis| {
            let values = axis_values(loaded, axis).ok()?;
            (values.len() > 1).then(|| (axis.clone(), values))
        })
        .collect()
}

/// The training steps before each (job, stage): the steps of the job's earlier learning
/// stages.
fn stage_offsets(loaded: &Loaded) -> BTreeMap<(String, usize), f64> {
    let mut offsets = BTreeMap::new();
    for job in &loaded.sweep.jobs {
        let mut before = 0.0;
        for (k, stage) in job.config.curriculum.iter().enumerate() {
            offsets.insert((job.id.clone(), k), before);
            if stage.learn {
                before += stage.steps as f64;
            }
        }
    }
    offsets
}

/// The difference between two curves' final values (`curve` minus `versus`), with its 95%
/// percentile-bootstrap interval (each side's jobs resampled on their own; none, NaN, where a
/// side has one job).
#[derive(Clone, Debug)]
pub struct Difference {
    pub panel: String,
    pub curve: String,
    pub versus: String,
    pub mean: f64,
    pub ci_low: f64,
    pub ci_high: f64,
}

/// Within each panel, every curve against each one before it.
pub fn differences(table: &Table) -> Vec<Difference> {
    let mut out = Vec::new();
    for (i, row) in table.0.iter().enumerate() {
        for earlier in table.0[..i].iter().filter(|r| r.panel == row.panel) {
            let (mean, ci_low, ci_high) = difference(&row.value, &earlier.value);
            out.push(Difference {
                panel: row.panel.clone(),
                curve: row.curve.clone(),
                versus: earlier.curve.clone(),
                mean,
                ci_low,
                ci_high,
            });
        }
    }
    out
}

fn difference(a: &FinalValue, b: &FinalValue) -> (f64, f64, f64) {
    let (xs, ys) = (&a.per_seed, &b.per_seed);
    if xs.is_empty() || ys.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    // One job on a side: a difference, but no interval over seeds.
    if xs.len() < 2 || ys.len() < 2 {
        return (a.mean - b.mean, f64::NAN, f64::NAN);
    }
    // A fixed stream per pair of sizes, so a table always reads the same.
    let mut rng = Rng::derive(0, "difference", (xs.len() * 1000 + ys.len()) as u64);
    let mut resample = |v: &[f64]| (0..v.len()).map(|_| v[rng.below(v.len())]).sum::<f64>() / v.len() as f64;
    let mut diffs: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| resample(xs) - resample(ys))
        .collect();
    diffs.sort_by(f64::total_cmp);
    let quantile = |q: f64| diffs[(q * (BOOTSTRAP_RESAMPLES - 1) as f64).round() as usize];
    (a.mean - b.mean, quantile(0.025), quantile(0.975))
}

/// The table `table` prints, as CSV: a row per curve's final value (`kind` final), then a
/// row per difference (`kind` difference, `versus` the curve subtracted; no seed count).
pub fn table_csv(table: &Table, differences: &[Difference]) -> Result<String> {
    use polars::prelude::*;
    let finals = table.0.iter().map(|r| {
        let interval = r.value.seeds >= 2;
        Difference {
            panel: r.panel.clone(),
            curve: r.curve.clone(),
            versus: String::new(),
            mean: r.value.mean,
            ci_low: if interval { r.value.ci_low } else { f64::NAN },
            ci_high: if interval { r.value.ci_high } else { f64::NAN },
        }
    });
    let rows: Vec<(Difference, Option<u32>)> = finals
        .zip(table.0.iter().map(|r| Some(r.value.seeds as u32)))
        .chain(differences.iter().map(|d| (d.clone(), None)))
        .collect();
    let text = |name: &str, value: fn(&Difference) -> &str| {
        Column::new(name.into(), rows.iter().map(|r| value(&r.0)).collect::<Vec<_>>())
    };
    let number = |name: &str, value: fn(&Difference) -> f64| {
        Column::new(name.into(), rows.iter().map(|r| value(&r.0)).collect::<Vec<_>>())
    };
    let columns = vec![
        text("panel", |r| &r.panel),
        Column::new(
            "kind".into(),
            rows.iter()
                .map(|r| if r.1.is_some() { "final" } else { "difference" })
                .collect::<Vec<_>>(),
        ),
        text("curve", |r| &r.curve),
        text("versus", |r| &r.versus),
        Column::new("seeds".into(), rows.iter().map(|r| r.1).collect::<Vec<_>>()),
        number("mean", |r| r.mean),
        number("ci_low", |r| r.ci_low),
        number("ci_high", |r| r.ci_high),
    ];
    csv_text(DataFrame::new(rows.len(), columns)?)
}
