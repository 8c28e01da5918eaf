//! `obslearn verify`: the paper's findings as checks over the collected tables. Each check
//! prints the numbers behind it; a finding that does not hold is a failed check, never tuned
//! away. The margins are the constants below, one set for every profile.

use std::path::Path;

use anyhow::Result;

use super::{
    CurveSummary, FinalValue, MASKING_BEFORE, MASKING_STAGE, Source, TRANSFER_BEHAVIOUR, Table, figure_table,
};
use crate::sweep::job::{JobState, job_dir, job_state};
use crate::sweep::{Sweep, load_sweep};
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
/// "Lost without the teacher": at most this fraction of rooms9 episodes leave the spawn room.
pub const STAYS_IN_SPAWN_ROOM: f64 = 0.5;
/// "Near the blind tour": at most this multiple of the best blind tour's steps to goal.
pub const NEAR_BLIND_TOUR: f64 = 1.25;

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

/// The final value of a curve, or why there is none.
fn final_value<'a>(table: &'a Table, panel: &str, curve: &str) -> Result<&'a FinalValue, String> {
    match table.get(panel, curve) {
        Some(CurveSummary { value, .. }) if value.mean.is_finite() => Ok(value),
        _ => Err(format!("no final value for {curve} in panel `{panel}`")),
    }
}

/// A final value as the checks print it: mean [95% interval] over n seeds.
fn show(v: &FinalValue) -> String {
    format!(
        "{:.2} [{:.2}, {:.2}] (n={})",
        v.mean, v.ci_low, v.ci_high, v.seeds
    )
}

/// `claim` holds when `holds(a, b)` for the final values of curves `a` and `b` of `panel`.
fn compare(
    table: &Table,
    claim: String,
    panel: &str,
    (a, b): (&str, &str),
    holds: impl Fn(&FinalValue, &FinalValue) -> (bool, String),
) -> Check {
    match (final_value(table, panel, a), final_value(table, panel, b)) {
        (Ok(x), Ok(y)) => {
            let (pass, evidence) = holds(x, y);
            check(claim, evidence, pass)
        }
        (Err(why), _) | (_, Err(why)) => check(claim, why, false),
    }
}

/// `claim` holds when `holds(v)` for the final value of one curve.
fn judge(
    table: &Table,
    claim: String,
    panel: &str,
    curve: &str,
    holds: impl Fn(&FinalValue) -> (bool, String),
) -> Check {
    match final_value(table, panel, curve) {
        Ok(v) => {
            let (pass, evidence) = holds(v);
            check(claim, evidence, pass)
        }
        Err(why) => check(claim, why, false),
    }
}

/// LAT's final steps to goal (`lat`, a curve of `panel`) clearly below LA's (`la`): the top
/// of LAT's interval at most `CLEARLY_BELOW` of the bottom of LA's.
fn clearly_below(table: &Table, claim: String, panel: &str, (lat, la): (&str, &str)) -> Check {
    compare(table, claim, panel, (lat, la), |t, a| {
        (
            t.ci_high <= CLEARLY_BELOW * a.ci_low,
            format!(
                "LAT {} steps, LA {}; needs LAT's upper bound <= {CLEARLY_BELOW} x LA's lower bound = {:.2}",
                show(t),
                show(a),
                CLEARLY_BELOW * a.ci_low
            ),
        )
    })
}

/// Curves `a` and `b` of `panel` within a small margin: every value of either interval within
/// `SMALL_MARGIN` of `b` (at least one step) of every value of the other.
fn within_margin(table: &Table, claim: String, panel: &str, (a, b): (&str, &str)) -> Check {
    compare(table, claim, panel, (a, b), |x, y| {
        let margin = (SMALL_MARGIN * y.mean).max(1.0);
        (
            x.ci_high <= y.ci_low + margin && x.ci_low >= y.ci_high - margin,
            format!(
                "{a} {} steps, {b} {}; needs every value of either interval within {margin:.2} of every value of the other",
                show(x),
                show(y)
            ),
        )
    })
}

/// A curve of `panel` ends below the best blind tour of `level`: the top of its interval.
fn below_blind_tour(table: &Table, claim: String, panel: &str, curve: &str, level: Level) -> Check {
    let Some(tour) = reference(level).blind_tour else {
        return check(claim, format!("level {level} has no blind-tour reference"), false);
    };
    judge(table, claim, panel, curve, |v| {
        (
            v.ci_high < tour,
            format!(
                "{curve} {} steps; needs its upper bound below the blind tour {tour:.2}",
                show(v)
            ),
        )
    })
}

