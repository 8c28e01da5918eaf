//! `obslearn compare`: a rerun's curves beside the shipped ones. Every curve's final value from
//! the user's runs is put next to the shipped value with the seed spread of each, and each
//! curve is judged: identical, within seed noise (Welch's t-test, Holm-corrected over every
//! curve tested), differing, or not to be judged from one seed a side. This is how a researcher checks that
//! their machine reproduces ours.

use std::path::Path;

use super::exact::{ExactCheck, exact_check};
use super::{FinalValue, Source, default_sweep, figure_ids, figure_table, stats};

/// How a curve of your runs stands against the shipped one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Every seed's final value equal: the same arithmetic on the same jobs.
    Identical,
    /// Apart by no more than seed noise: Welch's test not rejected after Holm's correction
    /// over every curve tested, or within 1% where neither side has any spread.
    WithinNoise,
    Differs,
    /// Too few seeds: one on a side, and no shipped spread over seeds to judge noise by.
    CannotJudge,
    /// Not in your runs.
    Missing,
}

/// The family-wise level of `compare`'s tests, over all the curves it tests.
pub const ALPHA: f64 = 0.05;

/// One curve in both tables.
pub struct Comparison {
    pub figure: String,
    pub panel: String,
    pub curve: String,
    pub shipped: FinalValue,
    pub yours: Option<FinalValue>,
    /// The shipped curve over all its seeds, where `shipped` is a piece's (`--seeds`): the seed
    /// spread that judges a piece of one seed a side.
    pub spread: Option<FinalValue>,
    /// Welch's two-sided p-value, where there is a spread to judge by.
    pub p_value: Option<f64>,
    pub verdict: Verdict,
}

impl Comparison {
    fn new(
        figure: &str,
        panel: &str,
        curve: &str,
        shipped: FinalValue,
        yours: Option<FinalValue>,
        spread: Option<FinalValue>,
    ) -> Self {
        let mut c = Comparison {
            figure: figure.to_owned(),
            panel: panel.to_owned(),
            curve: curve.to_owned(),
            shipped,
            yours,
            spread,
            p_value: None,
            verdict: Verdict::Missing,
        };
        c.p_value = c.test();
        c
    }

    /// Welch's test of the two sides; with fewer than two seeds on a side, a t-test with the
    /// shipped curve's spread over all its seeds (df its seeds - 1): the whole sweep's for a
    /// piece, else the shipped side's own, where it has one.
    fn test(&self) -> Option<f64> {
        let (a, b) = (&self.shipped, self.yours.as_ref()?);
        if let Some(p) = stats::welch_p((a.mean, b.mean), (a.std(), b.std()), (a.seeds, b.seeds)) {
            return Some(p);
        }
        if a.seeds >= 2 && b.seeds >= 2 {
            // Both sides without spread: judged by the 1% rule, not a test.
            return None;
        }
        let spread = self.spread.as_ref().unwrap_or(a);
        if spread.seeds < 2 || spread.std() <= 0.0 {
            return None;
        }
        let se = spread.std() * (1.0 / a.seeds as f64 + 1.0 / b.seeds as f64).sqrt();
        Some(stats::t_two_sided_p(
            (a.mean - b.mean) / se,
            (spread.seeds - 1) as f64,
        ))
    }

    /// The verdict, given whether Holm's correction rejected this curve's test.
    fn judge(&self, rejected: bool) -> Verdict {
        let Some(b) = &self.yours else {
            return Verdict::Missing;
        };
        let a = &self.shipped;
        // A curve without a final value on a side (an unfinished job) is not a match.
        if !a.mean.is_finite() || !b.mean.is_finite() {
            return Verdict::Differs;
        }
        if a.per_seed == b.per_seed {
            return Verdict::Identical;
        }
        match self.p_value {
            Some(_) if rejected => Verdict::Differs,
            Some(_) => Verdict::WithinNoise,
            None if a.seeds >= 2 && b.seeds >= 2 => {
                // Neither side has spread: more than 1% apart differs.
                if (a.mean - b.mean).abs() > 0.01 * a.mean.abs() {
                    Verdict::Differs
                } else {
                    Verdict::WithinNoise
                }
            }
            None => Verdict::CannotJudge,
        }
    }
}

/// Sets every comparison's verdict: the tests corrected together (Holm, `ALPHA`).
fn judge_all(comparisons: &mut [Comparison]) {
    let tested: Vec<usize> = (0..comparisons.len())
        .filter(|&i| comparisons[i].p_value.is_some())
        .collect();
    let p_values: Vec<f64> = tested
        .iter()
        .map(|&i| comparisons[i].p_value.unwrap_or(1.0))
        .collect();
    let rejected = stats::holm_rejects(&p_values, ALPHA);
    for (i, c) in comparisons.iter_mut().enumerate() {
        let r = tested.iter().position(|&t| t == i).is_some_and(|k| rejected[k]);
        c.verdict = c.judge(r);
    }
}

