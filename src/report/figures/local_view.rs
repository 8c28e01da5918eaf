//! Figure 4: local view, the curriculum over levels 0-3, the four variants.

use anyhow::Result;

use super::{Input, curve_figure};
use crate::report::{Table, episode_panels, variant_style};

pub fn table(input: &Input) -> Result<Table> {
    let title = "Figure 4: local view, curriculum over levels 0-3";
    curve_figure(input, title, true, |e, channels, levels, table| {
        let panel_of = |i: usize| Some((format!("level {}", levels[i]), levels[i]));
        episode_panels(e, &panel_of, &|i| channels[i].clone(), &variant_style, table)
    })
}
