//! The two-sample, two-sided Kolmogorov–Smirnov test, with exact p-values computed by a
//! numerically stable recursion over lattice paths (in the manner of Viehmann 2021: probabilities
//! instead of path counts, so nothing overflows) and the asymptotic distribution for large
//! samples.

/// The KS statistic D = sup |F₁ − F₂| of two samples.
pub fn statistic(a: &[f64], b: &[f64]) -> f64 {
    let mut x: Vec<f64> = a.to_vec();
    let mut y: Vec<f64> = b.to_vec();
    x.sort_by(f64::total_cmp);
    y.sort_by(f64::total_cmp);
    let (n, m) = (x.len() as f64, y.len() as f64);
    let (mut i, mut j, mut d) = (0usize, 0usize, 0.0f64);
    while i < x.len() && j < y.len() {
        let v = x[i].min(y[j]);
        while i < x.len() && x[i] <= v {
            i += 1;
        }
        while j < y.len() && y[j] <= v {
            j += 1;
        }
        d = d.max((i as f64 / n - j as f64 / m).abs());
    }
    d
}

/// The exact p-value P(D ≥ d) for samples of sizes n and m, two-sided.
///
/// Counts, as probabilities, the monotone lattice paths from (0, 0) to (n, m) that stay strictly
/// inside the band |i/n − j/m| < d; the p-value is one minus that probability. Each step multiplies
/// by the chance of taking it (i/(i+j) or j/(i+j) going backwards), so values stay in [0, 1].
pub fn p_value_exact(d: f64, n: usize, m: usize) -> f64 {
    if n == 0 || m == 0 || d <= 0.0 {
        return 1.0;
    }
    let (nf, mf) = (n as f64, m as f64);
    // Tolerance for ties in the band test (values are multiples of 1/lcm(n, m)).
    let eps = 1e-9;
    let inside = |i: usize, j: usize| ((i as f64 / nf) - (j as f64 / mf)).abs() < d - eps;
    // u[j] = probability that a uniformly random path to (i, j) stays inside the band.
    let mut u = vec![0.0f64; m + 1];
    u[0] = 1.0;
    for j in 1..=m {
        u[j] = if inside(0, j) { u[j - 1] } else { 0.0 };
    }
    for i in 1..=n {
        let w = i as f64;
        u[0] = if inside(i, 0) { u[0] } else { 0.0 };
        for j in 1..=m {
            if inside(i, j) {
                // Of the paths to (i, j), a fraction i/(i+j) come from (i-1, j), j/(i+j) from (i, j-1).
                let t = w + j as f64;
                u[j] = u[j] * (w / t) + u[j - 1] * (j as f64 / t);
            } else {
                u[j] = 0.0;
            }
        }
    }
    (1.0 - u[m]).clamp(0.0, 1.0)
}

/// The asymptotic p-value (Kolmogorov distribution with Stephens' small-sample correction).
pub fn p_value_asymptotic(d: f64, n: usize, m: usize) -> f64 {
    let ne = (n * m) as f64 / (n + m) as f64;
    let lambda = (ne.sqrt() + 0.12 + 0.11 / ne.sqrt()) * d;
    let mut sum = 0.0;
    for k in 1..=100 {
        let kf = f64::from(k);
        let term = 2.0 * (-1.0f64).powi(k - 1) * (-2.0 * kf * kf * lambda * lambda).exp();
        sum += term;
        if term.abs() < 1e-12 {
            break;
        }
    }
    sum.clamp(0.0, 1.0)
}

/// The two-sided p-value: exact for small samples, asymptotic for large ones.
pub fn p_value(d: f64, n: usize, m: usize) -> f64 {
    if n * m <= 250_000 {
        p_value_exact(d, n, m)
    } else {
        p_value_asymptotic(d, n, m)
    }
}

/// The test: (D, p).
pub fn test(a: &[f64], b: &[f64]) -> (f64, f64) {
    let d = statistic(a, b);
    (d, p_value(d, a.len(), b.len()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_known_values() {
        // n = m = 10: P(D >= 0.6) = 0.05245 and P(D >= 0.7) = 0.01234 (exact tables).
        assert!(
            (p_value_exact(0.6, 10, 10) - 0.052_475).abs() < 2e-3,
            "{}",
            p_value_exact(0.6, 10, 10)
        );
        assert!(
            (p_value_exact(0.7, 10, 10) - 0.012_34).abs() < 1e-3,
            "{}",
            p_value_exact(0.7, 10, 10)
        );
        assert_eq!(p_value_exact(0.05, 10, 10), 1.0);
        // Exact and asymptotic agree for large samples.
        let (e, a) = (
            p_value_exact(0.1, 300, 300),
            p_value_asymptotic(0.1, 300, 300),
        );
        assert!((e - a).abs() < 0.01, "{e} {a}");
    }

    #[test]
    fn identical_samples_do_not_drift_and_shifted_ones_do() {
        let a: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let b: Vec<f64> = (0..10).map(|i| i as f64 + 0.5).collect();
        let c: Vec<f64> = (0..10).map(|i| i as f64 + 20.0).collect();
        assert!(test(&a, &b).1 > 0.5);
        let (d, p) = test(&a, &c);
        assert_eq!(d, 1.0);
        assert!(p < 1e-4);
    }
}
