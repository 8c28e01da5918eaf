//! The results shipped in `results/` are read as a fresh clone reads them: every figure whose
//! sweep has shipped results draws, and `verify` judges every finding it has results for. A
//! change to the report, verify or the sweeps that breaks the shipped results fails here.

use std::path::Path;

mod common;
use common::{obslearn, repo, scratch};
use obslearn::report::FIGURES;

/// (profile, sweep name) of every shipped manifest.
fn shipped() -> Vec<(String, String)> {
    let mut out = Vec::new();
    for profile in std::fs::read_dir(repo().join("results")).expect("results/ is shipped") {
        let profile = profile.unwrap().path();
        if !profile.is_dir() {
            continue;
        }
        for file in std::fs::read_dir(&profile).unwrap() {
            let name = file.unwrap().file_name().into_string().unwrap();
            if let Some(sweep) = name.strip_suffix(".manifest.json") {
                let p = profile.file_name().unwrap().to_str().unwrap().to_owned();
                out.push((p, sweep.to_owned()));
            }
        }
    }
    out.sort();
    out
}

/// The ids of the figures drawn from the sweep named `sweep`.
fn figures_of(sweep: &str) -> Vec<&'static str> {
    FIGURES
        .iter()
        .filter(|f| {
            f.sweep
                .is_some_and(|s| Path::new(s).file_stem().unwrap() == sweep)
        })
        .map(|f| f.id)
        .collect()
}

#[test]
fn every_shipped_sweep_draws_its_figures_and_is_verified() {
    let shipped = shipped();
    assert!(!shipped.is_empty(), "no results are shipped under results/");
    let out = scratch("shipped");
    let mut drawn = 0;
    for (profile, sweep) in &shipped {
        for figure in figures_of(sweep) {
            let report = obslearn(&[
                "report",
                "--figure",
                figure,
                "--profile",
                profile,
                "--output-dir",
                out.to_str().unwrap(),
            ]);
            assert!(
                report.status.success(),
                "figure {figure} from results/{profile}/{sweep}: {}",
                String::from_utf8_lossy(&report.stderr)
            );
            let csv = std::fs::read_to_string(out.join(format!("figure-{figure}.csv"))).unwrap();
            assert!(csv.lines().count() > 1, "figure {figure}: an empty table");
            drawn += 1;
        }
    }
    assert!(drawn > 0, "no shipped sweep is a figure's: {shipped:?}");
    // verify reads the same results: a shipped sweep's findings are judged (PASS or FAIL with
    // numbers), never NOT RUN.
    let profiles: std::collections::BTreeSet<&String> = shipped.iter().map(|(p, _)| p).collect();
    for profile in profiles {
        let verify = obslearn(&["verify", "--profile", profile]);
        let text = String::from_utf8_lossy(&verify.stdout);
        // verify judges the figures' sweeps; a study's (results/study/) has no findings.
        for (_, sweep) in shipped
            .iter()
            .filter(|(p, s)| p == profile && !figures_of(s).is_empty())
        {
            // A sweep published part-way is NOT RUN by design (judged on every seed or none).
            let manifest: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(repo().join(format!("results/{profile}/{sweep}.manifest.json")))
                    .unwrap(),
            )
            .unwrap();
            if manifest["jobs_done"] != manifest["jobs"] {
                // ... and judged on the jobs done when asked, each claim saying on how many.
                let partial = obslearn(&["verify", "--profile", profile, "--allow-incomplete"]);
                let text = String::from_utf8_lossy(&partial.stdout);
                let note = format!("[on {} of its {} jobs]", manifest["jobs_done"], manifest["jobs"]);
                assert!(
                    text.contains(&note)
                        && !text.contains(&format!("NOT RUN  the findings of sweeps/{sweep}.yaml")),
                    "{text}"
                );
                continue;
            }
            assert!(
                !text.contains(&format!("NOT RUN  the findings of sweeps/{sweep}.yaml")),
                "{text}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(out);
}

/// `verify --profile quick` marks each check whose outcome the shipped paper-profile results
/// reverse, and no other.
#[test]
fn quick_checks_say_where_the_paper_scale_disagrees() {
    // claim (less any " [on N of its M jobs]") -> (PASS?, the lines printed under it)
    let checks = |args: &[&str]| -> Vec<(String, bool, String)> {
        let out = obslearn(args);
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        let mut checks: Vec<(String, bool, String)> = Vec::new();
        for line in text.lines() {
            if let Some(claim) = line.strip_prefix("PASS     ").or(line.strip_prefix("FAIL     ")) {
                let bare = claim.split(" [on ").next().unwrap().to_owned();
                checks.push((bare, line.starts_with("PASS"), String::new()));
            } else if line.starts_with("NOT RUN") {
                checks.push((line.to_owned(), false, String::new()));
            } else if let (Some(last), true) = (checks.last_mut(), line.starts_with("         ")) {
                last.2.push_str(line);
            }
        }
        checks
    };
    let paper = checks(&["verify", "--profile", "paper", "--allow-incomplete"]);
    let quick = checks(&["verify", "--profile", "quick"]);
    // The two profiles state the same claims, so the marks can be matched at all.
    let shared = quick
        .iter()
        .filter(|(c, _, _)| paper.iter().any(|(p, _, _)| p == c))
        .count();
    assert!(shared >= 20, "{shared} claims in common: {quick:?} {paper:?}");
    for (claim, passes, below) in &quick {
        let at_paper = paper.iter().find(|(c, _, _)| c == claim).map(|(_, p, _)| *p);
        let marked =
            below.contains("needs the paper profile") || below.contains("does not hold at the paper's scale");
        let disagrees = at_paper.is_some_and(|p| p != *passes);
        assert_eq!(
            marked, disagrees,
            "{claim}: quick {passes}, paper {at_paper:?}; {below}"
        );
    }
}
