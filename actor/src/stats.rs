//! Means and 95% confidence intervals.

/// Two-sided 97.5% quantile of Student's t with `df` degrees of freedom.
pub fn t_975(df: usize) -> f64 {
    const TABLE: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::INFINITY,
        1..=30 => TABLE[df - 1],
        // Cornish-Fisher expansion around the normal quantile; < 1e-3 off beyond 30.
        _ => {
            let z: f64 = 1.959_964;
            let d = df as f64;
            z + (z.powi(3) + z) / (4.0 * d)
                + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * d * d)
        }
    }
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
    fn ci_of_known_sample() {
        // 1..=10: mean 5.5, sd 3.0277, se 0.9574, t(9) = 2.262.
        let xs: Vec<f64> = (1..=10).map(f64::from).collect();
        let (m, h) = mean_ci95(&xs);
        assert!((m - 5.5).abs() < 1e-12);
        assert!((h - 2.262 * 0.957_427).abs() < 1e-3, "{h}");
    }

    #[test]
    fn t_quantile_is_continuous_past_the_table() {
        assert!((t_975(30) - t_975(31)).abs() < 0.01);
        assert!((t_975(99) - 1.984).abs() < 2e-3);
        assert!((t_975(100_000) - 1.96).abs() < 1e-3);
    }
}
