//! `obslearn report --figure N`: the paper's figures, drawn from the collected tables.
//!
//! Every curve is the mean over seeds of steps to goal, binned by environment steps, with a
//! band of the 95% bootstrap interval over seeds; reference lines come from `obslearn
//! reference`. A CSV beside each figure gives the final value of every curve (mean over the
//! last 10% of training, then over seeds: mean, min, max, bootstrap interval, IQM).

pub mod by_axis;
pub mod compare;
pub mod diff;
pub mod exact;
pub mod figures;
pub mod layout_figure;
pub mod page;
pub mod plot;
pub mod stats;
pub mod verify;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use plotters::style::RGBColor;
use polars::prelude::*;

use crate::results::{CURVE_BINS, column_f64};
use crate::sweep::collect::gather;
use crate::sweep::load_sweep;
use crate::sweep::spec::Sweep;
use crate::world::reference::reference;
use crate::world::{Channels, Layout, Level};
use layout_figure::{draw_key, draw_layout};
use plot::{Bar, BarGroup, Curve, Panel};

/// Simulated episodes of the random policy behind a success-rate figure's chance line.
const CHANCE_EPISODES: usize = 2000;

/// Bins along the x axis of a curve.
const BINS: usize = 40;

/// The masking figure's panel, and the table's row group for the evaluation before it.
pub const MASKING_STAGE: &str = "masking stage (p = 0.25 / 0.5 / 0.75 / 1.0 by quarters)";
pub const MASKING_BEFORE: &str = "before masking (last evaluation of the stage before)";
/// The transfer table's rows of behaviour on rooms9 (not drawn).
pub const TRANSFER_BEHAVIOUR: &str = "rooms9 behaviour";

/// A figure of the paper: what `obslearn report --figure ID` draws, from which sweep and how,
/// and the checks of its findings that `obslearn verify` runs. Adding a figure: a file in
/// `figures/` and a line here.
pub struct Figure {
    pub id: &'static str,
    /// What it shows, in a line (the results page's heading).
    pub shows: &'static str,
    /// The sweep it is drawn from; figure 1 is drawn from the layouts.
    pub sweep: Option<&'static str>,
    /// Its table of final values, drawn when the input has a stem (`figures/`).
    pub table: Option<fn(&figures::Input) -> Result<Table>>,
    pub checks: Option<verify::Checks>,
}

pub const FIGURES: [Figure; 8] = [
    Figure {
        id: "1",
        shows: "the layouts of levels 0, 1, 2, 3 and rooms9 (walls, goal sites, the spawn room in blue)",
        sweep: None,
        table: None,
        checks: None,
    },
    Figure {
        id: "2",
        shows: "global view, level 1: LA and LAG alone (red) against LAT and LAGT with the teacher (green), feed-forward and LSTM-32",
        sweep: Some("sweeps/global_view.yaml"),
        table: Some(figures::global_view::table),
        checks: Some(figures::global_view::checks),
    },
    Figure {
        id: "3",
        shows: "global view, LSTM-32, levels 2 and 3: the curriculum against learning from scratch (blue)",
        sweep: Some("sweeps/curriculum.yaml"),
        table: Some(figures::curriculum::table),
        checks: Some(figures::curriculum::checks),
    },
    Figure {
        id: "4",
        shows: "local view, levels 0-3 of the curriculum, the four variants",
        sweep: Some("sweeps/local_view.yaml"),
        table: Some(figures::local_view::table),
        checks: Some(figures::local_view::checks),
    },
    Figure {
        id: "transfer",
        shows: "zero-shot success on rooms9, the teacher shown and hidden",
        sweep: Some("sweeps/transfer_rooms9.yaml"),
        table: Some(figures::transfer::table),
        checks: Some(figures::transfer::checks),
    },
    Figure {
        id: "masking",
        shows: "success with the teacher shown and masked during the masking stage",
        sweep: Some("sweeps/teacher_masking.yaml"),
        table: Some(figures::masking::table),
        checks: Some(figures::masking::checks),
    },
    Figure {
        id: "opposite",
        shows: "a teacher that walks to the opposite goal against the ordinary one and none",
        sweep: Some("sweeps/opposite_teacher.yaml"),
        table: Some(figures::opposite::table),
        checks: Some(figures::opposite::checks),
    },
    // The same sweep as figure 4; its numbers are in the local-view checks.
    Figure {
        id: "behaviour",
        shows: "behaviour at the end of the local-view curriculum (level 3): where the learner goes, how it follows the teacher",
        sweep: Some("sweeps/local_view.yaml"),
        table: Some(figures::behaviour::table),
        checks: None,
    },
];

