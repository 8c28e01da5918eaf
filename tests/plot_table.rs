//! `obslearn plot` and `obslearn table` on any sweep: the paper's (from the shipped results,
//! where they must give the paper's figure's own numbers) and one of your own (the example of
//! docs/your-experiment.md, trained here at its tiny profile, from its runs).

use std::path::Path;

use polars::prelude::*;

mod common;
use common::{obslearn, repo, stderr, stdout};

fn read_csv(path: &Path) -> DataFrame {
    CsvReadOptions::default()
        .with_has_header(true)
        .try_into_reader_with_file_path(Some(path.to_owned()))
        .unwrap()
        .finish()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn strings(frame: &DataFrame, name: &str) -> Vec<String> {
    let column = frame.column(name).unwrap().cast(&DataType::String).unwrap();
    column
        .str()
        .unwrap()
        .iter()
        .map(|v| v.unwrap_or("").to_owned())
        .collect()
}

fn numbers(frame: &DataFrame, name: &str) -> Vec<f64> {
    let column = frame.column(name).unwrap().cast(&DataType::Float64).unwrap();
    column
        .f64()
        .unwrap()
        .iter()
        .map(|v| v.unwrap_or(f64::NAN))
        .collect()
}

#[test]
fn plot_by_channels_per_memory_draws_figure_2s_curves() {
    let out_dir = tempfile::tempdir().unwrap();
    let plot = obslearn(&[
        "plot",
        "sweeps/global_view.yaml",
        "--by",
        "channels",
        "--facet",
        "memory",
        "--output-dir",
        out_dir.path().to_str().unwrap(),
    ]);
    assert!(plot.status.success(), "{}", stderr(&plot));
    assert!(
        stdout(&plot).contains("at the paper profile"),
        "{}",
        stdout(&plot)
    );
    let stem = out_dir.path().join("global_view-by-channels-per-memory");
    for ext in ["png", "svg"] {
        let size = std::fs::metadata(stem.with_extension(ext)).unwrap().len();
        assert!(size > 20_000, "{ext}: {size} bytes");
    }
    // The same curves as the paper's figure 2, grouped by the sweep's own axes: the same
    // final values and intervals, to the CSV's three decimals.
    let ours = read_csv(&stem.with_extension("csv"));
    let figure = read_csv(&repo().join("reports/figure-2.csv"));
    assert_eq!(ours.height(), 8);
    assert_eq!(ours.height(), figure.height());
    let panel = |p: &str| match p {
        "memory = 0" => "feed-forward".to_owned(),
        other => other.replace("memory = ", "LSTM-"),
    };
    let ours_panels: Vec<String> = strings(&ours, "panel").iter().map(|p| panel(p)).collect();
    assert_eq!(ours_panels, strings(&figure, "panel"));
    assert_eq!(strings(&ours, "curve"), strings(&figure, "curve"));
    for column in [
        "seeds",
        "final_mean",
        "final_min",
        "final_max",
        "final_ci_low",
        "final_ci_high",
        "final_iqm",
    ] {
        assert_eq!(numbers(&ours, column), numbers(&figure, column), "{column}");
    }
}

#[test]
fn table_prints_final_values_and_their_differences() {
    let csv_dir = tempfile::tempdir().unwrap();
    let csv = csv_dir.path().join("table.csv");
    let table = obslearn(&[
        "table",
        "sweeps/global_view.yaml",
        "--by",
        "channels",
        "--facet",
        "memory",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    let text = stdout(&table);
    assert!(table.status.success(), "{}", stderr(&table));
    // Figure 2's feed-forward LAT, and LAT against LA with its interval.
    assert!(text.contains("LAT       8.636 [8.593, 8.675] (n=5)"), "{text}");
    assert!(text.contains("LAT - LA"), "{text}");
    let rows = read_csv(&csv);
    let (kind, curve, versus, panel) = (
        strings(&rows, "kind"),
        strings(&rows, "curve"),
        strings(&rows, "versus"),
        strings(&rows, "panel"),
    );
    let mean = numbers(&rows, "mean");
    let find = |k: &str, c: &str, v: &str| {
        (0..rows.height())
            .find(|&i| kind[i] == k && curve[i] == c && versus[i] == v && panel[i] == "memory = 0")
            .unwrap_or_else(|| panic!("no {k} row {c} {v}"))
    };
    let (lat, la, diff) = (
        find("final", "LAT", ""),
        find("final", "LA", ""),
        find("difference", "LAT", "LA"),
    );
    assert!((mean[diff] - (mean[lat] - mean[la])).abs() < 0.002, "{rows}");
    let (low, high) = (numbers(&rows, "ci_low")[diff], numbers(&rows, "ci_high")[diff]);
    assert!(
        low < mean[diff] && mean[diff] < high && high < 0.0,
        "{low} {} {high}",
        mean[diff]
    );
    // Four curves a panel: six differences each.
    assert_eq!(kind.iter().filter(|k| *k == "difference").count(), 12);
}

#[test]
fn plot_and_table_refuse_an_axis_the_sweep_does_not_have() {
    let plot = obslearn(&["plot", "sweeps/global_view.yaml", "--by", "level"]);
    assert!(!plot.status.success());
    let e = stderr(&plot);
    assert!(
        e.contains("no axis `level`") && e.contains("channels, memory"),
        "{e}"
    );
    let same = obslearn(&[
        "table",
        "sweeps/global_view.yaml",
        "--by",
        "memory",
        "--facet",
        "memory",
    ]);
    assert!(!same.status.success());
    assert!(
        stderr(&same).contains("--facet memory is also --by"),
        "{}",
        stderr(&same)
    );
}

#[test]
fn the_worked_example_runs_and_is_plotted_and_tabled_from_its_runs() {
    let runs = tempfile::tempdir().unwrap();
    let runs_dir = runs.path().to_str().unwrap();
    let sweep = "sweeps/examples/teacher_leaves.yaml";
    let trained = obslearn(&["sweep", sweep, "--profile", "tiny", "--runs-dir", runs_dir]);
    assert!(trained.status.success(), "{}", stderr(&trained));
    // The sweep says how to draw it.
    assert!(
        stdout(&trained).contains(
            "obslearn plot sweeps/examples/teacher_leaves.yaml --by teacher --facet channels --profile tiny"
        ),
        "{}",
        stdout(&trained)
    );
    let out_dir = tempfile::tempdir().unwrap();
    let grouping = [
        "--by",
        "teacher",
        "--facet",
        "channels",
        "--profile",
        "tiny",
        "--runs-dir",
        runs_dir,
    ];
    let plot = obslearn(
        &[
            &[
                "plot",
                sweep,
                "--metric",
                "success",
                "--output-dir",
                out_dir.path().to_str().unwrap(),
            ],
            &grouping[..],
        ]
        .concat(),
    );
    assert!(plot.status.success(), "{}", stderr(&plot));
    let csv = read_csv(
        &out_dir
            .path()
            .join("teacher_leaves-by-teacher-per-channels-success.csv"),
    );
    assert_eq!(
        strings(&csv, "curve"),
        ["stays", "leaves", "leaves_slowly"].repeat(2)
    );
    assert_eq!(strings(&csv, "panel")[3], "channels = AT");
    assert!(
        numbers(&csv, "final_mean")
            .iter()
            .all(|v| (0.0..=1.0).contains(v)),
        "{csv}"
    );
    let table = obslearn(&[&["table", sweep], &grouping[..]].concat());
    let text = stdout(&table);
    assert!(table.status.success(), "{}", stderr(&table));
    // One seed a side at the tiny profile: differences without a claim.
    assert!(
        text.contains("leaves - stays") && text.contains("no interval"),
        "{text}"
    );
    assert!(!text.contains("excludes 0"), "{text}");
}
