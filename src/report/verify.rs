//! `obslearn verify`: the paper's findings as checks over the collected tables. Each check
//! prints the numbers behind it; a finding that does not hold is a failed check, never tuned
//! away. The margins are the constants below, one set for every profile.

use std::path::Path;

use anyhow::Result;

use super::{CurveSummary, FinalValue, Source, Table, figure_table};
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

pub(crate) fn check(claim: String, evidence: String, pass: bool) -> Check {
    Check {
        claim,
        evidence,
        outcome: if pass { Outcome::Pass } else { Outcome::Fail },
    }
}

/// The final value of a curve, or why there is none.
pub(crate) fn final_value<'a>(table: &'a Table, panel: &str, curve: &str) -> Result<&'a FinalValue, String> {
    match table.get(panel, curve) {
        Some(CurveSummary { value, .. }) if value.mean.is_finite() => Ok(value),
        _ => Err(format!("no final value for {curve} in panel `{panel}`")),
    }
}

/// A final value as the checks print it: mean [95% interval] over n seeds.
pub(crate) fn show(v: &FinalValue) -> String {
    format!(
        "{:.2} [{:.2}, {:.2}] (n={})",
        v.mean, v.ci_low, v.ci_high, v.seeds
    )
}

/// `claim` holds when `holds(a, b)` for the final values of curves `a` and `b` of `panel`.
pub(crate) fn compare(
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
pub(crate) fn judge(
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
pub(crate) fn clearly_below(table: &Table, claim: String, panel: &str, (lat, la): (&str, &str)) -> Check {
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
pub(crate) fn within_margin(table: &Table, claim: String, panel: &str, (a, b): (&str, &str)) -> Check {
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
pub(crate) fn below_blind_tour(
    table: &Table,
    claim: String,
    panel: &str,
    curve: &str,
    level: Level,
) -> Check {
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

/// The panels of a table in their order.
pub(crate) fn panels(table: &Table) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for r in &table.0 {
        if !out.contains(&r.panel) {
            out.push(r.panel.clone());
        }
    }
    out
}

/// What the paper-profile checks (`paper`, from the shipped results) say of `check`, made at
/// another scale, where the two disagree: a finding that fails here and holds there needs the
/// paper profile; one that passes here and fails there does not hold at the paper's scale.
pub fn against_paper_scale(check: &Check, paper: &[Check]) -> Option<String> {
    // A check on part of a sweep carries " [on N of its M jobs]" after its claim.
    let bare = |claim: &str| claim.split(" [on ").next().unwrap_or(claim).to_owned();
    let at_paper = paper.iter().find(|p| bare(&p.claim) == bare(&check.claim))?;
    let on_part = at_paper.claim.strip_prefix(&bare(&at_paper.claim)).unwrap_or("");
    match (&check.outcome, &at_paper.outcome) {
        (Outcome::Fail, Outcome::Pass) => Some(format!(
            "holds in the shipped paper-profile results{on_part}: this finding needs the paper profile"
        )),
        (Outcome::Pass, Outcome::Fail) => Some(format!(
            "fails in the shipped paper-profile results{on_part}: it does not hold at the paper's scale"
        )),
        _ => None,
    }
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
/// `allow_incomplete`: then on the jobs done, each claim saying on how many. Also the notes on
/// the data checked (`Loaded::notes`), each once.
pub fn verify(
    sweeps_dir: &Path,
    source: &Source,
    profile: Option<&str>,
    allow_incomplete: bool,
) -> (Vec<Check>, Vec<String>) {
    let (figures, notes) = verify_figures(sweeps_dir, source, profile, allow_incomplete);
    (figures.into_iter().flat_map(|f| f.checks).collect(), notes)
}

/// The checks of one figure's findings (`super::FIGURES`).
pub struct FigureChecks {
    pub figure: &'static str,
    pub checks: Vec<Check>,
}

/// `verify`'s checks grouped by the figure whose findings they are, in `super::FIGURES`' order.
pub fn verify_figures(
    sweeps_dir: &Path,
    source: &Source,
    profile: Option<&str>,
    allow_incomplete: bool,
) -> (Vec<FigureChecks>, Vec<String>) {
    let mut figures = Vec::new();
    let mut notes: Vec<String> = Vec::new();
    for (figure, file, checks_of) in super::FIGURES.iter().filter_map(|f| {
        let file = std::path::Path::new(f.sweep?).file_name()?;
        Some((f.id, file, f.checks?))
    }) {
        let mut checks = Vec::new();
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
                figures.push(FigureChecks { figure, checks });
                continue;
            }
            Err(e) => {
                checks.push(not_run(format!("{e:#}")));
                figures.push(FigureChecks { figure, checks });
                continue;
            }
        }
        match figure_table(figure, Some(&sweep), source, profile, &[], None) {
            Ok((table, new_notes)) => {
                notes.extend(
                    new_notes
                        .into_iter()
                        .filter(|n| !notes.contains(n))
                        .collect::<Vec<_>>(),
                );
                checks.extend(checks_of(&table).into_iter().map(|mut check| {
                    if let Some(note) = &partial {
                        check.claim.push_str(note);
                    }
                    check
                }))
            }
            Err(e) => checks.push(not_run(format!("{e:#}"))),
        }
        figures.push(FigureChecks { figure, checks });
    }
    (figures, notes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::{FinalValue, MASKING_BEFORE, MASKING_STAGE, TRANSFER_BEHAVIOUR};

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
    fn quick_checks_are_marked_where_the_paper_scale_disagrees() {
        let at = |claim: &str, pass| check(claim.into(), String::new(), pass);
        let paper = vec![
            at("LAT below LA [on 36 of its 60 jobs]", true),
            at("LAGT matches LAG", false),
            at("LA near the tour", true),
        ];
        let needs_paper = against_paper_scale(&at("LAT below LA", false), &paper).unwrap();
        assert!(needs_paper.contains("needs the paper profile"), "{needs_paper}");
        assert!(needs_paper.contains("[on 36 of its 60 jobs]"), "{needs_paper}");
        let not_at_paper = against_paper_scale(&at("LAGT matches LAG", true), &paper).unwrap();
        assert!(not_at_paper.contains("does not hold at the paper's scale"));
        assert_eq!(against_paper_scale(&at("LA near the tour", true), &paper), None);
        assert_eq!(
            against_paper_scale(&at("a claim the paper has not", false), &paper),
            None
        );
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
        let checks = crate::report::figures::global_view::checks(&table);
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
        assert_eq!(
            crate::report::figures::local_view::checks(&level_0)[1].outcome,
            Outcome::Fail
        );
    }

    #[test]
    fn a_missing_curve_fails_and_says_which() {
        let table = Table(vec![curve("feed-forward", "LA", 40.0, &[])]);
        let checks = crate::report::figures::global_view::checks(&table);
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
        let checks = crate::report::figures::curriculum::checks(&Table(rows));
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
        assert_eq!(
            outcomes(&crate::report::figures::transfer::checks(&table)),
            vec![Pass, Fail, Pass, Fail]
        );
        let masking = |before, after| {
            Table(vec![
                curve(MASKING_BEFORE, "teacher masked", before, &[]),
                curve(MASKING_BEFORE, "teacher shown", 0.9, &[]),
                curve(MASKING_STAGE, "teacher masked", after, &[]),
                curve(MASKING_STAGE, "teacher shown", 0.9, &[]),
            ])
        };
        assert_eq!(
            outcomes(&crate::report::figures::masking::checks(&masking(0.2, 0.85))),
            vec![Pass, Pass]
        );
        assert_eq!(
            outcomes(&crate::report::figures::masking::checks(&masking(0.2, 0.5))),
            vec![Pass, Fail]
        );
        // Autonomous without the masking having mattered: the dependence check fails.
        assert_eq!(
            outcomes(&crate::report::figures::masking::checks(&masking(0.85, 0.85))),
            vec![Fail, Pass]
        );
    }
}
