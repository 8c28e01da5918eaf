//! `obslearn verify`: the paper's findings as checks over the collected tables. Each check
//! prints the numbers behind it; a finding that does not hold is a failed check, never tuned
//! away. The margins are the constants below, one set for every profile.

use std::path::Path;

use anyhow::Result;

use super::{CurveSummary, Table, figure_table};
use crate::sweep::job::{JobState, job_dir, job_state};
use crate::sweep::load_sweep;
use crate::world::Level;
use crate::world::reference::reference;

/// "Clearly below": with the teacher at most this fraction of the steps to goal alone.
pub const CLEARLY_BELOW: f64 = 0.75;
/// "Within a small margin": this fraction of the teacher-free figure (at least one step).
pub const SMALL_MARGIN: f64 = 0.2;
/// "Matches or beats": at most this factor of the steps to goal alone.
pub const MATCHES: f64 = 1.1;
/// The performance level of the curriculum check: this multiple of the level's oracle.
pub const TARGET_OVER_ORACLE: f64 = 2.0;
/// "High success" on rooms9 with the teacher.
pub const HIGH_SUCCESS: f64 = 0.8;
/// "Much lower" without the teacher: at most this fraction of the success with it.
pub const MUCH_LOWER: f64 = 0.5;
/// After the masking curriculum, success without the teacher at least this fraction of with.
pub const CLOSE_SUCCESS: f64 = 0.9;

#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    Pass,
    Fail,
    /// The sweep behind the check has no results yet (why, and what to run).
    NotRun(String),
}

#[derive(Clone, Debug)]
pub struct Check {
    pub claim: String,
    /// The numbers behind the outcome.
    pub evidence: String,
    pub outcome: Outcome,
}

fn check(claim: String, evidence: String, pass: bool) -> Check {
    Check {
        claim,
        evidence,
        outcome: if pass { Outcome::Pass } else { Outcome::Fail },
    }
}

/// The final mean of a curve, or why there is none.
fn final_mean(table: &Table, panel: &str, curve: &str) -> Result<f64, String> {
    match table.get(panel, curve) {
        Some(CurveSummary { value, .. }) if value.mean.is_finite() => Ok(value.mean),
        _ => Err(format!("no final value for {curve} in panel `{panel}`")),
    }
}

/// `claim` holds when `holds(a, b)` for the final means of curves `a` and `b` of `panel`.
fn compare(
    table: &Table,
    claim: String,
    panel: &str,
    (a, b): (&str, &str),
    holds: impl Fn(f64, f64) -> (bool, String),
) -> Check {
    match (final_mean(table, panel, a), final_mean(table, panel, b)) {
        (Ok(x), Ok(y)) => {
            let (pass, evidence) = holds(x, y);
            check(claim, evidence, pass)
        }
        (Err(why), _) | (_, Err(why)) => check(claim, why, false),
    }
}

/// LAT's final steps to goal (`lat`, a curve of `panel`) clearly below LA's (`la`).
fn clearly_below(table: &Table, claim: String, panel: &str, (lat, la): (&str, &str)) -> Check {
    compare(table, claim, panel, (lat, la), |lat, la| {
        (
            lat <= CLEARLY_BELOW * la,
            format!(
                "LAT {lat:.2} steps, LA {la:.2}; needs LAT <= {CLEARLY_BELOW} x LA = {:.2}",
                CLEARLY_BELOW * la
            ),
        )
    })
}

fn within_margin(table: &Table, panel: &str, setting: &str) -> Check {
    compare(
        table,
        format!("goal visible, {setting}: with and without the teacher (LAGT, LAG) within a small margin"),
        panel,
        ("LAGT", "LAG"),
        |lagt, lag| {
            let margin = (SMALL_MARGIN * lag).max(1.0);
            (
                (lagt - lag).abs() <= margin,
                format!("LAGT {lagt:.2} steps, LAG {lag:.2}; needs |difference| <= {margin:.2}"),
            )
        },
    )
}

/// Global view, level 1 (figure 2): both panels.
fn global_view_checks(table: &Table) -> Vec<Check> {
    let mut checks = Vec::new();
    for panel in panels(table) {
        let setting = format!("global view level 1, {panel}");
        checks.push(clearly_below(
            table,
            format!("goal hidden, {setting}: with the teacher (LAT) clearly below alone (LA)"),
            &panel,
            ("LAT", "LA"),
        ));
        checks.push(within_margin(table, &panel, &setting));
    }
    checks
}

