//! Figure 3: global view, LSTM-32, levels 2 and 3: the curriculum against learning from
//! scratch (blue: dark with the teacher, light without).

use anyhow::Result;

use super::{Input, curve_figure};
use crate::report::CurveSummary;
use crate::report::verify::{Check, TARGET_OVER_ORACLE, check, clearly_below};
use crate::report::{BLUE, GREEN, LIGHT_BLUE, Table, column_strings, episode_panels, variant_style};
use crate::world::Level;
use crate::world::reference::reference;

pub fn table(input: &Input) -> Result<Table> {
    let title = "Figure 3: global view, LSTM-32, curriculum against from scratch";
    curve_figure(input, title, true, |e, channels, levels, table| {
        let schedule = column_strings(e, "schedule")?;
        let panel_of =
            |i: usize| (levels[i] != Level::L1).then(|| (format!("level {}", levels[i]), levels[i]));
        let curve = |i: usize| {
            if schedule[i] == "curriculum" {
                format!("{} curriculum", channels[i])
            } else {
                format!("{} scratch", channels[i])
            }
        };
        let style = |label: &str| {
            let (color, bold) = variant_style(label.split(' ').next().unwrap_or(""));
            let scratch = if color == GREEN { BLUE } else { LIGHT_BLUE };
            (
                if label.ends_with("scratch") {
                    scratch
                } else {
                    color
                },
                bold,
            )
        };
        episode_panels(e, &panel_of, &curve, &style, table)
    })
}

/// First x from which the curve's mean over seeds is at most `target` in that bin and the
/// next (one lucky bin does not count).
fn steps_to_reach(curve: &CurveSummary, target: f64) -> Option<f64> {
    let p = &curve.points;
    (0..p.len())
        .find(|&i| p[i].1 <= target && p.get(i + 1).is_none_or(|next| next.1 <= target))
        .map(|i| p[i].0)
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

/// Global curriculum (figure 3): LAT below LA on levels 2 and 3, and the curriculum reaching a
/// fixed level of performance sooner than training from scratch.
pub fn checks(table: &Table) -> Vec<Check> {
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
