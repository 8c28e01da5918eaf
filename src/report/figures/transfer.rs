//! The transfer figure: zero-shot success on rooms9 (no learning), the teacher shown and
//! hidden, and the behaviour behind it in the CSV (`TRANSFER_BEHAVIOUR`).

use std::collections::BTreeMap;

use anyhow::{Result, bail};

use super::Input;
use crate::report::plot::{Bar, BarGroup, BarPanel, Content, PANEL_SIZE, save};
use crate::report::verify::{Check, HIGH_SUCCESS, MUCH_LOWER, STAYS_IN_SPAWN_ROOM, compare, judge, show};
use crate::report::{
    CHANCE_EPISODES, FinalValue, GREEN, RED, TRANSFER_BEHAVIOUR, Table, in_paper_order, push_grouped,
    string_columns,
};
use crate::results::column_f64;
use crate::world::Level;

pub fn table(input: &Input) -> Result<Table> {
    let mut table = Table::default();
    let data = input.load()?;
    let v = &data.evaluations;
    let [levels, channels, shown, seeds] = string_columns(v, ["level", "channels", "teacher_shown", "seed"])?;
    let success = column_f64(v, "success_rate")?;
    let left_spawn_room = column_f64(v, "left_spawn_room")?;
    let in_window = column_f64(v, "teacher_in_window")?;
    let mut groups: BTreeMap<(String, String), BTreeMap<String, f64>> = BTreeMap::new();
    let mut behaviour: BTreeMap<String, BTreeMap<String, f64>> = BTreeMap::new();
    for i in 0..v.height() {
        if levels[i] == "rooms9" {
            groups
                .entry((channels[i].clone(), shown[i].clone()))
                .or_default()
                .insert(seeds[i].clone(), success[i]);
            let teacher = if shown[i] == "true" { "shown" } else { "hidden" };
            for (what, value) in [
                ("left spawn room", left_spawn_room[i]),
                ("teacher in window", in_window[i]),
            ] {
                behaviour
                    .entry(format!("{} teacher {teacher}: {what}", channels[i]))
                    .or_default()
                    .insert(seeds[i].clone(), value);
            }
        }
    }
    // The behaviour behind the success rates (fractions of episodes and of steps).
    for (label, per_seed) in &behaviour {
        table.row(
            TRANSFER_BEHAVIOUR,
            label,
            &FinalValue::of(per_seed.values().copied().collect()),
            Vec::new(),
        );
    }
    if groups.is_empty() {
        bail!(
            "the transfer sweep has no rooms9 evaluation yet (its last stage); finish it with `obslearn sweep {}`",
            input.sweep_file.display()
        );
    }
    // Variants in the paper's order, the teacher shown before hidden.
    let mut bar_groups: Vec<BarGroup> = Vec::new();
    let keys = in_paper_order(&groups);
    for key in keys {
        let value = FinalValue::of(groups[key].values().copied().collect());
        let shown = key.1 == "true";
        let condition = if shown { "shown" } else { "hidden" };
        table.row(
            "rooms9",
            &format!("{} teacher {condition}", key.0),
            &value,
            Vec::new(),
        );
        let bar = Bar {
            label: format!("teacher {condition}"),
            color: if shown { GREEN } else { RED },
            mean: value.mean,
            low: value.ci_low,
            high: value.ci_high,
        };
        push_grouped(&mut bar_groups, &key.0, bar);
    }
    let chance = crate::world::reference::random_policy_success(Level::ROOMS9, CHANCE_EPISODES);
    let seeds_per_bar = groups.values().map(BTreeMap::len).max().unwrap_or(0);
    let episodes = data
        .sweep
        .jobs
        .first()
        .map_or(0, |job| job.config.evaluation.episodes);
    let caption = format!(
        "Zero-shot transfer to rooms9 (no learning): success rate; bar: mean over {seeds_per_bar} seeds of each seed's rate over {episodes} evaluation episodes, whisker: 95% bootstrap interval over seeds; dashed: the uniform random policy ({CHANCE_EPISODES} episodes)."
    );
    if let Some(stem) = input.stem {
        let panel = BarPanel {
            title: "Transfer to rooms9".into(),
            y_label: "success rate".into(),
            groups: bar_groups,
            references: vec![("random policy".into(), chance)],
        };
        save(
            stem,
            &caption,
            &Content::Bars(std::slice::from_ref(&panel)),
            PANEL_SIZE,
        )?;
    }
    Ok(table)
}

/// Zero-shot transfer to rooms9: high success with the teacher, much lower without; and
/// without it the learner is lost, "not even attempting to leave the spawning room".
pub fn checks(table: &Table) -> Vec<Check> {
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
