//! Figure 2: global view, level 1, the four variants; feed-forward and LSTM-32 panels.

use anyhow::Result;

use super::{Input, curve_figure};
use crate::report::verify::{Check, below_blind_tour, clearly_below, panels, within_margin};
use crate::report::{Table, column_strings, episode_panels, variant_style};
use crate::world::Level;

pub fn table(input: &Input) -> Result<Table> {
    curve_figure(
        input,
        "Figure 2: global view, level 1",
        false,
        |e, channels, levels, table| {
            let memory = column_strings(e, "memory")?;
            let panel_of = |i: usize| {
                Some((
                    if memory[i] == "0" {
                        "feed-forward".to_owned()
                    } else {
                        format!("LSTM-{}", memory[i])
                    },
                    levels[i],
                ))
            };
            episode_panels(e, &panel_of, &|i| channels[i].clone(), &variant_style, table)
        },
    )
}

/// Global view, level 1 (figure 2): both panels.
pub fn checks(table: &Table) -> Vec<Check> {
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
