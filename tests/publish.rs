//! Publishing into `results/` as a transaction: whatever stops a publish (a kill, a full disk),
//! the previous results or the new ones survive whole; two publishes at once both land; a
//! table changed after publishing is refused, naming it and its manifest.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use obslearn::sweep::{Sweep, load_sweep};
use polars::prelude::IntoSeries;

mod common;
use common::repo;

/// The smoke sweep run once into a runs folder, every job done.
fn runs() -> &'static Path {
    static RUNS: OnceLock<tempfile::TempDir> = OnceLock::new();
    RUNS.get_or_init(|| {
        let runs = tempfile::tempdir().unwrap();
        let out = obslearn(
            &[
                "sweep",
                "sweeps/smoke.yaml",
                "--runs-dir",
                runs.path().to_str().unwrap(),
            ],
            &[],
        );
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        runs
    })
    .path()
}

fn obslearn(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_obslearn"));
    command.args(args).current_dir(repo());
    for (key, value) in env {
        command.env(key, value);
    }
    command.output().unwrap()
}

/// `collect --publish` of the smoke sweep (of `seeds` only, where given) into `results`.
fn publish(results: &Path, seeds: Option<&str>, env: &[(&str, &str)]) -> Output {
    let mut args = vec![
        "collect",
        "sweeps/smoke.yaml",
        "--runs-dir",
        runs().to_str().unwrap(),
        "--publish",
        "--results-dir",
        results.to_str().unwrap(),
    ];
    if let Some(seeds) = seeds {
        args.extend(["--seeds", seeds]);
    }
    obslearn(&args, env)
}

fn smoke() -> Sweep {
    load_sweep(&repo().join("sweeps/smoke.yaml"), None).unwrap()
}

/// The seeds whose jobs the shipped results of the smoke sweep in `results` hold, read as
/// every reader reads them (which checks each table against its manifest).
fn shipped_seeds(results: &Path) -> anyhow::Result<Vec<String>> {
    let shipped = obslearn::shipped::read(results, &smoke())?;
    let mut seeds: Vec<String> = shipped
        .evaluations
        .column("seed")?
        .str()?
        .iter()
        .flatten()
        .map(str::to_owned)
        .collect();
    seeds.sort();
    seeds.dedup();
    // The curves are of the same jobs as the evaluations.
    let mut curve_seeds: Vec<String> = shipped
        .curves
        .column("seed")?
        .str()?
        .iter()
        .flatten()
        .map(str::to_owned)
        .collect();
    curve_seeds.sort();
    curve_seeds.dedup();
    assert_eq!(seeds, curve_seeds, "curves and evaluations of different seeds");
    Ok(seeds)
}