/// Global view, level 1 (figure 2): both panels.
pub(super) fn global_view_checks(table: &Table) -> Vec<Check> {
    let mut checks = Vec::new();
    for panel in panels(table) {
        let setting = format!("global view level 1, {panel}");
        checks.push(clearly_below(
            table,
            format!("goal hidden, {setting}: with the teacher (LAT) clearly below alone (LA)"),
            &panel,
            ("LAT", "LA"),
        ));
        // The paper's eq. 1: the learner that sees the teacher beats every stationary blind policy.
        checks.push(below_blind_tour(
            table,
            format!("goal hidden, {setting}: with the teacher (LAT) below the best blind tour"),
            &panel,
            "LAT",
            Level::L1,
        ));
        checks.push(within_margin(
            table,
            format!(
                "goal visible, {setting}: with and without the teacher (LAGT, LAG) within a small margin"
            ),
            &panel,
            ("LAGT", "LAG"),
        ));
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
pub(super) fn curriculum_checks(table: &Table) -> Vec<Check> {
    let mut checks = Vec::new();
    for level in [Level::L2, Level::L3] {
        let panel = format!("level {level}");
        checks.push(clearly_below(
            table,
            format!("goal hidden, global curriculum level {level}: LAT clearly below LA"),
            &panel,
            ("LAT curriculum", "LA curriculum"),
        ));
        if level == Level::L3 {
            checks.push(zero_shot(table, &panel));
        }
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

/// Global curriculum, level 3: LAT arrives from level 2 already following the teacher, so its
/// first point on level 3 (its 95% interval over seeds) is below the blind tour.
fn zero_shot(table: &Table, panel: &str) -> Check {
    let claim = "goal hidden, global curriculum level 3: LAT near zero-shot (its first 1/40 of the level already below the blind tour)".to_owned();
    let tour = reference(Level::L3).blind_tour.unwrap_or(f64::NAN);
    match table.get(panel, "LAT curriculum").and_then(|c| c.points.first()) {
        Some(&(x, mean, _, high)) => check(
            claim,
            format!(
                "LAT over its first {x:.0} x 2 steps: {mean:.2} (95% interval up to {high:.2}); needs the interval below the blind tour {tour:.2}"
            ),
            high < tour,
        ),
        None => check(
            claim,
            format!("no LAT curriculum curve in panel `{panel}`"),
            false,
        ),
    }
}

/// Local view curriculum (figure 4): on level 0 the teacher gives no benefit (a lone learner
/// tours the four corners); on levels 1-3 with the teacher matches or beats alone.
pub(super) fn local_view_checks(table: &Table) -> Vec<Check> {
    let mut checks = vec![
        within_margin(
            table,
            "local view level 0: the teacher gives no benefit (LAT within a small margin of LA)".into(),
            "level 0",
            ("LAT", "LA"),
        ),
        judge(
            table,
            "local view level 0: alone (LA) ends near the best blind tour".into(),
            "level 0",
            "LA",
            |v| {
                let tour = reference(Level::L0).blind_tour.unwrap_or(f64::NAN);
                (
                    v.ci_high <= NEAR_BLIND_TOUR * tour,
                    format!(
                        "LA {} steps; needs its upper bound <= {NEAR_BLIND_TOUR} x the blind tour {tour:.2} = {:.2}",
                        show(v),
                        NEAR_BLIND_TOUR * tour
                    ),
                )
            },
        ),
    ];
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
                        w.ci_high <= MATCHES * a.ci_low,
                        format!(
                            "{with} {} steps, {alone} {}; needs {with}'s upper bound <= {MATCHES} x {alone}'s lower bound = {:.2}",
                            show(w),
                            show(a),
                            MATCHES * a.ci_low
                        ),
                    )
                },
            ));
        }
    }
    checks
}

/// Zero-shot transfer to rooms9: high success with the teacher, much lower without; and
/// without it the learner is lost, "not even attempting to leave the spawning room".
pub(super) fn transfer_checks(table: &Table) -> Vec<Check> {
    let lost = ["LAT", "LAGT"].iter().map(|channels| {
        judge(
            table,
            format!("rooms9, {channels}, teacher hidden: lost, mostly not leaving the spawn room"),
            TRANSFER_BEHAVIOUR,
            &format!("{channels} teacher hidden: left spawn room"),
            |v| {
                (
                    v.ci_high <= STAYS_IN_SPAWN_ROOM,
                    format!(
                        "left the spawn room in {} of the episodes; needs the upper bound <= {STAYS_IN_SPAWN_ROOM}",
                        show(v)
                    ),
                )
            },
        )
    });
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
                        shown.ci_low >= HIGH_SUCCESS && hidden.ci_high <= MUCH_LOWER * shown.ci_low,
                        format!(
                            "success {} shown, {} hidden; needs shown's lower bound >= {HIGH_SUCCESS} and hidden's upper bound <= {MUCH_LOWER} x shown's lower bound = {:.2}",
                            show(shown),
                            show(hidden),
                            MUCH_LOWER * shown.ci_low
                        ),
                    )
                },
            )
        })
        .chain(lost)
        .collect()
}