/// The panels of a table in their order.
fn panels(table: &Table) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for r in &table.0 {
        if !out.contains(&r.panel) {
            out.push(r.panel.clone());
        }
    }
    out
}

/// First x from which the curve's mean over seeds is at most `target` in that bin and the
/// next (one lucky bin does not count).
fn steps_to_reach(curve: &CurveSummary, target: f64) -> Option<f64> {
    let p = &curve.points;
    (0..p.len())
        .find(|&i| p[i].1 <= target && p.get(i + 1).is_none_or(|next| next.1 <= target))
        .map(|i| p[i].0)
}

/// Global curriculum (figure 3): LAT below LA on levels 2 and 3, and the curriculum reaching a
/// fixed level of performance sooner than training from scratch.
fn curriculum_checks(table: &Table) -> Vec<Check> {
    let mut checks = Vec::new();
    for level in [Level::L2, Level::L3] {
        let panel = format!("level {level}");
        checks.push(clearly_below(
            table,
            format!("goal hidden, global curriculum level {level}: LAT clearly below LA"),
            &panel,
            ("LAT curriculum", "LA curriculum"),
        ));
        let target = TARGET_OVER_ORACLE * reference(level).oracle;
        // LA cannot reach twice the oracle on these levels (its best is the blind tour).
        for channels in ["LAG", "LAT", "LAGT"] {
            let claim = format!(
                "curriculum, level {level}, {channels}: reaches {target:.1} steps to goal ({TARGET_OVER_ORACLE} x oracle) in fewer steps than from scratch"
            );
            let (with, without) = (
                table.get(&panel, &format!("{channels} curriculum")),
                table.get(&panel, &format!("{channels} scratch")),
            );
            let (Some(with), Some(without)) = (with, without) else {
                checks.push(check(
                    claim,
                    format!("no {channels} curves in panel `{panel}`"),
                    false,
                ));
                continue;
            };
            let show = |s: Option<f64>| s.map_or("never".to_owned(), |s| format!("after {s:.0} steps"));
            let (a, b) = (steps_to_reach(with, target), steps_to_reach(without, target));
            let pass = match (a, b) {
                (Some(a), Some(b)) => a < b,
                (Some(_), None) => true,
                (None, _) => false,
            };
            checks.push(check(
                claim,
                format!("curriculum {}, from scratch {}", show(a), show(b)),
                pass,
            ));
        }
    }
    checks
}

/// Local view curriculum (figure 4): with the teacher matches or beats alone, levels 1-3.
fn local_view_checks(table: &Table) -> Vec<Check> {
    let mut checks = Vec::new();
    for level in [Level::L1, Level::L2, Level::L3] {
        let panel = format!("level {level}");
        for (with, alone) in [("LAT", "LA"), ("LAGT", "LAG")] {
            checks.push(compare(
                table,
                format!("local view level {level}: {with} matches or beats {alone}"),
                &panel,
                (with, alone),
                |w, a| {
                    (
                        w <= MATCHES * a,
                        format!(
                            "{with} {w:.2} steps, {alone} {a:.2}; needs {with} <= {:.2}",
                            MATCHES * a
                        ),
                    )
                },
            ));
        }
    }
    checks
}

/// Zero-shot transfer to rooms9: high success with the teacher, much lower without.
fn transfer_checks(table: &Table) -> Vec<Check> {
    ["LAT", "LAGT"]
        .iter()
        .map(|channels| {
            compare(
                table,
                format!("rooms9, {channels}: high success with the teacher, much lower without"),
                "rooms9",
                (&format!("{channels} teacher shown"), &format!("{channels} teacher hidden")),
                |shown, hidden| {
                    (
                        shown >= HIGH_SUCCESS && hidden <= MUCH_LOWER * shown,
                        format!(
                            "success {shown:.2} shown, {hidden:.2} hidden; needs shown >= {HIGH_SUCCESS} and hidden <= {:.2}",
                            MUCH_LOWER * shown
                        ),
                    )
                },
            )
        })
        .collect()
}

