//! `autocbct bench`: timings of the hot paths, measured as the median of repeated runs after a
//! warm-up. Speed is measured here, never in tests. Run in a release build
//! (`cargo run --release -- bench`).

use std::time::{Duration, Instant};

/// One benchmark's result.
#[derive(Clone, Debug)]
pub struct BenchResult {
    /// The benchmark's name.
    pub name: String,
    /// What one iteration does.
    pub what: String,
    /// The median time per iteration.
    pub median: Duration,
    /// The 95th percentile.
    pub p95: Duration,
    /// Iterations measured.
    pub iterations: usize,
    /// The goal, if the issue sets one.
    pub target: Option<Duration>,
}

impl BenchResult {
    /// A table row.
    pub fn row(&self) -> String {
        let target = self
            .target
            .map_or("-".to_owned(), |t| format!("< {}", fmt(t)));
        let verdict = match self.target {
            Some(t) if self.median <= t => "met",
            Some(_) => "MISSED",
            None => "",
        };
        format!(
            "| {} | {} | {} | {} | {} | {} | {} |",
            self.name,
            self.what,
            fmt(self.median),
            fmt(self.p95),
            self.iterations,
            target,
            verdict
        )
    }
}

/// Formats a duration in ms or µs.
pub fn fmt(d: Duration) -> String {
    let us = d.as_secs_f64() * 1e6;
    if us >= 1000.0 {
        format!("{:.2} ms", us / 1000.0)
    } else {
        format!("{us:.1} µs")
    }
}

/// Times `f` for about `budget`, at least `min_iters` times, after two warm-up calls.
pub fn measure(
    name: &str,
    what: &str,
    target: Option<Duration>,
    budget: Duration,
    min_iters: usize,
    mut f: impl FnMut(),
) -> BenchResult {
    f();
    f();
    let mut samples = Vec::new();
    let start = Instant::now();
    while samples.len() < min_iters || (start.elapsed() < budget && samples.len() < 100_000) {
        let t = Instant::now();
        f();
        samples.push(t.elapsed());
    }
    from_samples(name, what, target, samples)
}

/// What to call and how to report it, for [`measure_interleaved`].
pub struct Contender<'a> {
    /// The benchmark's name.
    pub name: &'a str,
    /// What one iteration does.
    pub what: &'a str,
    /// The goal, if the issue sets one.
    pub target: Option<Duration>,
}

/// Times `a` and `b` in turn, iteration by iteration, for about `budget` together and at least
/// `min_iters` times each: on a machine whose speed drifts from minute to minute, both see the
/// same minutes, so their ratio can be trusted where two separate runs' cannot.
pub fn measure_interleaved(
    contenders: [Contender<'_>; 2],
    budget: Duration,
    min_iters: usize,
    mut a: impl FnMut(),
    mut b: impl FnMut(),
) -> [BenchResult; 2] {
    for _ in 0..2 {
        a();
        b();
    }
    let (mut sa, mut sb) = (Vec::new(), Vec::new());
    let start = Instant::now();
    while sa.len() < min_iters || (start.elapsed() < budget && sa.len() < 100_000) {
        let t = Instant::now();
        a();
        sa.push(t.elapsed());
        let t = Instant::now();
        b();
        sb.push(t.elapsed());
    }
    let [ca, cb] = contenders;
    [
        from_samples(ca.name, ca.what, ca.target, sa),
        from_samples(cb.name, cb.what, cb.target, sb),
    ]
}

/// The median and 95th percentile of some timings (at least one: the caller makes sure).
pub fn from_samples(
    name: &str,
    what: &str,
    target: Option<Duration>,
    mut samples: Vec<Duration>,
) -> BenchResult {
    samples.sort();
    BenchResult {
        name: name.to_owned(),
        what: what.to_owned(),
        median: samples[samples.len() / 2],
        p95: samples[(samples.len() * 95 / 100).min(samples.len() - 1)],
        iterations: samples.len(),
        target,
    }
}

/// The header of the result table.
pub const TABLE_HEADER: &str =
    "| benchmark | one iteration | median | p95 | runs | target | |\n|---|---|---|---|---|---|---|";
