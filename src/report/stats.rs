//! The few statistics the reports need beyond means: Student's t distribution (for Welch's
//! test in `compare`) and Holm's correction for testing many curves at once.

/// ln Γ(x) for x > 0 (Lanczos, g = 7, nine terms: about 15 significant digits).
fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x) Γ(1 - x) = π / sin(πx).
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let t = x + G + 0.5;
    let series = C[1..]
        .iter()
        .enumerate()
        .fold(C[0], |sum, (i, c)| sum + c / (x + i as f64 + 1.0));
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + series.ln()
}

/// The continued fraction of the incomplete beta function (modified Lentz).
fn beta_fraction(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    d = if d.abs() < TINY { TINY } else { d }.recip();
    let mut h = d;
    for m in 1..300 {
        let m = m as f64;
        let m2 = 2.0 * m;
        for aa in [
            m * (b - m) * x / ((qam + m2) * (a + m2)),
            -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)),
        ] {
            d = 1.0 + aa * d;
            d = if d.abs() < TINY { TINY } else { d }.recip();
            c = 1.0 + aa / c;
            c = if c.abs() < TINY { TINY } else { c };
            h *= d * c;
        }
        if (d * c - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// The regularised incomplete beta function I_x(a, b).
fn incomplete_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front = (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_fraction(a, b, x) / a
    } else {
        1.0 - front * beta_fraction(b, a, 1.0 - x) / b
    }
}

/// P(|T| >= |t|) for Student's t with `df` degrees of freedom.
pub fn t_two_sided_p(t: f64, df: f64) -> f64 {
    if !t.is_finite() {
        return if t.is_nan() { 1.0 } else { 0.0 };
    }
    incomplete_beta(df / 2.0, 0.5, df / (df + t * t))
}

/// Welch's test of two samples' means, from their means, standard deviations and sizes:
/// the two-sided p-value, or None where the difference has no spread to judge it by (a side
/// with one value, or both without spread).
pub fn welch_p(means: (f64, f64), sds: (f64, f64), sizes: (usize, usize)) -> Option<f64> {
    let (na, nb) = (sizes.0 as f64, sizes.1 as f64);
    if sizes.0 < 2 || sizes.1 < 2 {
        return None;
    }
    let (va, vb) = (sds.0.powi(2) / na, sds.1.powi(2) / nb);
    if va + vb == 0.0 {
        return None;
    }
    let t = (means.0 - means.1) / (va + vb).sqrt();
    let df = (va + vb).powi(2) / (va.powi(2) / (na - 1.0) + vb.powi(2) / (nb - 1.0));
    Some(t_two_sided_p(t, df))
}

/// Holm's step-down correction: which of `p_values` are rejected at family-wise level
/// `alpha` (the smallest p against alpha / m, the next against alpha / (m - 1), ..., stopping
/// at the first that holds).
pub fn holm_rejects(p_values: &[f64], alpha: f64) -> Vec<bool> {
    let m = p_values.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&i, &j| p_values[i].total_cmp(&p_values[j]));
    let mut rejected = vec![false; m];
    for (rank, &i) in order.iter().enumerate() {
        if p_values[i] > alpha / (m - rank) as f64 {
            break;
        }
        rejected[i] = true;
    }
    rejected
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn student_t_matches_its_tables() {
        // Two-sided 5% critical values: df 1, 4, 10, 30; a large df is the normal's 1.96.
        for (t, df) in [
            (12.706, 1.0),
            (2.776, 4.0),
            (2.228, 10.0),
            (2.042, 30.0),
            (1.960, 1e7),
        ] {
            let p = t_two_sided_p(t, df);
            assert!((p - 0.05).abs() < 2e-4, "t {t} df {df}: p {p}");
        }
        assert!((t_two_sided_p(0.0, 5.0) - 1.0).abs() < 1e-12);
        // 1% at df 4.
        assert!((t_two_sided_p(4.604, 4.0) - 0.01).abs() < 1e-4);
    }

    #[test]
    fn welch_needs_two_values_a_side_and_some_spread() {
        assert_eq!(welch_p((1.0, 2.0), (0.5, 0.5), (1, 5)), None);
        assert_eq!(welch_p((1.0, 2.0), (0.0, 0.0), (5, 5)), None);
        // Equal sds and sizes: t = diff / (sd sqrt(2/n)) = 1 / (1 * sqrt(2/5)) = 1.58, df 8.
        let p = welch_p((3.0, 2.0), (1.0, 1.0), (5, 5)).unwrap();
        assert!(
            (p - t_two_sided_p(1.0 / (2.0f64 / 5.0).sqrt(), 8.0)).abs() < 1e-12,
            "{p}"
        );
    }

    #[test]
    fn holm_steps_down_and_stops_at_the_first_that_holds() {
        // m = 4: 0.01 <= 0.05/4, 0.015 <= 0.05/3, 0.03 > 0.05/2 stops; 0.04 is not reached.
        assert_eq!(
            holm_rejects(&[0.03, 0.01, 0.04, 0.015], 0.05),
            [false, true, false, true]
        );
        assert_eq!(holm_rejects(&[0.2, 0.3], 0.05), [false, false]);
        assert!(holm_rejects(&[], 0.05).is_empty());
    }
}
