//! Figure 4: local view, the curriculum over levels 0-3, the four variants.

use anyhow::Result;

use super::{Input, curve_figure};
use crate::report::verify::{Check, MATCHES, NEAR_BLIND_TOUR, compare, judge, show, within_margin};
use crate::report::{Table, episode_panels, variant_style};
use crate::world::Level;
use crate::world::reference::reference;

pub fn table(input: &Input) -> Result<Table> {
    let title = "Figure 4: local view, curriculum over levels 0-3";
    curve_figure(input, title, true, |e, channels, levels, table| {
        let panel_of = |i: usize| Some((format!("level {}", levels[i]), levels[i]));
        episode_panels(e, &panel_of, &|i| channels[i].clone(), &variant_style, table)
    })
}

/// Local view curriculum (figure 4): on level 0 the teacher gives no benefit (a lone learner
/// tours the four corners); on levels 1-3 with the teacher matches or beats alone, and on the
/// larger levels 2-3 the teacher without the goal (LAT) matches or beats the goal without the
/// teacher (LAG), as the paper finds.
pub fn checks(table: &Table) -> Vec<Check> {
    let mut checks = vec![
        within_margin(
            table,
            "local view level 0: the teacher gives no benefit (LAT within a small margin of LA)".into(),
            "level 0",
            ("LAT", "LA"),
        ),
        judge(
            table,
            "local view level 0: alone (LA) ends near the best blind tour".into(),
            "level 0",
            "LA",
            |v| {
                let tour = reference(Level::L0).blind_tour.unwrap_or(f64::NAN);
                (
                    v.ci_high <= NEAR_BLIND_TOUR * tour,
                    format!(
                        "LA {} steps; needs its upper bound <= {NEAR_BLIND_TOUR} x the blind tour {tour:.2} = {:.2}",
                        show(v),
                        NEAR_BLIND_TOUR * tour
                    ),
                )
            },
        ),
    ];
    for level in [Level::L1, Level::L2, Level::L3] {
        let panel = format!("level {level}");
        let teacher_against_goal = (level != Level::L1).then_some(("LAT", "LAG"));
        for (with, alone) in [("LAT", "LA"), ("LAGT", "LAG")]
            .into_iter()
            .chain(teacher_against_goal)
        {
            checks.push(compare(
                table,
                format!("local view level {level}: {with} matches or beats {alone}"),
                &panel,
                (with, alone),
                |w, a| {
                    (
                        w.ci_high <= MATCHES * a.ci_low,
                        format!(
                            "{with} {} steps, {alone} {}; needs {with}'s upper bound <= {MATCHES} x {alone}'s lower bound = {:.2}",
                            show(w),
                            show(a),
                            MATCHES * a.ci_low
                        ),
                    )
                },
            ));
        }
    }
    checks
}
