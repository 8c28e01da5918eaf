//! The masking figure: success with the teacher shown and masked during the masking stage,
//! and (in the CSV, `MASKING_BEFORE`) at the end of the stage before.

use std::collections::BTreeMap;

use anyhow::Result;

use super::Input;
use crate::report::plot::{Content, PANEL_SIZE, save};
use crate::report::verify::{CLOSE_SUCCESS, Check, MUCH_LOWER, compare, show};
use crate::report::{
    FinalValue, GREEN, MASKING_BEFORE, MASKING_STAGE, RED, Samples, Table, panel, string_columns,
};
use crate::results::column_f64;

pub fn table(input: &Input) -> Result<Table> {
    let mut table = Table::default();
    let data = input.load()?;
    let v = &data.evaluations;
    let [stages, shown, seeds] = string_columns(v, ["stage", "teacher_shown", "seed"])?;
    let (xs, success) = (column_f64(v, "global_step")?, column_f64(v, "success_rate")?);
    let last = stages
        .iter()
        .filter_map(|s| s.parse::<u32>().ok())
        .max()
        .unwrap_or(0)
        .to_string();
    // The dependence before masking: the last evaluation of the stage before, the
    // teacher shown and masked in the same evaluation.
    let before = last
        .parse::<u32>()
        .unwrap_or(0)
        .checked_sub(1)
        .map(|s| s.to_string());
    let mut before_final: BTreeMap<(&str, &str), (f64, f64)> = BTreeMap::new();
    for i in 0..v.height() {
        if Some(&stages[i]) == before.as_ref() {
            let label = if shown[i] == "true" {
                "teacher shown"
            } else {
                "teacher masked"
            };
            let entry = before_final
                .entry((label, seeds[i].as_str()))
                .or_insert((f64::MIN, 0.0));
            if xs[i] >= entry.0 {
                *entry = (xs[i], success[i]);
            }
        }
    }
    for label in ["teacher masked", "teacher shown"] {
        let per_seed: Vec<f64> = before_final
            .iter()
            .filter(|((l, _), _)| *l == label)
            .map(|(_, &(_, y))| y)
            .collect();
        if !per_seed.is_empty() {
            table.row(MASKING_BEFORE, label, &FinalValue::of(per_seed), Vec::new());
        }
    }
    // x: steps into the masking stage, which starts where each seed's stage before
    // ended (its last evaluation), so that the final value, the last 10% of x, is the
    // stage's end and the marks fall where the masking probability changes.
    let mut stage_start: BTreeMap<&str, f64> = before_final
        .iter()
        .map(|((_, seed), &(x, _))| (*seed, x))
        .collect();
    // A seed without a stage before: from its first evaluation in the stage.
    let mut first_seen: BTreeMap<&str, f64> = BTreeMap::new();
    for i in (0..v.height()).filter(|&i| stages[i] == last) {
        let first = first_seen.entry(seeds[i].as_str()).or_insert(f64::INFINITY);
        *first = first.min(xs[i]);
    }
    for (seed, first) in first_seen {
        stage_start.entry(seed).or_insert(first);
    }
    let mut samples = Samples::default();
    for i in 0..v.height() {
        if stages[i] == last {
            samples.push(
                if shown[i] == "true" {
                    "teacher shown"
                } else {
                    "teacher masked"
                },
                &seeds[i],
                (xs[i] - stage_start[seeds[i].as_str()], success[i], 1.0),
            );
        }
    }
    // Step 0 of the masking stage is the network the stage before ended with: its last
    // evaluation starts each curve, so the figure shows where masking began.
    for ((label, seed), &(_, y)) in &before_final {
        samples.push(label, seed, (0.0, y, 1.0));
    }
    let style = |label: &str| (if label.contains("shown") { GREEN } else { RED }, true);
    let before_references = ["teacher shown", "teacher masked"]
        .into_iter()
        .filter_map(|label| {
            let row = table.get(MASKING_BEFORE, label)?;
            Some((format!("before masking, {}", &label[8..]), row.value.mean))
        })
        .collect();
    let mut p = panel(
        MASKING_STAGE.into(),
        "steps into the masking stage",
        "success rate",
        &samples,
        before_references,
        &style,
        &mut table,
    );
    if let Some(stage) = data
        .sweep
        .jobs
        .first()
        .and_then(|job| job.config.curriculum.last())
    {
        let quarter = stage.steps as f64 / stage.masking.len().max(1) as f64;
        p.marks = (stage.masking.iter().enumerate())
            .map(|(i, probability)| (i as f64 * quarter, format!("p = {probability}")))
            .collect();
    }
    let caption = "Teacher-masking curriculum: evaluation success with the teacher shown and masked during the masking stage, whose masking probability p changes at each dotted line; step 0 and dashed: the same two evaluations at the end of the stage before (the network the stage starts from); line: mean over seeds; band: 95% bootstrap interval over seeds.";
    if let Some(stem) = input.stem {
        save(
            stem,
            caption,
            &Content::Panels(std::slice::from_ref(&p)),
            PANEL_SIZE,
        )?;
    }
    Ok(table)
}

/// Teacher masking: before it, the learner depends on the teacher (success with it hidden far
/// below success with it shown, in the same evaluations); afterwards, success without the
/// teacher close to success with it. Without the first, the second would not show masking did
/// anything.
pub fn checks(table: &Table) -> Vec<Check> {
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
