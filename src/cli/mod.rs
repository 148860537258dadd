//! Command-line interface: the subcommands and their dispatch.

mod bench;
mod bench_moves;
mod calibrate;
mod carm_sim;
mod console;
mod doctor;
mod eval;
mod eval_moves;
mod eval_moves_report;
mod eval_report;
mod eval_runs;
mod eval_suite;
mod eval_uncertainty;
mod fusion_fit;
mod sim;
mod track;
mod triangulate;
mod vtr;

use std::path::PathBuf;

/// AutoCBCT operator console and tools.
#[derive(Debug, clap::Parser)]
#[command(
    name = "autocbct",
    version,
    about,
    long_about = None,
    args_conflicts_with_subcommands = true
)]
pub struct Cli {
    #[command(flatten)]
    console: console::ConsoleArgs,

    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Open the operator console (the default; its options as without a subcommand).
    Console(console::ConsoleArgs),
    /// Report ONNX Runtime, the GPU adapters, and the shipped models and assets.
    Doctor,
    /// Calibrate the cameras from the markers seen in a recording.
    Calibrate(calibrate::CalibrateArgs),
    /// Triangulate 2D detections (detections.json) with an anipose/Pose2Sim calibration.
    Triangulate(triangulate::TriangulateArgs),
    /// The virtual test run: a protocol's sweep against a room cloud, collision regions as JSON.
    Vtr(vtr::VtrArgs),
    /// Measure against the simulated suite's ground truth: `--suite lab|clinical --out report/`
    /// writes the paper's tables; `eval keypoints2d` the 2D table alone.
    Eval(eval::EvalArgs),
    /// The whole patient pipeline on a recording: 3D joints, the body and its targets as JSON.
    Track(track::TrackArgs),
    /// Render a simulated scenario into an MCAP recording.
    Sim(sim::SimArgs),
    /// Serve the C-arm controller link protocol from the simulator.
    CarmSim(carm_sim::CarmSimArgs),
    /// Developer tools: regenerate the shipped CAD models.
    #[command(subcommand)]
    Dev(DevCommand),
    /// Time the hot paths (use a release build).
    Bench {
        /// Only benchmarks whose names contain this.
        #[arg(default_value = "")]
        filter: String,
    },
}