/// Teacher masking: afterwards, success without the teacher close to success with it.
fn masking_checks(table: &Table) -> Vec<Check> {
    let panel = table.0.first().map(|r| r.panel.clone()).unwrap_or_default();
    vec![compare(
        table,
        "after the masking curriculum: success without the teacher close to with it".into(),
        &panel,
        ("teacher masked", "teacher shown"),
        |masked, shown| {
            (
                masked >= CLOSE_SUCCESS * shown,
                format!(
                    "success {masked:.2} masked, {shown:.2} shown; needs masked >= {:.2}",
                    CLOSE_SUCCESS * shown
                ),
            )
        },
    )]
}

/// The sweeps behind the findings: (figure, sweep file name, its checks).
type Checks = fn(&Table) -> Vec<Check>;
const FINDINGS: [(&str, &str, Checks); 5] = [
    ("2", "global_view.yaml", global_view_checks),
    ("3", "curriculum.yaml", curriculum_checks),
    ("4", "local_view.yaml", local_view_checks),
    ("transfer", "transfer_rooms9.yaml", transfer_checks),
    ("masking", "teacher_masking.yaml", masking_checks),
];

/// How many jobs of the sweep in `file` are not done under `runs_dir`.
fn jobs_not_done(file: &Path, runs_dir: &Path, profile: Option<&str>) -> Result<(usize, usize)> {
    let sweep = load_sweep(file, profile)?;
    let not_done = sweep
        .jobs
        .iter()
        .filter(|job| job_state(&job_dir(runs_dir, &sweep, job), job) != JobState::Done)
        .count();
    Ok((not_done, sweep.jobs.len()))
}

/// Every check, from the sweeps in `sweeps_dir` and their results under `runs_dir`. A sweep
/// with jobs not done yet is not checked: a finding is judged on every seed and variant.
pub fn verify(sweeps_dir: &Path, runs_dir: &Path, profile: Option<&str>) -> Vec<Check> {
    let mut checks = Vec::new();
    for (figure, file, checks_of) in FINDINGS {
        let sweep = sweeps_dir.join(file);
        if let Ok((not_done, jobs)) = jobs_not_done(&sweep, runs_dir, profile)
            && not_done > 0
        {
            checks.push(Check {
                claim: format!("the findings of {}", sweep.display()),
                evidence: String::new(),
                outcome: Outcome::NotRun(format!(
                    "{not_done} of its {jobs} jobs are not done under {}; finish them (the sweep resumes):\n  obslearn sweep {}{}",
                    runs_dir.display(),
                    sweep.display(),
                    profile.map(|p| format!(" --profile {p}")).unwrap_or_default()
                )),
            });
            continue;
        }
        match figure_table(figure, Some(&sweep), runs_dir, profile, None) {
            Ok(table) => checks.extend(checks_of(&table)),
            Err(e) => checks.push(Check {
                claim: format!("the findings of {}", sweep.display()),
                evidence: String::new(),
                outcome: Outcome::NotRun(format!("{e:#}")),
            }),
        }
    }
    checks
}