/// The figures' ids, in order.
pub fn figure_ids() -> impl Iterator<Item = &'static str> {
    FIGURES.iter().map(|f| f.id)
}

/// The sweep each figure is drawn from.
pub fn default_sweep(figure: &str) -> Option<&'static str> {
    FIGURES.iter().find(|f| f.id == figure)?.sweep
}

const RED: RGBColor = RGBColor(200, 30, 30);
const GREEN: RGBColor = RGBColor(20, 150, 50);
const BLUE: RGBColor = RGBColor(30, 80, 200);
const LIGHT_BLUE: RGBColor = RGBColor(110, 170, 240);
const PURPLE: RGBColor = RGBColor(140, 60, 170);

/// `color` lightened, for the bar of a condition without the teacher (masked) beside its own.
fn tint(color: RGBColor) -> RGBColor {
    let light = |c: u8| c + ((255 - c) as f32 * 0.55) as u8;
    RGBColor(light(color.0), light(color.1), light(color.2))
}

/// The paper's colours: red alone, green with the teacher; bold where the goal shows. A label
/// that names no variant (a sweep whose channels axis has other values) is drawn grey rather
/// than passed off as one.
fn variant_style(channels: &str) -> (RGBColor, bool) {
    match channels.parse::<Channels>() {
        Ok(c) => (if c.shows_teacher() { GREEN } else { RED }, c.shows_goal()),
        Err(_) => (plot::GREY, false),
    }
}

fn column_strings(df: &DataFrame, name: &str) -> Result<Vec<String>> {
    let s = df
        .column(name)
        .map_err(|_| anyhow::anyhow!("the table has no column `{name}`"))?
        .as_materialized_series()
        .cast(&DataType::String)?;
    let ca = s.str()?;
    Ok((0..ca.len())
        .map(|i| ca.get(i).unwrap_or("").to_owned())
        .collect())
}

/// The columns `names` of `df` as text, in that order.
fn string_columns<const N: usize>(df: &DataFrame, names: [&str; N]) -> Result<[Vec<String>; N]> {
    let mut columns = Vec::with_capacity(N);
    for name in names {
        columns.push(column_strings(df, name)?);
    }
    Ok(columns.try_into().expect("N columns"))
}

/// One curve's `(x, y, weight)` samples per seed.
type PerSeed = BTreeMap<String, Vec<(f64, f64, f64)>>;

/// Samples `(x, y, weight)` per curve and seed, and the extent of x (the stage's steps for
/// episode curves; for evaluation points, none: the largest x).
#[derive(Default)]
struct Samples {
    curves: BTreeMap<String, PerSeed>,
    x_extent: Option<f64>,
}

impl Samples {
    fn push(&mut self, curve: &str, seed: &str, (x, y, weight): (f64, f64, f64)) {
        self.curves
            .entry(curve.to_owned())
            .or_default()
            .entry(seed.to_owned())
            .or_default()
            .push((x, y, weight));
    }
}

/// Final value of a curve: per seed the mean over the last 10% of x, then statistics over
/// the seeds.
#[derive(Clone, Debug)]
pub struct FinalValue {
    pub seeds: usize,
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    /// 95% percentile-bootstrap interval of the mean over seeds (`BOOTSTRAP_RESAMPLES`
    /// resamples, a fixed stream, so a table always reads the same).
    pub ci_low: f64,
    pub ci_high: f64,
    /// Interquartile mean: the mean of the seeds left after dropping a quarter at each end.
    pub iqm: f64,
    /// Each seed's final value, in seed order.
    pub per_seed: Vec<f64>,
}

pub const BOOTSTRAP_RESAMPLES: usize = 2000;

