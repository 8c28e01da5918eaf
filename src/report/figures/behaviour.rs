//! The behaviour figure: at the end of the local-view curriculum, the fractions of
//! `BEHAVIOUR_FRACTIONS` per variant, the teacher shown and masked.

use std::collections::BTreeMap;

use anyhow::Result;
use polars::prelude::DataFrame;

use super::Input;
use crate::report::plot::{Bar, BarGroup, BarPanel, Content, PANEL_SIZE, save};
use crate::report::{FinalValue, Table, in_paper_order, push_grouped, string_columns, tint, variant_style};
use crate::results::column_f64;

pub fn table(input: &Input) -> Result<Table> {
    let mut table = Table::default();
    let data = input.load()?;
    let panels = behaviour_panels(&data.evaluations, &mut table)?;
    let caption = "Behaviour at the end of the local-view curriculum (level 3): the last evaluation of each job, the teacher shown and (for the variants that see it) masked; bar: mean over seeds, whisker: 95% bootstrap interval over seeds.";
    if let Some(stem) = input.stem {
        save(
            stem,
            caption,
            &Content::Bars(&panels),
            (PANEL_SIZE.0 * panels.len() as u32, PANEL_SIZE.1),
        )?;
    }
    Ok(table)
}

/// The behaviour figure: per variant and teacher shown / masked, the fractions of
/// `BEHAVIOUR_FRACTIONS` at the last evaluation of the last stage of each job.
fn behaviour_panels(v: &DataFrame, table: &mut Table) -> Result<Vec<BarPanel>> {
    let stages = column_f64(v, "stage")?;
    let [channels, shown, seeds] = string_columns(v, ["channels", "teacher_shown", "seed"])?;
    let steps = column_f64(v, "global_step")?;
    let last_stage = stages.iter().copied().fold(0.0, f64::max);
    let mut panels = Vec::new();
    for (column, title) in BEHAVIOUR_FRACTIONS {
        let values = column_f64(v, column)?;
        // (variant, shown) -> seed -> (step, value) of its last evaluation
        let mut last: BTreeMap<(String, String), BTreeMap<String, (f64, f64)>> = BTreeMap::new();
        for i in (0..v.height()).filter(|&i| stages[i] == last_stage) {
            let entry = last
                .entry((channels[i].clone(), shown[i].clone()))
                .or_default()
                .entry(seeds[i].clone())
                .or_insert((f64::MIN, 0.0));
            if steps[i] >= entry.0 {
                *entry = (steps[i], values[i]);
            }
        }
        // Variants in the paper's order, the teacher shown before masked.
        let keys = in_paper_order(&last);
        let mut groups: Vec<BarGroup> = Vec::new();
        for key in keys {
            let value = FinalValue::of(last[key].values().map(|&(_, y)| y).collect());
            let shown = key.1 == "true";
            let label = format!("{} {}", key.0, if shown { "shown" } else { "masked" });
            table.row(title, &label, &value, Vec::new());
            let (color, _) = variant_style(&key.0);
            let bar = Bar {
                label: if shown { "shown" } else { "masked" }.into(),
                color: if shown { color } else { tint(color) },
                mean: value.mean,
                low: value.ci_low,
                high: value.ci_high,
            };
            push_grouped(&mut groups, &key.0, bar);
        }
        panels.push(BarPanel {
            title: title.to_owned(),
            y_label: "fraction".into(),
            groups,
            references: Vec::new(),
        });
    }
    Ok(panels)
}

/// The behaviour columns drawn as fractions: (column, panel title).
const BEHAVIOUR_FRACTIONS: [(&str, &str); 2] = [
    ("teacher_in_window", "teacher inside the 7x7 window (of steps)"),
    ("left_spawn_room", "learner left the spawn room (of episodes)"),
];