/// Teacher masking: before it, the learner depends on the teacher (success with it hidden far
/// below success with it shown, in the same evaluations); afterwards, success without the
/// teacher close to success with it. Without the first, the second would not show masking did
/// anything.
pub(super) fn masking_checks(table: &Table) -> Vec<Check> {
    vec![
        compare(
            table,
            "before the masking stage: success with the teacher hidden much lower than with it shown".into(),
            MASKING_BEFORE,
            ("teacher masked", "teacher shown"),
            |masked, shown| {
                (
                    masked.ci_high <= MUCH_LOWER * shown.ci_low,
                    format!(
                        "success {} masked, {} shown; needs masked's upper bound <= {MUCH_LOWER} x shown's lower bound = {:.2}",
                        show(masked),
                        show(shown),
                        MUCH_LOWER * shown.ci_low
                    ),
                )
            },
        ),
        compare(
            table,
            "after the masking curriculum: success without the teacher close to with it".into(),
            MASKING_STAGE,
            ("teacher masked", "teacher shown"),
            |masked, shown| {
                (
                    masked.ci_low >= CLOSE_SUCCESS * shown.ci_high,
                    format!(
                        "success {} masked, {} shown; needs masked's lower bound >= {CLOSE_SUCCESS} x shown's upper bound = {:.2}",
                        show(masked),
                        show(shown),
                        CLOSE_SUCCESS * shown.ci_high
                    ),
                )
            },
        ),
    ]
}

/// The opposite-goal teacher (appendix): the learner reads the goal from where the teacher
/// goes, so even a teacher heading elsewhere leaves it clearly below alone.
pub(super) fn opposite_checks(table: &Table) -> Vec<Check> {
    vec![clearly_below(
        table,
        "goal hidden, global view level 1: with the opposite-goal teacher (LAT) clearly below alone (LA)"
            .into(),
        "level 1",
        ("LAT opposite teacher", "LA (alone)"),
    )]
}

/// The checks of a figure's findings, from its table (`super::FIGURES`).
pub type Checks = fn(&Table) -> Vec<Check>;

/// How many jobs of the sweep in `file` are not done in `source`, of how many, and the sweep.
fn jobs_not_done(file: &Path, source: &Source, profile: Option<&str>) -> Result<(usize, usize, Sweep)> {
    let sweep = load_sweep(file, profile)?;
    let not_done = match source {
        Source::Runs(runs_dir) => sweep
            .jobs
            .iter()
            .filter(|job| job_state(&job_dir(runs_dir, &sweep, job), job) != JobState::Done)
            .count(),
        Source::Shipped(results_dir) => sweep
            .jobs
            .len()
            .saturating_sub(crate::shipped::read(results_dir, &sweep)?.jobs_done),
    };
    Ok((not_done, sweep.jobs.len(), sweep))
}