impl FinalValue {
    pub fn of(per_seed: Vec<f64>) -> Self {
        if per_seed.is_empty() {
            return Self {
                seeds: 0,
                mean: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
                ci_low: f64::NAN,
                ci_high: f64::NAN,
                iqm: f64::NAN,
                per_seed,
            };
        }
        let (mean, min, max) = spread(&per_seed);
        let n = per_seed.len();
        let mut rng = crate::world::Rng::derive(0, "bootstrap", n as u64);
        let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
            .map(|_| (0..n).map(|_| per_seed[rng.below(n)]).sum::<f64>() / n as f64)
            .collect();
        means.sort_by(f64::total_cmp);
        let quantile = |q: f64| means[((q * (BOOTSTRAP_RESAMPLES - 1) as f64).round()) as usize];
        let mut sorted = per_seed.clone();
        sorted.sort_by(f64::total_cmp);
        let kept = &sorted[n / 4..n - n / 4];
        Self {
            seeds: n,
            mean,
            min,
            max,
            ci_low: quantile(0.025),
            ci_high: quantile(0.975),
            iqm: kept.iter().sum::<f64>() / kept.len() as f64,
            per_seed,
        }
    }

    /// Sample standard deviation over seeds (0 for one seed).
    pub fn std(&self) -> f64 {
        let n = self.per_seed.len();
        if n < 2 {
            return 0.0;
        }
        let var = self.per_seed.iter().map(|v| (v - self.mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        var.sqrt()
    }
}

fn spread(values: &[f64]) -> (f64, f64, f64) {
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (mean, min, max)
}

/// Weighted mean of `(value, weight)` pairs; None when they weigh nothing.
fn weighted_mean(pairs: impl Iterator<Item = (f64, f64)>) -> Option<f64> {
    let (sum, weight) = pairs.fold((0.0, 0.0), |(s, w), (y, v)| (s + y * v, w + v));
    (weight > 0.0).then(|| sum / weight)
}

/// Bins each seed's samples by x (weighted), then takes the mean over seeds per bin and its 95%
/// bootstrap interval.
/// The final value of a seed is the weighted mean of its samples in the last 10% of x.
fn curve_points(per_seed: &PerSeed, x_extent: Option<f64>) -> (Vec<(f64, f64, f64, f64)>, FinalValue) {
    let x_max = x_extent.unwrap_or_else(|| per_seed.values().flatten().map(|p| p.0).fold(1.0, f64::max));
    let width = x_max / BINS as f64;
    let binned: Vec<Vec<Option<f64>>> = per_seed
        .values()
        .map(|samples| {
            (0..BINS)
                .map(|b| {
                    weighted_mean(
                        samples
                            .iter()
                            .filter(|p| ((p.0 / width) as usize).min(BINS - 1) == b)
                            .map(|p| (p.1, p.2)),
                    )
                })
                .collect()
        })
        .collect();
    let points = (0..BINS)
        .filter_map(|b| {
            let ys: Vec<f64> = binned.iter().filter_map(|seed| seed[b]).collect();
            (!ys.is_empty()).then(|| {
                let v = FinalValue::of(ys);
                ((b as f64 + 0.5) * width, v.mean, v.ci_low, v.ci_high)
            })
        })
        .collect();
    let finals: Vec<f64> = per_seed
        .values()
        .filter_map(|samples| {
            weighted_mean(samples.iter().filter(|p| p.0 >= 0.9 * x_max).map(|p| (p.1, p.2)))
        })
        .collect();
    (points, FinalValue::of(finals))
}

/// One curve's final value and its binned points (x, mean, and the 95% interval over seeds).
#[derive(Clone, Debug)]
pub struct CurveSummary {
    pub panel: String,
    pub curve: String,
    pub value: FinalValue,
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// Every curve of a figure: what its CSV holds, and what `obslearn verify` checks.
#[derive(Default)]
pub struct Table(pub Vec<CurveSummary>);

impl Table {
    fn row(&mut self, panel: &str, curve: &str, value: &FinalValue, points: Vec<(f64, f64, f64, f64)>) {
        self.0.push(CurveSummary {
            panel: panel.to_owned(),
            curve: curve.to_owned(),
            value: value.clone(),
            points,
        });
    }

    /// The curve `curve` of panel `panel`.
    pub fn get(&self, panel: &str, curve: &str) -> Option<&CurveSummary> {
        self.0.iter().find(|r| r.panel == panel && r.curve == curve)
    }

    fn to_frame(&self) -> Result<DataFrame> {
        let rows = &self.0;
        let text = |name: &str, value: fn(&CurveSummary) -> &str| {
            Column::new(name.into(), rows.iter().map(value).collect::<Vec<_>>())
        };
        let number = |name: &str, value: fn(&FinalValue) -> f64| {
            Column::new(
                name.into(),
                rows.iter().map(|r| value(&r.value)).collect::<Vec<_>>(),
            )
        };
        let columns = vec![
            text("panel", |r| &r.panel),
            text("curve", |r| &r.curve),
            Column::new(
                "seeds".into(),
                rows.iter().map(|r| r.value.seeds as u32).collect::<Vec<_>>(),
            ),
            number("final_mean", |v| v.mean),
            number("final_min", |v| v.min),
            number("final_max", |v| v.max),
            number("final_ci_low", |v| v.ci_low),
            number("final_ci_high", |v| v.ci_high),
            number("final_iqm", |v| v.iqm),
        ];
        Ok(DataFrame::new(rows.len(), columns)?)
    }
}

/// `frame` as CSV text, floats to three decimals (labels with commas are quoted).
fn csv_text(mut frame: DataFrame) -> Result<String> {
    let mut out = Vec::new();
    CsvWriter::new(&mut out)
        .with_float_precision(Some(3))
        .finish(&mut frame)?;
    Ok(String::from_utf8(out)?)
}

/// A panel's reference lines: the oracle and the best blind tour, or its bound where the exact
/// tour is out of reach (a large map; rooms9, which no panel of the paper's figures shows).
fn references(level: Level) -> Vec<(String, f64)> {
    let r = reference(level);
    let mut out = vec![("oracle".to_owned(), r.oracle)];
    match (r.blind_tour, r.blind_tour_at_most) {
        (Some(tour), _) => out.push(("blind tour".to_owned(), tour)),
        (None, Some(bound)) => out.push(("blind tour, at most".to_owned(), bound)),
        (None, None) => {}
    }
    out
}

/// Turns samples into a panel; `style` gives each curve's colour and weight.
fn panel(
    title: String,
    x_label: &str,
    y_label: &str,
    samples: &Samples,
    refs: Vec<(String, f64)>,
    style: &dyn Fn(&str) -> (RGBColor, bool),
    table: &mut Table,
) -> Panel {
    // In the paper's order of variants (LA, LAG, LAT, LAGT), each variant's curves together.
    let mut labelled: Vec<(&String, &PerSeed)> = samples.curves.iter().collect();
    labelled.sort_by_key(|(label, _)| {
        let variant = label.split(' ').next().unwrap_or("");
        (
            variant.parse::<Channels>().map_or(9, Channels::paper_order),
            label.as_str(),
        )
    });
    let curves = labelled
        .into_iter()
        .map(|(label, per_seed)| {
            let (points, fin) = curve_points(per_seed, samples.x_extent);
            table.row(&title, label, &fin, points.clone());
            let (color, bold) = style(label);
            Curve {
                label: label.clone(),
                color,
                bold,
                points,
            }
        })
        .collect();
    Panel {
        title,
        x_label: x_label.to_owned(),
        y_label: y_label.to_owned(),
        curves,
        references: refs,
        marks: Vec::new(),
    }
}

/// Where the results a figure or a check is drawn from.
#[derive(Clone, Debug)]
pub enum Source {
    /// The jobs under a runs folder (`obslearn sweep --runs-dir`), collected now.
    Runs(PathBuf),
    /// Results shipped in the repository: `DIR/<profile>/<sweep>.{curves,evaluations}.parquet`
    /// and `<sweep>.manifest.json` (`obslearn collect --publish`).
    Shipped(PathBuf),
}

impl Source {
    /// A runs folder when one is named, else the shipped results.
    pub fn new(runs_dir: Option<&Path>, results_dir: &Path) -> Self {
        match runs_dir {
            Some(runs) => Source::Runs(runs.to_owned()),
            None => Source::Shipped(results_dir.to_owned()),
        }
    }

    pub fn describe(&self) -> String {
        match self {
            Source::Runs(dir) => format!("the runs under {}", dir.display()),
            Source::Shipped(dir) => format!("the shipped results under {}", dir.display()),
        }
    }
}

/// The profile `report` and `verify` read when none is named: the paper's, where the shipped
/// results hold every sweep of the paper's figures at it; otherwise (and for your own runs,
/// which `obslearn sweep` trains at its default) each sweep's `default_profile`.
pub fn default_profile(source: &Source) -> Option<&'static str> {
    let Source::Shipped(dir) = source else {
        return None;
    };
    let every_sweep_shipped = FIGURES.iter().filter_map(|f| f.sweep).all(|sweep| {
        let stem = Path::new(sweep).file_stem().unwrap_or_default().to_string_lossy();
        dir.join("paper").join(format!("{stem}.manifest.json")).is_file()
    });
    every_sweep_shipped.then_some("paper")
}

/// The folder a figure of `profile` from `source` is drawn into when no `--output-dir` is
/// given, so that one profile's or source's figures never overwrite another's committed ones:
/// the shipped paper results' figures in `reports/`, another profile's in `reports/<profile>/`,
/// those of your own runs in `reports/runs/<profile>/`. Figure 1 (the layouts, the same at
/// every profile) goes where `profile` says, `reports/` without one.
pub fn figures_folder(source: &Source, profile: Option<&str>) -> PathBuf {
    let reports = PathBuf::from("reports");
    match (source, profile) {
        (Source::Shipped(_), None | Some("paper")) => reports,
        (Source::Shipped(_), Some(profile)) => reports.join(profile),
        (Source::Runs(_), profile) => reports.join("runs").join(profile.unwrap_or("default")),
    }
}

/// The profile a figure is drawn at: `profile` where one is named, else its sweep's default.
pub fn profile_of(figure: &str, sweep_file: Option<&Path>, profile: Option<&str>) -> Result<Option<String>> {
    if let Some(profile) = profile {
        return Ok(Some(profile.to_owned()));
    }
    let Some(file) = sweep_file.or(default_sweep(figure).map(Path::new)) else {
        return Ok(None);
    };
    Ok(load_sweep(file, None)?.profile)
}

/// A sweep's tables as the reports use them.
pub struct Loaded {
    /// Episodes binned per job and stage (`results::curves_frame`).
    pub curves: DataFrame,
    pub evaluations: DataFrame,
    /// Jobs of the sweep, and how many of them are done.
    pub jobs: usize,
    pub jobs_done: usize,
    /// The sweep's resolved jobs (their stages and evaluation settings).
    pub sweep: Sweep,
    /// What a reader of the figure should know about its data (jobs not done, another
    /// numerics version), for the command to print.
    pub notes: Vec<String>,
}

/// The tables of `sweep_file` under `profile`, from `source`: only the jobs of `seeds` where it
/// names any (a piece of the sweep).
pub fn load(sweep_file: &Path, source: &Source, profile: Option<&str>, seeds: &[u64]) -> Result<Loaded> {
    let whole = load_sweep(sweep_file, profile)?;
    let mut sweep = whole.clone();
    if !seeds.is_empty() {
        sweep.retain_seeds(seeds)?;
    }
    let profile_note = sweep
        .profile
        .as_deref()
        .map(|p| format!(" --profile {p}"))
        .unwrap_or_default();
    let mut loaded = match source {
        Source::Runs(runs_dir) => {
            let collected = gather(&sweep, runs_dir)?;
            Loaded {
                curves: collected.curves,
                evaluations: collected.evaluations,
                jobs: sweep.jobs.len(),
                jobs_done: sweep.jobs.len() - collected.incomplete.len(),
                sweep,
                notes: Vec::new(),
            }
        }
        Source::Shipped(dir) => {
            // Read as the whole sweep's (the tables hold every seed), then cut to the piece.
            let shipped = crate::shipped::read(dir, &whole)?;
            let (curves, evaluations) = (
                of_seeds(shipped.curves, seeds)?,
                of_seeds(shipped.evaluations, seeds)?,
            );
            let jobs_done = if seeds.is_empty() {
                shipped.jobs_done
            } else {
                evaluations.column("job_id")?.n_unique()?
            };
            Loaded {
                curves,
                evaluations,
                jobs: sweep.jobs.len(),
                jobs_done,
                sweep,
                notes: shipped.notes,
            }
        }
    };
    if loaded.curves.height() == 0 && loaded.evaluations.height() == 0 {
        bail!(
            "{} (profile {}) has no results in {}; run:\n  obslearn sweep {}{profile_note}\nthen draw from your runs with --runs-dir runs",
            sweep_file.display(),
            loaded.sweep.profile.as_deref().unwrap_or("none"),
            source.describe(),
            sweep_file.display(),
        );
    }
    if loaded.jobs_done < loaded.jobs {
        loaded.notes.push(format!(
            "{} of {} jobs of {} are not done; using what there is",
            loaded.jobs - loaded.jobs_done,
            loaded.jobs,
            loaded.sweep.name
        ));
    }
    Ok(loaded)
}

/// The rows of `frame` whose `seed` is one of `seeds`; all of them where `seeds` is empty.
fn of_seeds(frame: DataFrame, seeds: &[u64]) -> Result<DataFrame> {
    if seeds.is_empty() {
        return Ok(frame);
    }
    let wanted: Vec<String> = seeds.iter().map(u64::to_string).collect();
    let keep: BooleanChunked = (frame.column("seed")?.str()?.iter())
        .map(|seed| seed.is_some_and(|s| wanted.iter().any(|w| w == s)))
        .collect();
    Ok(frame.filter(&keep)?)
}

const FIGURE_1_LEVELS: [Level; 5] = [Level::L0, Level::L1, Level::L2, Level::L3, Level::ROOMS9];

/// The strip under figure 1's levels that holds the key to its colours.
const KEY_HEIGHT: u32 = 36;

fn draw_levels<DB: plotters::prelude::DrawingBackend>(
    root: plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    use plotters::prelude::*;
    let e = |e| anyhow::anyhow!("drawing: {e:?}");
    root.fill(&WHITE).map_err(e)?;
    let height = root.dim_in_pixel().1;
    let (levels, key) = root.split_vertically(height - KEY_HEIGHT);
    draw_key(&key, (10, 10))?;
    for (area, level) in levels.split_evenly((1, 5)).iter().zip(FIGURE_1_LEVELS) {
        let (title, body) = area.split_vertically(30);
        title
            .draw_text(
                &match level {
                    Level::ROOMS9 => "rooms9 (19x19, drawn smaller)".to_owned(),
                    level => format!("level {level}"),
                },
                &("sans-serif", 18).into_text_style(&title),
                (80, 6),
            )
            .map_err(e)?;
        draw_layout(&Layout::new(level), &body.margin(4, 4, 4, 4))?;
    }
    root.present().map_err(e)
}

fn figure_1(stem: &Path) -> Result<String> {
    use plotters::prelude::*;
    plot::use_bundled_font();
    let size = (5 * 240, 270 + KEY_HEIGHT);
    draw_levels(SVGBackend::new(&stem.with_extension("svg"), size).into_drawing_area())?;
    plot::png_from_svg(stem)?;
    let layouts = FIGURE_1_LEVELS.map(Layout::new);
    let references = FIGURE_1_LEVELS.map(reference);
    let count = |name: &str, value: fn(&Layout) -> usize| {
        Column::new(
            name.into(),
            layouts.iter().map(|l| value(l) as u32).collect::<Vec<_>>(),
        )
    };
    let columns = vec![
        Column::new("level".into(), FIGURE_1_LEVELS.map(|l| l.to_string()).to_vec()),
        Column::new(
            "canvas".into(),
            layouts
                .iter()
                .map(|l| format!("{}x{}", l.height, l.width))
                .collect::<Vec<_>>(),
        ),
        count("goal_sites", |l| l.goal_sites.len()),
        count("doors", |l| l.doors.len()),
        Column::new(
            "oracle".into(),
            references.iter().map(|r| r.oracle).collect::<Vec<_>>(),
        ),
        Column::new(
            "blind_tour".into(),
            references.iter().map(|r| r.blind_tour).collect::<Vec<_>>(),
        ),
    ];
    csv_text(DataFrame::new(FIGURE_1_LEVELS.len(), columns)?)
}

/// Episode curves from the curves table: `curve` names the curve of a row, `panel_of` its
/// panel (None: skip the row). x is the step within the stage (every figure drawn against
/// training steps has a single stage).
fn episode_panels(
    curves: &DataFrame,
    panel_of: &dyn Fn(usize) -> Option<(String, Level)>,
    curve: &dyn Fn(usize) -> String,
    style: &dyn Fn(&str) -> (RGBColor, bool),
    table: &mut Table,
) -> Result<Vec<Panel>> {
    let seeds = column_strings(curves, "seed")?;
    let (bins, stage_steps) = (column_f64(curves, "bin")?, column_f64(curves, "stage_steps")?);
    let (ys, weights) = (column_f64(curves, "mean_steps")?, column_f64(curves, "episodes")?);
    // Panels in the order they first appear (the sweep's job order: feed-forward before LSTM,
    // level 0 before level 1).
    let mut by_panel: Vec<(String, Level, Samples)> = Vec::new();
    for i in 0..curves.height() {
        if let Some((name, level)) = panel_of(i) {
            let k = by_panel.iter().position(|p| p.0 == name).unwrap_or_else(|| {
                by_panel.push((name, level, Samples::default()));
                by_panel.len() - 1
            });
            let samples = &mut by_panel[k].2;
            samples.x_extent = Some(samples.x_extent.unwrap_or(0.0).max(stage_steps[i]));
            let x = (bins[i] + 0.5) * stage_steps[i] / CURVE_BINS as f64;
            samples.push(&curve(i), &seeds[i], (x, ys[i], weights[i]));
        }
    }
    Ok(by_panel
        .into_iter()
        .map(|(name, level, samples)| {
            panel(
                name,
                "environment steps",
                "steps to goal",
                &samples,
                references(level),
                style,
                table,
            )
        })
        .collect())
}

/// (variant, teacher shown) keys in the paper's order of variants, the teacher shown first.
fn in_paper_order<V>(map: &BTreeMap<(String, String), V>) -> Vec<&(String, String)> {
    let mut keys: Vec<&(String, String)> = map.keys().collect();
    keys.sort_by_key(|(c, s)| {
        (
            c.parse::<Channels>().map_or(9, Channels::paper_order),
            s != "true",
        )
    });
    keys
}

/// Adds `bar` to the last group if it is `group`'s, else starts that group (keys arrive
/// grouped, `in_paper_order`).
fn push_grouped(groups: &mut Vec<BarGroup>, group: &str, bar: Bar) {
    match groups.last_mut() {
        Some(last) if last.label == group => last.bars.push(bar),
        _ => groups.push(BarGroup {
            label: group.to_owned(),
            bars: vec![bar],
        }),
    }
}

/// Draws one figure into `reports_dir`; returns the files written and the notes on its data.
pub fn draw_figure(
    figure: &str,
    sweep_file: Option<&Path>,
    source: &Source,
    reports_dir: &Path,
    profile: Option<&str>,
) -> Result<(Vec<PathBuf>, Vec<String>)> {
    std::fs::create_dir_all(reports_dir).with_context(|| format!("creating {}", reports_dir.display()))?;
    let stem = reports_dir.join(format!("figure-{figure}"));
    let (csv, notes) = if figure == "1" {
        (figure_1(&stem)?, Vec::new())
    } else {
        let (table, notes) = figure_table(figure, sweep_file, source, profile, &[], Some(&stem))?;
        (csv_text(table.to_frame()?)?, notes)
    };
    crate::atomic::replace_file(&stem.with_extension("csv"), |file| {
        Ok(std::io::Write::write_all(file, csv.as_bytes())?)
    })?;
    let files = ["png", "svg", "csv"]
        .iter()
        .map(|e| stem.with_extension(e))
        .collect();
    Ok((files, notes))
}

/// The curves of a data figure (2, 3, 4, transfer, masking, opposite, behaviour) from the
/// collected tables of `sweep_file` (the figure's own sweep if `None`); drawn to `stem`.png
/// and .svg when a stem is given. Also the notes on the data it was drawn from.
pub fn figure_table(
    figure: &str,
    sweep_file: Option<&Path>,
    source: &Source,
    profile: Option<&str>,
    seeds: &[u64],
    stem: Option<&Path>,
) -> Result<(Table, Vec<String>)> {
    let Some(entry) = FIGURES.iter().find(|f| f.id == figure) else {
        bail!(
            "no figure `{figure}`; the figures are {}",
            figure_ids().collect::<Vec<_>>().join(", ")
        );
    };
    let (Some(table), Some(own)) = (entry.table, entry.sweep) else {
        bail!("figure {figure} is drawn from the layouts, not from results");
    };
    let input = figures::Input {
        sweep_file: sweep_file.unwrap_or(Path::new(own)),
        source,
        profile,
        seeds,
        stem,
        notes: Default::default(),
    };
    let table = table(&input)?;
    Ok((table, input.notes.into_inner()))
}
