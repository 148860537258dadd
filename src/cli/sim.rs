//! `autocbct sim`: renders a scenario and writes it to MCAP.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;
use autocbct::sensors::recording::RecordingWriter;
use autocbct::sim::{Scenario, SimulatedSuite};

/// Options of `sim`.
#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// A shipped scenario's name or a scenario file.
    #[arg(long, default_value = "lab-head")]
    scenario: String,
    /// Seed (varies the scenario within its ranges); the scenario's own seed when absent.
    #[arg(long)]
    seed: Option<u64>,
    /// How many framesets to render.
    #[arg(long, default_value_t = 10)]
    frames: u64,
    /// The MCAP file to write.
    #[arg(long)]
    out: PathBuf,
    /// Leave the ground-truth channel out.
    #[arg(long)]
    no_truth: bool,
}

/// Runs the simulator into a recording.
pub fn run(args: SimArgs) -> anyhow::Result<()> {
    let scenario = Scenario::by_name_or_path(&args.scenario)?;
    let seed = args.seed.unwrap_or(scenario.seed);
    let name = scenario.name.clone();
    let sim = SimulatedSuite::new(scenario, seed).context("building the simulated suite")?;
    let mut w = RecordingWriter::create(&args.out)?;
    let mut meta = BTreeMap::new();
    meta.insert("scenario".to_owned(), name.clone());
    meta.insert("seed".to_owned(), seed.to_string());
    meta.insert("carm_system".to_owned(), sim.scenario.carm.system.clone());
    meta.insert("protocol".to_owned(), sim.protocol.name.clone());
    meta.insert(
        "head_first".to_owned(),
        sim.patient.sample.head_first.to_string(),
    );
    w.write_metadata("autocbct.simulation", meta)?;
    w.write_cameras(&sim.cameras, 0)?;
    let start = std::time::Instant::now();
    for i in 0..args.frames {
        let (fs, gt) = sim.frame(i, &sim.initial_state);
        w.write_frameset(&fs)?;
        if !args.no_truth {
            w.write_json("/groundtruth", "autocbct.GroundTruth", &gt, fs.stamp_ns)?;
        }
        eprint!("\rrendered frame {}/{}", i + 1, args.frames);
        std::io::stderr().flush().ok();
    }
    let path = w.finish()?;
    eprintln!();
    println!(
        "wrote {} ({} framesets of {} cameras, scenario {name}, seed {seed}) in {:.1} s",
        path.display(),
        args.frames,
        sim.cameras.len(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