/// Hidden files a publish works in, left in `results/default/`.
fn leftovers(results: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(results.join("default"))
        .map(|d| {
            d.map(|e| e.unwrap().path())
                .filter(|p| {
                    p.to_string_lossy().contains(".staging") || p.to_string_lossy().contains(".commit")
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Steps of a publish of three files: three writes, the commit, three moves, the clean-up.
const STEPS: usize = 8;
/// The step at which the new results are committed.
const COMMIT_STEP: usize = 4;

#[test]
fn a_publish_killed_at_any_step_leaves_the_old_or_the_new_results_whole() {
    for step in 0..STEPS {
        let results = tempfile::tempdir().unwrap();
        let first = publish(results.path(), Some("1"), &[]);
        assert!(
            first.status.success(),
            "{}",
            String::from_utf8_lossy(&first.stderr)
        );
        let failpoint = format!("publish-kill:{step}");
        let killed = publish(results.path(), None, &[("OBSLEARN_TEST_FAILPOINT", &failpoint)]);
        assert!(
            !killed.status.success(),
            "step {step}: the publish was not stopped"
        );
        let seeds = shipped_seeds(results.path()).unwrap_or_else(|e| panic!("step {step}: {e:#}"));
        let expected = if step < COMMIT_STEP {
            vec!["1"]
        } else {
            vec!["1", "2"]
        };
        assert_eq!(seeds, expected, "killed at step {step}");
        assert!(
            leftovers(results.path()).is_empty(),
            "step {step}: {:?}",
            leftovers(results.path())
        );
        // And the next publish goes through.
        let again = publish(results.path(), None, &[]);
        assert!(
            again.status.success(),
            "{}",
            String::from_utf8_lossy(&again.stderr)
        );
        assert_eq!(shipped_seeds(results.path()).unwrap(), ["1", "2"]);
    }
}

#[test]
fn a_publish_that_fails_to_write_says_why_and_leaves_whole_results() {
    for step in 0..STEPS {
        let results = tempfile::tempdir().unwrap();
        assert!(publish(results.path(), Some("1"), &[]).status.success());
        let failpoint = format!("publish-error:{step}");
        let failed = publish(results.path(), None, &[("OBSLEARN_TEST_FAILPOINT", &failpoint)]);
        let stderr = String::from_utf8_lossy(&failed.stderr);
        assert!(!failed.status.success(), "step {step}");
        assert!(
            stderr.contains("No space left on device"),
            "step {step}: {stderr}"
        );
        let seeds = shipped_seeds(results.path()).unwrap_or_else(|e| panic!("step {step}: {e:#}"));
        let expected = if step < COMMIT_STEP {
            vec!["1"]
        } else {
            vec!["1", "2"]
        };
        assert_eq!(seeds, expected, "failed at step {step}");
    }
}

#[test]
fn two_publishes_at_once_both_land() {
    for round in 0..6 {
        let results = tempfile::tempdir().unwrap();
        let spawn = |seeds: &str| {
            Command::new(env!("CARGO_BIN_EXE_obslearn"))
                .args(["collect", "sweeps/smoke.yaml", "--runs-dir"])
                .arg(runs())
                .args(["--publish", "--results-dir"])
                .arg(results.path())
                .args(["--seeds", seeds])
                .current_dir(repo())
                .output()
        };
        let (one, two) = std::thread::scope(|s| {
            let one = s.spawn(|| spawn("1").unwrap());
            let two = s.spawn(|| spawn("2").unwrap());
            (one.join().unwrap(), two.join().unwrap())
        });
        for out in [&one, &two] {
            assert!(
                out.status.success(),
                "round {round}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        assert_eq!(
            shipped_seeds(results.path()).unwrap(),
            ["1", "2"],
            "round {round}"
        );
        let manifest = obslearn::shipped::read_manifest(results.path(), &smoke()).unwrap();
        assert_eq!(manifest["jobs_done"], 4, "round {round}: {manifest}");
    }
}

#[test]
fn a_table_changed_after_publishing_is_refused_naming_it_and_its_manifest() {
    let results = tempfile::tempdir().unwrap();
    assert!(publish(results.path(), None, &[]).status.success());
    let table = results.path().join("default/smoke.curves.parquet");
    // One job's rows deleted, as a hand edit would: the table still reads as a table.
    let mut frame = obslearn::results::read_parquet(&table).unwrap();
    frame = frame.head(Some(frame.height() / 2));
    obslearn::results::write_parquet(&mut frame, &table).unwrap();
    let refused = format!("{:#}", shipped_seeds(results.path()).unwrap_err());
    assert!(
        refused.contains("smoke.curves.parquet")
            && refused.contains("smoke.manifest.json")
            && refused.contains("does not match"),
        "{refused}"
    );
}

#[test]
fn verify_refuses_a_tampered_shipped_table() {
    let clone = tempfile::tempdir().unwrap();
    for sub in ["results", "sweeps", "experiments"] {
        assert!(
            Command::new("cp")
                .arg("-r")
                .arg(repo().join(sub))
                .arg(clone.path())
                .status()
                .unwrap()
                .success()
        );
    }
    let table = clone.path().join("results/paper/global_view.curves.parquet");
    let mut frame = obslearn::results::read_parquet(&table).unwrap();
    // LA's steps to goal divided by 10: a quiet edit that would flip checks.
    let steps = frame.column("mean_steps").unwrap().f64().unwrap() / 10.0;
    frame
        .with_column(polars::prelude::IntoColumn::into_column(
            steps.with_name("mean_steps".into()).into_series(),
        ))
        .unwrap();
    obslearn::results::write_parquet(&mut frame, &table).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .arg("verify")
        .current_dir(clone.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(2), "{stdout}");
    assert!(
        stdout.contains("global_view.curves.parquet does not match its manifest"),
        "{stdout}"
    );
}
