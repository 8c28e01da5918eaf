//! The results page, `README.md` beside the figures `obslearn report --all` draws: per figure
//! its image, what it shows and the paper's findings on it as `verify` judges them, with the
//! numbers. It is written from the same tables as the figures, so it cannot drift from them.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;

use super::verify::{Check, Outcome, against_paper_scale, verify, verify_figures};
use super::{FIGURES, Source};

/// Writes `folder/README.md` for the figures of `profile` from `source`; returns its path.
pub fn write(folder: &Path, source: &Source, sweeps_dir: &Path, profile: Option<&str>) -> Result<PathBuf> {
    let page = folder.join("README.md");
    let text = render(folder, source, sweeps_dir, profile);
    crate::atomic::replace_file(&page, |file| {
        Ok(std::io::Write::write_all(file, text.as_bytes())?)
    })?;
    Ok(page)
}

/// The page's text.
pub fn render(folder: &Path, source: &Source, sweeps_dir: &Path, profile: Option<&str>) -> String {
    let (by_figure, _) = verify_figures(sweeps_dir, source, profile, true);
    // At another scale, each check says where the paper profile's shipped results judge it
    // otherwise, as `verify` does.
    let paper_checks = match (profile, source) {
        (Some("paper"), _) | (_, Source::Runs(_)) => Vec::new(),
        (_, Source::Shipped(results)) => {
            verify(sweeps_dir, &Source::Shipped(results.clone()), Some("paper"), true).0
        }
    };
    let up = "../".repeat(folder.components().count());
    let profile_name = profile.unwrap_or("default");
    let mut out = String::new();
    let _ = writeln!(out, "# Results: the {profile_name} profile\n");
    let _ = writeln!(
        out,
        "Written by `obslearn report --all{}` from {}, with the figures beside it; do not edit it \
         by hand. Each check is one of `obslearn verify`'s: the paper's finding, the numbers behind \
         the verdict (final value: per seed the episode-weighted mean over the last 10% of \
         training, then the mean over seeds [95% interval] (n seeds)), and PASS or FAIL. What \
         the numbers mean: [README]({up}README.md#what-the-numbers-mean). Why the harness and \
         the paper disagree where they do: [docs/fidelity.md]({up}docs/fidelity.md).\n",
        profile.map(|p| format!(" --profile {p}")).unwrap_or_default(),
        source.describe(),
    );
    for figure in FIGURES.iter() {
        if !folder.join(format!("figure-{}.png", figure.id)).is_file() {
            continue;
        }
        let _ = writeln!(out, "## Figure {}: {}\n", figure.id, figure.shows);
        let _ = writeln!(out, "![figure {0}](figure-{0}.png)\n", figure.id);
        let _ = writeln!(
            out,
            "Final values: [figure-{0}.csv](figure-{0}.csv). Drawn with `obslearn report --figure {0}{1}`.\n",
            figure.id,
            profile.map(|p| format!(" --profile {p}")).unwrap_or_default()
        );
        let checks = by_figure
            .iter()
            .find(|f| f.figure == figure.id)
            .map_or(&[][..], |f| &f.checks[..]);
        if checks.is_empty() {
            continue;
        }
        let _ = writeln!(out, "| verdict | finding | the numbers |\n|---|---|---|");
        for check in checks {
            let _ = writeln!(out, "{}", row(check, &paper_checks));
        }
        out.push('\n');
    }
    out
}

/// One check as a table row.
fn row(check: &Check, paper_checks: &[Check]) -> String {
    let (verdict, numbers) = match &check.outcome {
        Outcome::Pass => ("PASS", check.evidence.clone()),
        Outcome::Fail => ("FAIL", check.evidence.clone()),
        Outcome::NotRun(why) => ("NOT RUN", why.clone()),
    };
    let numbers = match against_paper_scale(check, paper_checks) {
        Some(note) => format!("{numbers}; {note}"),
        None => numbers,
    };
    format!("| {verdict} | {} | {} |", cell(&check.claim), cell(&numbers))
}

/// Text for a table cell: no line breaks, no bare column separators.
fn cell(text: &str) -> String {
    text.replace('|', "\\|").replace('\n', "<br>")
}