/// Prints the checks; true when at least one ran and none failed.
pub fn print_checks(checks: &[Check]) -> bool {
    let (mut passed, mut failed, mut not_run) = (0, 0, 0);
    for c in checks {
        match &c.outcome {
            Outcome::Pass => passed += 1,
            Outcome::Fail => failed += 1,
            Outcome::NotRun(_) => not_run += 1,
        }
        let tag = match c.outcome {
            Outcome::Pass => "PASS",
            Outcome::Fail => "FAIL",
            Outcome::NotRun(_) => "NOT RUN",
        };
        println!("{tag:<8} {}", c.claim);
        match &c.outcome {
            Outcome::NotRun(why) => {
                for line in why.lines() {
                    println!("         {line}");
                }
            }
            _ => println!("         {}", c.evidence),
        }
    }
    println!("{passed} passed, {failed} failed, {not_run} sweep(s) not run");
    failed == 0 && passed > 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::FinalValue;

    fn curve(panel: &str, curve: &str, mean: f64, points: &[(f64, f64)]) -> CurveSummary {
        CurveSummary {
            panel: panel.into(),
            curve: curve.into(),
            value: FinalValue {
                seeds: 3,
                mean,
                min: mean,
                max: mean,
            },
            points: points.iter().map(|&(x, y)| (x, y, y, y)).collect(),
        }
    }

    fn outcomes(checks: &[Check]) -> Vec<Outcome> {
        checks.iter().map(|c| c.outcome.clone()).collect()
    }

    #[test]
    fn global_view_passes_and_fails_on_the_numbers() {
        let table = Table(vec![
            curve("feed-forward", "LA", 40.0, &[]),
            curve("feed-forward", "LAT", 12.0, &[]),
            curve("feed-forward", "LAG", 8.0, &[]),
            curve("feed-forward", "LAGT", 8.5, &[]),
            curve("LSTM-32", "LA", 40.0, &[]),
            curve("LSTM-32", "LAT", 35.0, &[]),
            curve("LSTM-32", "LAG", 8.0, &[]),
            curve("LSTM-32", "LAGT", 12.0, &[]),
        ]);
        let checks = global_view_checks(&table);
        assert_eq!(
            outcomes(&checks),
            vec![Outcome::Pass, Outcome::Pass, Outcome::Fail, Outcome::Fail]
        );
        assert!(checks[2].evidence.contains("LAT 35.00") && checks[2].evidence.contains("30.00"));
    }

    #[test]
    fn a_missing_curve_fails_and_says_which() {
        let table = Table(vec![curve("feed-forward", "LA", 40.0, &[])]);
        let checks = global_view_checks(&table);
        assert_eq!(checks[0].outcome, Outcome::Fail);
        assert!(checks[0].evidence.contains("LAT"), "{}", checks[0].evidence);
    }

    #[test]
    fn curriculum_compares_steps_to_reach_the_target() {
        // Level 2 target: 2 x 7.583 = 15.2 steps.
        let fast = [
            (1e5, 30.0),
            (1.5e5, 15.0),
            (1.8e5, 30.0),
            (2e5, 14.0),
            (3e5, 10.0),
        ];
        let slow = [(1e5, 60.0), (2e5, 40.0), (3e5, 15.0)];
        let never = [(1e5, 60.0), (2e5, 50.0), (3e5, 40.0)];
        let mut rows = vec![
            curve("level 2", "LA curriculum", 40.0, &never),
            curve("level 2", "LAT curriculum", 10.0, &fast),
            curve("level 2", "LAG curriculum", 10.0, &fast),
            curve("level 2", "LAG scratch", 15.0, &slow),
            curve("level 2", "LAT scratch", 40.0, &never),
            curve("level 2", "LAGT curriculum", 40.0, &never),
            curve("level 2", "LAGT scratch", 10.0, &fast),
        ];
        rows.extend([curve("level 3", "LA curriculum", 40.0, &never)]);
        let checks = curriculum_checks(&Table(rows));
        let level_2: Vec<_> = outcomes(&checks[..4]);
        assert_eq!(
            level_2,
            vec![Outcome::Pass, Outcome::Pass, Outcome::Pass, Outcome::Fail],
            "{checks:#?}"
        );
        assert!(checks[1].evidence.contains("after 200000 steps") && checks[1].evidence.contains("300000"));
        assert!(checks[2].evidence.contains("never"));
        assert!(
            checks[4..].iter().all(|c| c.outcome == Outcome::Fail),
            "level 3 has no data"
        );
    }

    #[test]
    fn transfer_and_masking_use_success_rates() {
        let table = Table(vec![
            curve("rooms9", "LAT teacher shown", 0.95, &[]),
            curve("rooms9", "LAT teacher hidden", 0.2, &[]),
            curve("rooms9", "LAGT teacher shown", 0.95, &[]),
            curve("rooms9", "LAGT teacher hidden", 0.7, &[]),
        ]);
        assert_eq!(
            outcomes(&transfer_checks(&table)),
            vec![Outcome::Pass, Outcome::Fail]
        );
        let masking = |masked| {
            Table(vec![
                curve("masking", "teacher masked", masked, &[]),
                curve("masking", "teacher shown", 0.9, &[]),
            ])
        };
        assert_eq!(masking_checks(&masking(0.85))[0].outcome, Outcome::Pass);
        assert_eq!(masking_checks(&masking(0.5))[0].outcome, Outcome::Fail);
    }
}
