//! Figure 2: global view, level 1, the four variants; feed-forward and LSTM-32 panels.

use anyhow::Result;

use super::{Input, curve_figure};
use crate::report::{Table, column_strings, episode_panels, variant_style};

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