/// What `compare` found: the comparisons, the figures that could not be compared (why), and
/// the notes on the data compared.
pub struct Report {
    pub comparisons: Vec<Comparison>,
    /// Each sweep's portable jobs on both sides, compared value by value.
    pub exact: Vec<ExactCheck>,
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
        exact: Vec::new(),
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
        // A piece's curves are judged with the seed spread of the whole shipped sweep.
        let whole = (!seeds.is_empty())
            .then(|| figure_table(figure, sweep, shipped, profile, &[], None).ok())
            .flatten();
        for row in &theirs.0 {
            report.comparisons.push(Comparison::new(
                figure,
                &row.panel,
                &row.curve,
                row.value.clone(),
                ours.as_ref()
                    .and_then(|t| t.get(&row.panel, &row.curve))
                    .map(|r| r.value.clone()),
                whole
                    .as_ref()
                    .and_then(|(t, _)| t.get(&row.panel, &row.curve))
                    .map(|r| r.value.clone()),
            ));
        }
    }
    judge_all(&mut report.comparisons);
    check_exactly(&mut report, shipped, yours, sweeps_dir, profile, seeds);
    report
}

/// The exact check of every sweep compared (`exact`); a sweep whose portable jobs differ in
/// any value has every curve not identical judged as differing, whatever the seed noise.
fn check_exactly(
    report: &mut Report,
    shipped: &Source,
    yours: &Source,
    sweeps_dir: &Path,
    profile: Option<&str>,
    seeds: &[u64],
) {
    let sweep_of = |figure: &str| {
        default_sweep(figure)
            .and_then(|s| Path::new(s).file_name())
            .map(|f| sweeps_dir.join(f))
    };
    // Only the sweeps your runs have.
    let mut files: Vec<_> = (report.comparisons.iter())
        .filter(|c| c.yours.is_some())
        .filter_map(|c| sweep_of(&c.figure))
        .collect();
    files.sort();
    files.dedup();
    for file in files {
        match exact_check(&file, shipped, yours, profile, seeds) {
            Ok(Some(check)) => {
                if check.first_difference.is_some() {
                    let differing = report.comparisons.iter_mut().filter(|c| {
                        sweep_of(&c.figure).as_ref() == Some(&file) && c.verdict != Verdict::Identical
                    });
                    differing
                        .filter(|c| c.yours.is_some())
                        .for_each(|c| c.verdict = Verdict::Differs);
                }
                report.exact.push(check);
            }
            Ok(None) => {}
            Err(e) => report
                .notes
                .push(format!("{}: no exact check: {e:#}", file.display())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn judged(shipped: Vec<f64>, yours: Vec<f64>, spread: Option<Vec<f64>>) -> Verdict {
        let mut c = [Comparison::new(
            "2",
            "feed-forward",
            "LAT",
            FinalValue::of(shipped),
            Some(FinalValue::of(yours)),
            spread.map(FinalValue::of),
        )];
        judge_all(&mut c);
        c[0].verdict
    }

    #[test]
    fn a_curve_differs_beyond_seed_noise_only() {
        let seeds = vec![10.0, 12.0, 14.0];
        assert_eq!(judged(seeds.clone(), seeds.clone(), None), Verdict::Identical);
        // Welch: 2 apart with sd 2 at n 3 is noise (p 0.29); 6 apart is not (p 0.02).
        assert_eq!(
            judged(seeds.clone(), vec![12.0, 14.0, 16.0], None),
            Verdict::WithinNoise
        );
        assert_eq!(
            judged(seeds.clone(), vec![16.0, 18.0, 20.0], None),
            Verdict::Differs
        );
        // No spread on either side: more than 1% apart differs.
        assert_eq!(judged(vec![10.0; 3], vec![10.05; 3], None), Verdict::WithinNoise);
        assert_eq!(judged(vec![10.0; 3], vec![10.2; 3], None), Verdict::Differs);
        // One seed a side: judged only with the shipped sweep's spread over its seeds.
        assert_eq!(judged(vec![9.16], vec![8.99], None), Verdict::CannotJudge);
        let five = vec![8.5, 9.0, 9.2, 8.8, 9.5];
        assert_eq!(
            judged(vec![9.16], vec![8.99], Some(five.clone())),
            Verdict::WithinNoise
        );
        assert_eq!(
            judged(vec![9.16], vec![12.0], Some(five.clone())),
            Verdict::Differs
        );
        // One seed of yours against the shipped seeds: judged with the shipped side's spread.
        assert_eq!(judged(five.clone(), vec![9.0], None), Verdict::WithinNoise);
        assert_eq!(judged(five, vec![12.0], None), Verdict::Differs);
        // Neither side has a final value: not a match.
        assert_eq!(judged(vec![], vec![], None), Verdict::Differs);
    }

    #[test]
    fn many_curves_are_tested_together() {
        // Alone, p of about 0.02 differs; among 20 curves that otherwise agree, Holm asks
        // for p below 0.05 / 20 and it no longer does.
        let one = |yours: Vec<f64>| {
            Comparison::new(
                "2",
                "p",
                "c",
                FinalValue::of(vec![10.0, 12.0, 14.0]),
                Some(FinalValue::of(yours)),
                None,
            )
        };
        let mut alone = [one(vec![16.0, 18.0, 20.0])];
        judge_all(&mut alone);
        assert_eq!(alone[0].verdict, Verdict::Differs);
        let mut many: Vec<Comparison> = (0..19).map(|_| one(vec![11.0, 12.0, 13.0])).collect();
        many.push(one(vec![16.0, 18.0, 20.0]));
        judge_all(&mut many);
        assert_eq!(many[19].verdict, Verdict::WithinNoise);
        // A missing curve is reported as missing, not as a difference.
        let mut missing = [one(vec![])];
        missing[0].yours = None;
        judge_all(&mut missing);
        assert_eq!(missing[0].verdict, Verdict::Missing);
    }
}
