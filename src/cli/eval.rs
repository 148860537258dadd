//! `autocbct eval`: measurements against the simulated suite's ground truth.
//!
//! `eval keypoints2d` renders scenarios, runs the 2D detector on every view, and prints the
//! paper's Table S1 (PCK@0.1, PCK@0.15 torso-normalized, MPJPE in pixels) per joint, for the
//! first stage alone and with the second stage, and the visibility figures.

use std::time::Instant;

use anyhow::Context;

use autocbct::body::joints::PAPER15_SHORT;
use autocbct::detect::score::Scorecard;
use autocbct::detect::{MultiViewDetector, PatientRegion};
use autocbct::ml::ort_backend::OrtBackend;
use autocbct::sim::{Scenario, SimulatedSuite};

/// `autocbct eval`.
#[derive(Debug, clap::Subcommand)]
pub enum EvalCommand {
    /// 2D keypoints against the truth, per joint (the paper's Table S1).
    Keypoints2d(Keypoints2dArgs),
}

/// `autocbct eval keypoints2d`.
#[derive(Debug, clap::Args)]
pub struct Keypoints2dArgs {
    /// Scenarios, comma-separated (names or TOML paths).
    #[arg(
        long,
        default_value = "lab-head,draped,staff-walkthrough",
        value_delimiter = ','
    )]
    scenario: Vec<String>,
    /// Seed (the scenario's own when absent).
    #[arg(long)]
    seed: Option<u64>,
    /// Framesets per scenario.
    #[arg(long, default_value_t = 12)]
    frames: u64,
    /// Frames between the framesets scored (the staff walk through in between).
    #[arg(long, default_value_t = 10)]
    every: u64,
    /// The keypoint model's sidecar (the shipped MoveNet when absent).
    #[arg(long)]
    model: Option<std::path::PathBuf>,
}

/// Runs `autocbct eval`.
pub fn run(cmd: EvalCommand) -> anyhow::Result<()> {
    match cmd {
        EvalCommand::Keypoints2d(a) => keypoints2d(a),
    }
}

fn keypoints2d(args: Keypoints2dArgs) -> anyhow::Result<()> {
    let rt = autocbct::ml::runtime::runtime(&|l| eprintln!("{l}"))?;
    let backend = OrtBackend::new(rt, 1);
    let sidecar = args
        .model
        .clone()
        .unwrap_or_else(autocbct::detect::onnx::default_rgb_sidecar);
    for name in &args.scenario {
        let scenario = Scenario::by_name_or_path(name)?;
        let seed = args.seed.unwrap_or(scenario.seed);
        let sim = SimulatedSuite::new(scenario, seed)
            .with_context(|| format!("building scenario {name}"))?;
        let mut det = MultiViewDetector::load(&backend, &sidecar, sim.cameras.len())?;
        let state = sim.initial_state.clone();
        let region = PatientRegion::for_suite(&sim.suite, &state, sim.patient.sample.head_first)
            .context("the scenario's table has no patient surface")?;
        let (mut first, mut second) = (Scorecard::default(), Scorecard::default());
        let (mut t_first, mut t_second) = (0.0, 0.0);
        let t0 = Instant::now();
        for k in 0..args.frames {
            let index = k * args.every;
            let (fs, truth) = sim.frame(index, &state);
            for (stage2, card, t) in [
                (false, &mut first, &mut t_first),
                (true, &mut second, &mut t_second),
            ] {
                det.options.second_stage = stage2;
                let t1 = Instant::now();
                let views = det.detect(&fs, &sim.cameras, &region)?;
                *t += t1.elapsed().as_secs_f64() * 1e3;
                for (v, tv) in views.iter().zip(&truth.views) {
                    card.add(&v.joints, &tv.paper15);
                }
            }
            eprint!("\r{name}: frameset {}/{} ", k + 1, args.frames);
        }
        eprintln!("({:.1} s)", t0.elapsed().as_secs_f64());
        println!(
            "\n## {name} (seed {seed}, {} framesets × {} views; model {})\n",
            args.frames,
            sim.cameras.len(),
            det.name()
        );
        println!(
            "| Joint | stage 1 PCK@0.1 | PCK@0.15 | MPJPE px | + stage 2 PCK@0.1 | PCK@0.15 | MPJPE px |"
        );
        println!("|---|---|---|---|---|---|---|");
        for (i, short) in PAPER15_SHORT.iter().enumerate() {
            let (a, b) = (&first.joints[i], &second.joints[i]);
            println!(
                "| {short} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
                a.pck10(),
                a.pck15(),
                a.mpjpe_px(),
                b.pck10(),
                b.pck15(),
                b.mpjpe_px()
            );
        }
        let (a, b) = (first.total(), second.total());
        println!(
            "| **all** | {:.1} | {:.1} | {:.1} | **{:.1}** | **{:.1}** | {:.1} |",
            a.pck10(),
            a.pck15(),
            a.mpjpe_px(),
            b.pck10(),
            b.pck15(),
            b.mpjpe_px()
        );
        println!("| paper (fused RGB-D) | | | | 88.9 | 97.4 | |");
        println!(
            "\nvisibility: {} of {} joints outside the frustum got v < 0.5 ({:.1} %); {} of {} hidden by staff or the C-arm got v < 0.5",
            second.outside.1,
            second.outside.0,
            second.outside_flagged_pct(),
            second.occluded.1,
            second.occluded.0
        );
        println!(
            "latency per frameset (3 views in parallel): stage 1 {:.1} ms, with stage 2 {:.1} ms; views skipped (torso outside the image): {}",
            t_first / args.frames as f64,
            t_second / args.frames as f64,
            second.skipped_views
        );
    }
    println!(
        "\nThe depth branch and the RGB-D fusion are not shipped yet: these are the colour branch's figures."
    );
    Ok(())
}