/// Every check, from the sweeps in `sweeps_dir` and their results in `source`. A sweep with
/// jobs not done yet is not checked (a finding is judged on every seed and variant), unless
/// `allow_incomplete`: then on the jobs done, each claim saying on how many.
pub fn verify(
    sweeps_dir: &Path,
    source: &Source,
    profile: Option<&str>,
    allow_incomplete: bool,
) -> Vec<Check> {
    let mut checks = Vec::new();
    for (figure, file, checks_of) in super::FIGURES.iter().filter_map(|f| {
        let file = std::path::Path::new(f.sweep?).file_name()?;
        Some((f.id, file, f.checks?))
    }) {
        let sweep = sweeps_dir.join(file);
        let not_run = |why: String| Check {
            claim: format!("the findings of {}", sweep.display()),
            evidence: String::new(),
            outcome: Outcome::NotRun(why),
        };
        let mut partial = None;
        match jobs_not_done(&sweep, source, profile) {
            Ok((0, _, _)) => {}
            Ok((not_done, jobs, _)) if allow_incomplete && not_done < jobs => {
                partial = Some(format!(" [on {} of its {jobs} jobs]", jobs - not_done));
            }
            Ok((not_done, jobs, resolved)) => {
                let runs_dir = match source {
                    Source::Runs(runs_dir) => runs_dir.as_path(),
                    Source::Shipped(_) => Path::new("runs"),
                };
                checks.push(not_run(format!(
                    "{not_done} of its {jobs} jobs are not done in {}; finish them (the sweep resumes):\n  {}{}",
                    source.describe(),
                    resolved.command_line("sweep", runs_dir),
                    if not_done < jobs { "\n(or check the jobs done with --allow-incomplete)" } else { "" }
                )));
                continue;
            }
            Err(e) => {
                checks.push(not_run(format!("{e:#}")));
                continue;
            }
        }
        match figure_table(figure, Some(&sweep), source, profile, None) {
            Ok(table) => checks.extend(checks_of(&table).into_iter().map(|mut check| {
                if let Some(note) = &partial {
                    check.claim.push_str(note);
                }
                check
            })),
            Err(e) => checks.push(not_run(format!("{e:#}"))),
        }
    }
    checks
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::FinalValue;

    fn curve(panel: &str, curve: &str, mean: f64, points: &[(f64, f64)]) -> CurveSummary {
        CurveSummary {
            panel: panel.into(),
            curve: curve.into(),
            value: FinalValue::of(vec![mean; 3]),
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
        use Outcome::{Fail, Pass};
        assert_eq!(outcomes(&checks), vec![Pass, Pass, Pass, Fail, Fail, Fail]);
        assert!(checks[3].evidence.contains("LAT 35.00") && checks[3].evidence.contains("30.00"));
        assert!(
            checks[4].evidence.contains("blind tour 16.9"),
            "{}",
            checks[4].evidence
        );
    }

    /// A check decides on the interval's end on the claim's side, not on the mean.
    #[test]
    fn checks_decide_on_the_intervals() {
        let spread = |panel: &str, name: &str, seeds: Vec<f64>| CurveSummary {
            panel: panel.into(),
            curve: name.into(),
            value: FinalValue::of(seeds),
            points: Vec::new(),
        };
        // Means 20 and 40 (20 <= 0.75 x 40), but LAT's seeds reach 29 and LA's go down to 31.
        let table = Table(vec![
            spread("p", "LAT", vec![11.0, 20.0, 29.0]),
            spread("p", "LA", vec![31.0, 40.0, 49.0]),
        ]);
        let c = clearly_below(&table, "claim".into(), "p", ("LAT", "LA"));
        assert_eq!(c.outcome, Outcome::Fail, "{}", c.evidence);
        let tight = Table(vec![
            spread("p", "LAT", vec![19.0, 20.0, 21.0]),
            spread("p", "LA", vec![39.0, 40.0, 41.0]),
        ]);
        let c = clearly_below(&tight, "claim".into(), "p", ("LAT", "LA"));
        assert_eq!(c.outcome, Outcome::Pass, "{}", c.evidence);
        // Near the blind tour (7.92 on level 0, so at most 9.9): a mean of 9 with a seed at 12 fails.
        let level_0 = Table(vec![
            spread("level 0", "LA", vec![6.0, 9.0, 12.0]),
            spread("level 0", "LAT", vec![6.0, 9.0, 12.0]),
        ]);
        assert_eq!(local_view_checks(&level_0)[1].outcome, Outcome::Fail);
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
            curve(
                TRANSFER_BEHAVIOUR,
                "LAT teacher hidden: left spawn room",
                0.2,
                &[],
            ),
            curve(
                TRANSFER_BEHAVIOUR,
                "LAGT teacher hidden: left spawn room",
                0.9,
                &[],
            ),
        ]);
        use Outcome::{Fail, Pass};
        assert_eq!(outcomes(&transfer_checks(&table)), vec![Pass, Fail, Pass, Fail]);
        let masking = |before, after| {
            Table(vec![
                curve(MASKING_BEFORE, "teacher masked", before, &[]),
                curve(MASKING_BEFORE, "teacher shown", 0.9, &[]),
                curve(MASKING_STAGE, "teacher masked", after, &[]),
                curve(MASKING_STAGE, "teacher shown", 0.9, &[]),
            ])
        };
        assert_eq!(outcomes(&masking_checks(&masking(0.2, 0.85))), vec![Pass, Pass]);
        assert_eq!(outcomes(&masking_checks(&masking(0.2, 0.5))), vec![Pass, Fail]);
        // Autonomous without the masking having mattered: the dependence check fails.
        assert_eq!(outcomes(&masking_checks(&masking(0.85, 0.85))), vec![Fail, Pass]);
    }
}
