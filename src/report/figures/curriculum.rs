//! Figure 3: global view, LSTM-32, levels 2 and 3: the curriculum against learning from
//! scratch (blue: dark with the teacher, light without).

use anyhow::Result;

use super::{Input, curve_figure};
use crate::report::{BLUE, GREEN, LIGHT_BLUE, Table, column_strings, episode_panels, variant_style};
use crate::world::Level;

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