#[derive(Debug, clap::Subcommand)]
enum DevCommand {
    /// Write the C-arm and table URDFs and OBJ meshes (the files committed in cad/).
    GenCad {
        /// The output folder.
        #[arg(long, default_value = "cad")]
        out: PathBuf,
    },
    /// Write height-map crops of simulated views with their true joints, for training the depth
    /// keypoint network (npz).
    DepthCrops {
        /// Scenarios, comma-separated.
        #[arg(
            long,
            default_value = "lab-head,lab-radial,draped,cluttered,staff-walkthrough",
            value_delimiter = ','
        )]
        scenario: Vec<String>,
        /// Seeds per scenario (first seed 100: the evaluation uses the scenarios' own).
        #[arg(long, default_value_t = 60)]
        seeds: u64,
        /// Framesets per seed.
        #[arg(long, default_value_t = 4)]
        per_seed: u64,
        /// Crop side, pixels.
        #[arg(long, default_value_t = 128)]
        size: u32,
        /// Cut the second stage's upper-body zoom instead of the whole patient region.
        #[arg(long, conflicts_with = "parts")]
        zoom: bool,
        /// Cut the second stage's part crops (each forearm and the head) instead.
        #[arg(long)]
        parts: bool,
        /// The output npz.
        #[arg(long)]
        out: PathBuf,
    },
    /// Measure each keypoint branch's typical error per joint on the simulated suite, fit the
    /// reliability classifier, and write the fusion's parameters (assets/models/fusion.json).
    FusionCalibrate {
        /// Seeds per scenario (from 300; the evaluation uses the scenarios' own).
        #[arg(long, default_value_t = 20)]
        seeds: u64,
        /// Framesets per seed.
        #[arg(long, default_value_t = 4)]
        frames: u64,
        /// The output JSON.
        #[arg(long, default_value = "assets/models/fusion.json")]
        out: PathBuf,
    },
    /// Write synthetic (keypoints, θ, β) pairs for training the body regressor (npz).
    SmplPairs {
        /// How many pairs.
        #[arg(long, default_value_t = 100_000)]
        n: usize,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Keypoint noise, metres.
        #[arg(long, default_value_t = 0.01)]
        noise_m: f64,
        /// The output npz.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Prints the triangulation's estimate of the detections' noise, when it has one (`track` and
/// `triangulate` end with it).
fn print_detection_noise(noise_px: Option<f64>) {
    if let Some(n) = noise_px {
        println!(
            "the detections' noise, estimated from the joints three cameras saw: {n:.2} px per axis"
        );
    }
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        None => console::run(cli.console),
        Some(Command::Console(args)) => console::run(args),
        Some(Command::Doctor) => doctor::run(),
        Some(Command::Bench { filter }) => bench::run(&filter),
        Some(Command::CarmSim(args)) => carm_sim::run(args),
        Some(Command::Sim(args)) => sim::run(args),
        Some(Command::Calibrate(args)) => calibrate::run(args),
        Some(Command::Triangulate(args)) => triangulate::run(args),
        Some(Command::Vtr(args)) => vtr::run(args),
        Some(Command::Eval(cmd)) => eval::run(cmd),
        Some(Command::Track(args)) => track::run(args),
        Some(Command::Dev(DevCommand::SmplPairs {
            n,
            seed,
            noise_m,
            out,
        })) => {
            let body = autocbct::body::Body::load_default()?;
            let (k, t, b) = autocbct::body::pairs::generate(&body, n, seed, noise_m);
            autocbct::body::npz::write_npz_f64(
                &out,
                &[
                    ("keypoints", vec![n, 15, 3], k),
                    ("theta", vec![n, 72], t),
                    ("betas", vec![n, 10], b),
                ],
            )
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", out.display()))?;
            println!("wrote {n} pairs to {}", out.display());
            Ok(())
        }
        Some(Command::Dev(DevCommand::DepthCrops {
            scenario,
            seeds,
            per_seed,
            size,
            zoom,
            parts,
            out,
        })) => {
            let scenarios = scenario
                .iter()
                .map(|s| autocbct::sim::Scenario::by_name_or_path(s))
                .collect::<Result<Vec<_>, _>>()?;
            let samples = autocbct::detect::training::depth_crops(
                &scenarios,
                100..100 + seeds,
                per_seed,
                size,
                match (zoom, parts) {
                    (true, _) => autocbct::detect::training::CropKind::UpperBody,
                    (_, true) => autocbct::detect::training::CropKind::Parts,
                    _ => autocbct::detect::training::CropKind::Patient,
                },
                &|d, t| eprint!("\rscenario seeds {d}/{t} "),
            )?;
            eprintln!();
            let n = samples.len();
            let s = size as usize;
            let mut height = Vec::with_capacity(n * s * s);
            let (mut uv, mut inf, mut occ) = (Vec::new(), Vec::new(), Vec::new());
            let mut scen = Vec::new();
            for x in &samples {
                height.extend(
                    x.height_m
                        .iter()
                        .map(|v| (f64::from(*v) * 1000.0).round() / 1000.0),
                );
                uv.extend(x.uv.iter().flatten());
                inf.extend(x.in_frustum.iter().map(|b| f64::from(u8::from(*b))));
                occ.extend(x.occluded.iter().map(|b| f64::from(u8::from(*b))));
                let k = scenarios
                    .iter()
                    .position(|c| c.name == x.scenario)
                    .unwrap_or(0);
                scen.push(k as f64);
            }
            autocbct::body::npz::write_npz_f64(
                &out,
                &[
                    ("height_m", vec![n, s, s], height),
                    ("uv", vec![n, 15, 2], uv),
                    ("in_frustum", vec![n, 15], inf),
                    ("occluded", vec![n, 15], occ),
                    ("scenario", vec![n], scen),
                ],
            )
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", out.display()))?;
            println!("wrote {n} crops to {}", out.display());
            Ok(())
        }
        Some(Command::Dev(DevCommand::FusionCalibrate { seeds, frames, out })) => {
            fusion_fit::fusion_calibrate(seeds, frames, &out)
        }
        Some(Command::Dev(DevCommand::GenCad { out })) => {
            autocbct::carm::cadgen::generate_all(&out)
                .map_err(|e| anyhow::anyhow!("writing the CAD models to {}: {e}", out.display()))?;
            println!(
                "wrote floor_carm/, ceiling_carm/ and table/ under {}",
                out.display()
            );
            Ok(())
        }
    }
}
