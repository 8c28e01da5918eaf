//! `obslearn compare`: a rerun's curves beside the shipped ones. Every curve's final value from
//! the user's runs is put next to the shipped value with the seed spread of each, and the
//! curves that differ by more than seed noise are named. This is how a researcher checks that
//! their machine reproduces ours.

use std::path::Path;

use super::{FinalValue, Source, default_sweep, figure_ids, figure_table};

/// One curve in both tables.
pub struct Comparison {
    pub figure: String,
    pub panel: String,
    pub curve: String,
    pub shipped: FinalValue,
    pub yours: Option<FinalValue>,
}

impl Comparison {
    /// More apart than seed noise: the means differ by more than twice the standard error of
    /// their difference (Welch), or by more than 1% where both seed spreads are zero; or one
    /// side has no final value.
    pub fn differs(&self) -> bool {
        let Some(yours) = &self.yours else { return false };
        let (a, b) = (&self.shipped, yours);
        // A curve without a final value on one side (an unfinished job) is not a match.
        if !a.mean.is_finite() || !b.mean.is_finite() {
            return true;
        }
        let se = (a.std().powi(2) / a.seeds as f64 + b.std().powi(2) / b.seeds as f64).sqrt();
        (a.mean - b.mean).abs() > (2.0 * se).max(0.01 * a.mean.abs())
    }
}

/// What `compare` found: the comparisons, the figures that could not be compared (why), and
/// the notes on the data compared.
pub struct Report {
    pub comparisons: Vec<Comparison>,
    pub skipped: Vec<(String, String)>,
    pub notes: Vec<String>,
}

/// Every figure's curves from `shipped` against `yours`, the sweep files from `sweeps_dir`; only
/// the jobs of `seeds` on both sides where it names any.
pub fn compare(
    shipped: &Source,
    yours: &Source,
    sweeps_dir: &Path,
    profile: Option<&str>,
    seeds: &[u64],
) -> Report {
    let mut report = Report {
        comparisons: Vec::new(),
        skipped: Vec::new(),
        notes: Vec::new(),
    };
    for figure in figure_ids() {
        let Some(file) = default_sweep(figure).and_then(|s| Path::new(s).file_name()) else {
            continue;
        };
        let sweep_file = sweeps_dir.join(file);
        let sweep = Some(sweep_file.as_path());
        let theirs = match figure_table(figure, sweep, shipped, profile, seeds, None) {
            Ok((table, notes)) => {
                report
                    .notes
                    .extend(notes.into_iter().map(|n| format!("shipped: {n}")));
                table
            }
            Err(e) => {
                report
                    .skipped
                    .push((figure.to_owned(), format!("shipped: {e:#}")));
                continue;
            }
        };
        let ours = match figure_table(figure, sweep, yours, profile, seeds, None) {
            Ok((table, notes)) => {
                report
                    .notes
                    .extend(notes.into_iter().map(|n| format!("yours: {n}")));
                Some(table)
            }
            Err(e) => {
                report.skipped.push((figure.to_owned(), format!("yours: {e:#}")));
                None
            }
        };
        for row in &theirs.0 {
            report.comparisons.push(Comparison {
                figure: figure.to_owned(),
                panel: row.panel.clone(),
                curve: row.curve.clone(),
                shipped: row.value.clone(),
                yours: ours
                    .as_ref()
                    .and_then(|t| t.get(&row.panel, &row.curve))
                    .map(|r| r.value.clone()),
            });
        }
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    fn comparison(shipped: Vec<f64>, yours: Vec<f64>) -> Comparison {
        Comparison {
            figure: "2".into(),
            panel: "feed-forward".into(),
            curve: "LAT".into(),
            shipped: FinalValue::of(shipped),
            yours: Some(FinalValue::of(yours)),
        }
    }

    #[test]
    fn differs_beyond_seed_noise_only() {
        // The same numbers: a reproduction.
        assert!(!comparison(vec![10.0, 12.0, 14.0], vec![10.0, 12.0, 14.0]).differs());
        // Within two standard errors of the difference (sd 2 each, n 3: 2 SE = 3.27).
        assert!(!comparison(vec![10.0, 12.0, 14.0], vec![12.0, 14.0, 16.0]).differs());
        assert!(comparison(vec![10.0, 12.0, 14.0], vec![16.0, 18.0, 20.0]).differs());
        // No spread at all: more than 1% apart differs.
        assert!(!comparison(vec![10.0; 3], vec![10.05; 3]).differs());
        assert!(comparison(vec![10.0; 3], vec![10.2; 3]).differs());
        // A curve missing from your runs is not a difference (it is reported as missing).
        let mut missing = comparison(vec![10.0; 3], vec![]);
        missing.yours = None;
        assert!(!missing.differs());
    }
}
