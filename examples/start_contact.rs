//! Which seeds of a scenario start with the C-arm touching something (within 1 cm, the staff
//! left out), and whether it would at the propeller's 0°: the measurement behind
//! `SimulatedSuite::wait_clear` and the lab evaluation's start (`src/cli/eval_suite.rs`).
//! `PROP` (degrees) and `TABLE` (metres: half of it up, all of it along) offset the start as the
//! lab evaluation does.
//! `cargo run --release --example start_contact -- cluttered 0 300`.

use anyhow::Context as _;
use autocbct::sim::{Scenario, SimulatedSuite};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [name, a, b] = args.as_slice() else {
        anyhow::bail!("usage: start_contact SCENARIO FIRST_SEED END_SEED");
    };
    let (a, b): (u64, u64) = (a.parse()?, b.parse()?);
    let offset = |var: &str| -> anyhow::Result<f64> {
        std::env::var(var).map_or(Ok(0.0), |v| v.parse().with_context(|| var.to_owned()))
    };
    let (prop_deg, table_m) = (offset("PROP")?, offset("TABLE")?);
    let mut n = 0;
    for seed in a..b {
        let sim = SimulatedSuite::new(Scenario::by_name_or_path(name)?, seed)?;
        let suite = &sim.suite;
        let mut s = sim.initial_state.clone();
        for (joint, by) in [
            ("propeller", prop_deg.to_radians()),
            ("table_height", 0.5 * table_m),
            ("table_longitudinal", table_m),
        ] {
            if let Some(v) = suite.get(&s, joint) {
                suite.set(&mut s, joint, v + by);
            }
        }
        let at = |s: &autocbct::carm::SuiteState| {
            autocbct::sim::truth::collisions_along(&sim, &[(0.0, s.clone())], 0.01)
        };
        let hits: Vec<String> = at(&s)
            .obstacles
            .iter()
            .filter(|o| o.hit)
            .map(|o| format!("{} by {:?}", o.name, o.links))
            .collect();
        if !hits.is_empty() {
            n += 1;
            let mut upright = s.clone();
            suite.set(&mut upright, "propeller", 0.0);
            let still = at(&upright).obstacles.iter().filter(|o| o.hit).count();
            println!(
                "{name} {seed}: {} | at the propeller's 0°: {still} touching",
                hits.join("; ")
            );
        }
    }
    println!("{n} of {} seeds start in contact", b - a);
    Ok(())
}
