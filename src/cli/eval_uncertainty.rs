//! The report's check of the targets' stated uncertainty against their errors.
//!
//! The console gives every target a 95 % radius ("Right radial artery (±3.5 cm, 95 %)"), the
//! fitted body's covariance carried to the target ([`autocbct::body::fit::radius95`]). An
//! interventional radiologist can only lean on that figure if it has been checked: that the
//! error lies within it at least as often as it says (coverage), how much wider it is than the
//! error (sharpness), and whether a wider radius does go with a larger error (ranking). The
//! simulated suite knows the truth, so the report measures all three per target.

use std::fmt::Write as _;

use super::eval_report::{Report, Target};

/// The X–Y miss distance the one-pass success rate counts, metres.
const MISS_M: f64 = 0.025;

/// One target's figures over the runs that placed it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    /// Runs with both an error and a stated radius.
    pub runs: usize,
    /// Share of them whose X–Y error lies within the stated 95 % radius.
    pub coverage: f64,
    /// Median stated radius, metres.
    pub median_radius_m: f64,
    /// Median X–Y error, metres.
    pub median_error_m: f64,
    /// Spearman's rank correlation of the radius with the error (1: the radius orders the
    /// runs exactly as their errors do; 0: it says nothing about which run is worse; NaN when
    /// either side has no spread).
    pub rank_correlation: f64,
    /// Runs that missed ([`MISS_M`] or more) and how many of them had a stated radius at or
    /// above the miss distance (warned that they could miss).
    pub misses: (usize, usize),
}

/// The figures for one target, from the runs that reached it (a refused move has no error to
/// compare).
pub fn calibration(targets: &[&Target]) -> Option<Calibration> {
    let pairs: Vec<(f64, f64)> = targets
        .iter()
        .filter(|t| t.error_xy_m.is_finite() && t.radius95_m.is_finite())
        .map(|t| (t.error_xy_m, t.radius95_m))
        .collect();
    if pairs.is_empty() {
        return None;
    }
    let n = pairs.len();
    let covered = pairs.iter().filter(|(e, r)| e <= r).count();
    let errors: Vec<f64> = pairs.iter().map(|p| p.0).collect();
    let radii: Vec<f64> = pairs.iter().map(|p| p.1).collect();
    let missed: Vec<&(f64, f64)> = pairs.iter().filter(|(e, _)| *e >= MISS_M).collect();
    Some(Calibration {
        runs: n,
        coverage: covered as f64 / n as f64,
        median_radius_m: autocbct::util::median(&radii),
        median_error_m: autocbct::util::median(&errors),
        rank_correlation: spearman(&errors, &radii),
        misses: (
            missed.len(),
            missed.iter().filter(|(_, r)| *r >= MISS_M).count(),
        ),
    })
}

/// Ranks from 1, ties sharing their mean rank.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|a, b| v[*a].total_cmp(&v[*b]));
    let mut out = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && v[order[j + 1]] == v[order[i]] {
            j += 1;
        }
        let rank = 0.5 * (i + j) as f64 + 1.0;
        for k in &order[i..=j] {
            out[*k] = rank;
        }
        i = j + 1;
    }
    out
}

/// Spearman's rank correlation (NaN when either side is constant).
fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    sab / (saa * sbb).sqrt()
}

/// The report's section: a table per target and what it means.
pub fn section(md: &mut String, r: &Report, names: &[&str]) -> std::fmt::Result {
    writeln!(
        md,
        "## The targets' stated uncertainty against their errors\n"
    )?;
    writeln!(
        md,
        "The console states a 95 % radius with every target. Checked here against the truth: how often the X–Y error lies within it (it should in 95 % of runs or more), how wide it is beside the error, and whether a wider radius goes with a larger error (Spearman's rank correlation: 1 orders the runs as their errors do, 0 says nothing).\n"
    )?;
    writeln!(
        md,
        "| target | runs | error within the stated radius | stated radius, median cm | X–Y error, median cm | rank correlation | misses (≥ 25 mm) whose radius reached 25 mm |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|")?;
    for (k, name) in names.iter().enumerate() {
        let t = r.targets(k);
        match calibration(&t) {
            None => writeln!(md, "| {name} | 0 | – | – | – | – | – |")?,
            Some(c) => writeln!(
                md,
                "| {name} | {} | {:.0} % | {:.2} | {:.2} | {} | {} of {} |",
                c.runs,
                100.0 * c.coverage,
                100.0 * c.median_radius_m,
                100.0 * c.median_error_m,
                if c.rank_correlation.is_finite() {
                    format!("{:.2}", c.rank_correlation)
                } else {
                    "– (nothing to rank: one run, or all equal)".to_owned()
                },
                c.misses.1,
                c.misses.0
            )?,
        }
    }
    writeln!(
        md,
        "\nThe radius is the fitted body's covariance at the target, bounding the 3D 95 % ellipsoid; the error is in the X–Y plane. The depth refinements (the forearm, the crown) move a target without narrowing its radius.\n"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn target(error_xy_m: f64, radius95_m: f64) -> Target {
        Target {
            error_xy_m,
            radius95_m,
            ..Target::default()
        }
    }

    #[test]
    fn coverage_sharpness_and_ranking_are_counted_as_defined() {
        let t = [
            target(0.01, 0.02),
            target(0.02, 0.03),
            target(0.03, 0.025),
            target(0.04, 0.05),
            target(f64::INFINITY, 0.05),
        ];
        let refs: Vec<&Target> = t.iter().collect();
        let c = calibration(&refs).expect("four reached");
        assert_eq!(c.runs, 4, "the refused move has no error");
        assert!((c.coverage - 0.75).abs() < 1e-12, "{c:?}");
        assert!((c.median_radius_m - 0.0275).abs() < 1e-12, "{c:?}");
        assert!((c.median_error_m - 0.025).abs() < 1e-12, "{c:?}");
        // Ranks of the radii: 1, 3, 2, 4 against 1, 2, 3, 4: ρ = 1 - 6·2/(4·15) = 0.8.
        assert!((c.rank_correlation - 0.8).abs() < 1e-12, "{c:?}");
        assert_eq!(c.misses, (2, 2));
    }

    #[test]
    fn ties_share_their_rank_and_a_radius_that_says_nothing_reads_as_such() {
        assert_eq!(ranks(&[0.5, 0.1, 0.5, 0.2]), vec![3.5, 1.0, 3.5, 2.0]);
        assert!((spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        assert!(spearman(&[1.0, 2.0, 3.0], &[1.0, 1.0, 1.0]).is_nan());
        assert!(calibration(&[]).is_none());
    }
}
