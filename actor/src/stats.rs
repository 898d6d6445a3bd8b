//! Means and 95% confidence intervals, with Student t quantiles computed (the incomplete beta
//! function by its continued fraction), not read from a table.

/// The 97.5% quantile of Student's t with `df` degrees of freedom (the half-width factor of a
/// two-sided 95% interval); infinite for none.
pub fn t_975(df: usize) -> f64 {
    t_quantile(0.975, df)
}

/// The `p` quantile (0 < p < 1) of Student's t with `df` degrees of freedom: the root of
/// `t_cdf(t, df) = p`, by bisection on a bracket and Newton steps (to about 1e-12). Infinite
/// for `df = 0` and at p = 0 or 1.
pub fn t_quantile(p: f64, df: usize) -> f64 {
    if df == 0 || p >= 1.0 {
        return f64::INFINITY;
    }
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p == 0.5 {
        return 0.0;
    }
    if p < 0.5 {
        return -t_quantile(1.0 - p, df);
    }
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    while t_cdf(hi, df) < p {
        lo = hi;
        hi *= 2.0;
    }
    let mut t = 0.5 * (lo + hi);
    for _ in 0..200 {
        let f = t_cdf(t, df) - p;
        if f.abs() < 1e-14 {
            break;
        }
        if f > 0.0 {
            hi = t;
        } else {
            lo = t;
        }
        // Newton from t, kept inside the bracket; bisection where it would leave it.
        let next = t - f / t_pdf(t, df);
        t = if next > lo && next < hi { next } else { 0.5 * (lo + hi) };
        if hi - lo < 1e-13 * hi.max(1.0) {
            break;
        }
    }
    t
}

/// Student's t distribution function: `1 - I_x(df/2, 1/2) / 2` for t >= 0 with
/// `x = df / (df + t^2)` (symmetric below 0).
pub fn t_cdf(t: f64, df: usize) -> f64 {
    let n = df as f64;
    let tail = 0.5 * regularized_beta(n / (n + t * t), 0.5 * n, 0.5);
    if t >= 0.0 {
        1.0 - tail
    } else {
        tail
    }
}

fn t_pdf(t: f64, df: usize) -> f64 {
    let n = df as f64;
    let ln = ln_gamma(0.5 * (n + 1.0))
        - ln_gamma(0.5 * n)
        - 0.5 * (n * std::f64::consts::PI).ln()
        - 0.5 * (n + 1.0) * (1.0 + t * t / n).ln();
    ln.exp()
}

/// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 terms: about 1e-15 relative).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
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
        // Reflection.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularized incomplete beta function I_x(a, b), by its continued fraction (Lentz).
fn regularized_beta(x: f64, a: f64, b: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front =
        (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    // The fraction converges fast for x < (a + 1) / (a + b + 2); use the symmetry otherwise.
    if x > (a + 1.0) / (a + b + 2.0) {
        return 1.0 - regularized_beta(1.0 - x, b, a);
    }
    let tiny = 1e-300;
    let (mut c, mut d) = (1.0, 1.0 - (a + b) * x / (a + 1.0));
    d = if d.abs() < tiny { tiny } else { d };
    d = 1.0 / d;
    let mut f = d;
    for m in 1..500 {
        let m = m as f64;
        for num in [
            m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0)),
        ] {
            d = 1.0 + num * d;
            d = if d.abs() < tiny { tiny } else { d };
            c = 1.0 + num / c;
            c = if c.abs() < tiny { tiny } else { c };
            d = 1.0 / d;
            f *= c * d;
        }
        if (c * d - 1.0).abs() < 1e-15 {
            break;
        }
    }
    front * f / a
}

/// Mean and half-width of the 95% confidence interval of the mean (t-based).
pub fn mean_ci95(xs: &[f64]) -> (f64, f64) {
    let n = xs.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return (mean, f64::INFINITY);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, t_975(n - 1) * (var / n as f64).sqrt())
}

/// Arithmetic mean (NaN for none).
pub fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_are_student_s() {
        // The 97.5% quantiles for df = 1, 2, 3, 10, 30, 1000, each checked once against a
        // Simpson integral of the density (200,000 panels) to 1e-12.
        for (df, want) in [
            (1, 12.706_204_736_174_7),
            (2, 4.302_652_729_749_464),
            (3, 3.182_446_305_284_263),
            (10, 2.228_138_851_986_273_5),
            (30, 2.042_272_456_301_238),
            (1000, 1.962_339_080_826_4),
        ] {
            let t = t_975(df);
            assert!((t - want).abs() < 1e-9 * want, "df {df}: {t} against {want}");
        }
        // Other quantiles, and the distribution function inverts them.
        assert!((t_quantile(0.95, 5) - 2.015_048_373_333).abs() < 1e-9);
        assert!((t_quantile(0.025, 4) + 2.776_445_105_197_799).abs() < 1e-9);
        assert!((t_cdf(t_quantile(0.8, 7), 7) - 0.8).abs() < 1e-12);
        assert_eq!(t_quantile(0.5, 3), 0.0);
        assert_eq!(t_975(0), f64::INFINITY);
    }

    #[test]
    fn ci_of_known_sample() {
        // 1..=10: mean 5.5, sd 3.0277, se 0.9574, t(9) = 2.262.
        let xs: Vec<f64> = (1..=10).map(f64::from).collect();
        let (m, h) = mean_ci95(&xs);
        assert!((m - 5.5).abs() < 1e-12);
        assert!((h - 2.262 * 0.957_427).abs() < 1e-3, "{h}");
    }

    #[test]
    fn t_quantiles_are_continuous_and_tend_to_the_normal_s() {
        assert!((t_975(30) - t_975(31)).abs() < 0.01);
        assert!((t_975(99) - 1.984).abs() < 2e-3);
        assert!((t_975(100_000) - 1.96).abs() < 1e-3);
    }
}
