//! How far in front of a joint a camera's depth lies at the joint's true projection, for visible
//! joints and for joints hidden by each kind of occluder: the measurement behind the
//! line-of-sight check's margin (`src/track/line_of_sight.rs`).
//! `cargo run --release --example depth_gap`.

use std::collections::BTreeMap;

use autocbct::detect::visibility::median_depth_m;
use autocbct::sim::{Scenario, SimulatedSuite};

fn main() -> anyhow::Result<()> {
    let mut gaps: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let plan = [
        ("lab-head", 1000..1012u64),
        ("draped", 1000..1004),
        ("staff-walkthrough", 1000..1004),
        ("cluttered", 1000..1004),
    ];
    for (name, seeds) in plan {
        for seed in seeds {
            let sim = SimulatedSuite::new(Scenario::by_name_or_path(name)?, seed)?;
            let mut state = sim.initial_state.clone();
            // The propeller at 0°, +30° and -30° in turn, as in the lab protocol.
            if let Some(v) = sim.suite.get(&state, "propeller") {
                let turn = [0.0f64, 30.0, -30.0][(seed % 3) as usize];
                sim.suite
                    .set(&mut state, "propeller", v + turn.to_radians());
            }
            for frame in [0u64, 12] {
                let (fs, gt) = sim.frame(frame, &state);
                for (view, truth) in fs.views.iter().zip(&gt.views) {
                    for j in truth.paper15.iter().filter(|j| j.in_frustum) {
                        let uv = glam::DVec2::new(j.uv[0], j.uv[1]);
                        let Some(seen_m) = median_depth_m(&view.depth, uv, 2) else {
                            continue;
                        };
                        let kind = match &j.occluded_by {
                            None => "visible".to_owned(),
                            Some(by) if by.starts_with("C-arm") => "hidden by the C-arm".to_owned(),
                            Some(by) => {
                                format!("hidden by {}", by.split(' ').next().unwrap_or(by.as_str()))
                            }
                        };
                        gaps.entry(kind).or_default().push(j.depth_m - seen_m);
                    }
                }
            }
        }
    }
    println!("depth in front of the joint at its true projection, metres");
    for (kind, v) in &mut gaps {
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[((v.len() - 1) as f64 * p) as usize];
        let over = |m: f64| 100.0 * v.iter().filter(|g| **g > m).count() as f64 / v.len() as f64;
        println!(
            "{kind}: n {} median {:.3} p99 {:.3} max {:.3}; beyond 0.20 m {:.1} %, 0.25 m {:.1} %, 0.30 m {:.1} %",
            v.len(),
            q(0.5),
            q(0.99),
            q(1.0),
            over(0.20),
            over(0.25),
            over(0.30)
        );
    }
    Ok(())
}
