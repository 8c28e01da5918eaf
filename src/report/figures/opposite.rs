//! The appendix's negatively correlated teacher: global view, level 1, LAT with the
//! opposite-goal teacher (purple) against the ordinary teacher and the lone learner.

use anyhow::Result;

use super::{Input, curve_figure};
use crate::report::verify::{Check, clearly_below};
use crate::report::{PURPLE, Table, column_strings, episode_panels, variant_style};
use crate::world::Channels;

pub fn table(input: &Input) -> Result<Table> {
    // The paper promises these results "in the Appendix" but has none: this is the project's
    // own extension, and the caption says so.
    let title = "This project's extension (no figure in the paper): a negatively correlated (opposite-goal) teacher, global view";
    curve_figure(input, title, false, |e, channels, levels, table| {
        let teacher = column_strings(e, "teacher")?;
        // LA cannot see the teacher, so its jobs beside the opposite teacher are more seeds of
        // the same variant: one LA curve, from its "same" jobs, so that seeds are not merged.
        let panel_of = |i: usize| {
            (channels[i] != Channels::LA.to_string() || teacher[i] == "same")
                .then(|| (format!("level {}", levels[i]), levels[i]))
        };
        let curve = |i: usize| {
            if Channels::LA.to_string() == channels[i] {
                "LA (alone)".to_owned()
            } else {
                format!("{} {} teacher", channels[i], teacher[i])
            }
        };
        let style = |label: &str| {
            if label.contains("opposite") {
                (PURPLE, false)
            } else {
                variant_style(label.split(' ').next().unwrap_or(""))
            }
        };
        episode_panels(e, &panel_of, &curve, &style, table)
    })
}

/// The opposite-goal teacher (appendix): the learner reads the goal from where the teacher
/// goes, so even a teacher heading elsewhere leaves it clearly below alone.
pub fn checks(table: &Table) -> Vec<Check> {
    vec![clearly_below(
        table,
        "goal hidden, global view level 1: with the opposite-goal teacher (LAT) clearly below alone (LA)"
            .into(),
        "level 1",
        ("LAT opposite teacher", "LA (alone)"),
    )]
}
