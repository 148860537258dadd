//! `autocbct bench`: runs the benchmarks whose names contain the filter and prints a table.

use std::time::Duration;

use anyhow::Context as _;
use autocbct::bench::{self, BenchResult};
use autocbct::body::{Body, BodyParams, PosedBody};

/// Runs the benchmarks matching `filter` (all when empty).
pub fn run(filter: &str) -> anyhow::Result<()> {
    if cfg!(debug_assertions) {
        eprintln!(
            "warning: this is a debug build; run `cargo run --release -- bench` for real figures"
        );
    }
    println!(
        "machine: {} cores; load average {}",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        load_average()
    );
    println!();
    println!("{}", bench::TABLE_HEADER);
    let wanted = |name: &str| filter.is_empty() || name.contains(filter);
    let mut results: Vec<BenchResult> = Vec::new();
    if wanted("body-forward") {
        let body = Body::load_default().context("loading the default body model")?;
        let mut out = PosedBody::for_model(&body.model);
        let mut rng = autocbct::util::rng::Rng::new(5);
        let sample = autocbct::body::prior::LyingPrior::default().sample(&body.model, &mut rng);
        let params: BodyParams = sample.params;
        let r = bench::measure(
            "body-forward",
            &format!(
                "default model forward pass ({} vertices), one core",
                body.model.vertex_count()
            ),
            Some(Duration::from_millis(2)),
            Duration::from_secs(2),
            50,
            || body.model.forward(&params, &mut out),
        );
        println!("{}", r.row());
        results.push(r);
    }
    for scenario in ["lab-head", "cluttered"] {
        let name = format!("sim-render-{scenario}");
        if !wanted(&name) {
            continue;
        }
        let s = autocbct::sim::Scenario::by_name_or_path(scenario)?;
        let seed = s.seed;
        let sim =
            autocbct::sim::SimulatedSuite::new(s, seed).context("building the simulated suite")?;
        let mut i = 0;
        let r = bench::measure(
            &name,
            &format!(
                "3 views 640x480, RGB + depth + truth ({} cores)",
                rayon::current_num_threads()
            ),
            Some(Duration::from_millis(100)),
            Duration::from_secs(5),
            10,
            || {
                let _ = sim.frame(i, &sim.initial_state);
                i += 1;
            },
        );
        println!(
            "{}   ({:.1} framesets/s)",
            r.row(),
            1.0 / r.median.as_secs_f64()
        );
        results.push(r);
    }
    if results.is_empty() {
        anyhow::bail!("no benchmark matches '{filter}'");
    }
    Ok(())
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_owned))
        .unwrap_or_else(|| "unknown".into())
}
