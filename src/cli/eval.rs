//! `autocbct eval`: measurements against the simulated suite's ground truth.
//!
//! `eval keypoints2d` renders scenarios, runs the 2D detector on every view, and prints the
//! paper's Table S1 (PCK@0.1, PCK@0.15 torso-normalized, MPJPE in pixels) per joint for the
//! colour branch, the depth branch and the fused detector, the colour branch without its second
//! stage, the visibility figures and the latencies.

use std::time::Instant;

use anyhow::Context;

use autocbct::body::joints::PAPER15_SHORT;
use autocbct::detect::score::{Scorecard, nearer_of};
use autocbct::detect::{Branches, MultiViewDetector, PatientRegion};
use autocbct::ml::ort_backend::OrtBackend;
use autocbct::sim::{Scenario, SimulatedSuite};

/// `autocbct eval`: `--suite lab|clinical` for the report, or a subcommand.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct EvalArgs {
    /// A single measurement instead of the suite.
    #[command(subcommand)]
    cmd: Option<EvalCommand>,
    /// The suite and its report.
    #[command(flatten)]
    suite: super::eval_suite::SuiteArgs,
}

/// `autocbct eval`'s single measurements.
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
    /// Seeds pooled per scenario: `--seed` (or the scenario's own) and the ones after it.
    #[arg(long, default_value_t = 1)]
    seeds: u64,
    /// Framesets per scenario.
    #[arg(long, default_value_t = 12)]
    frames: u64,
    /// Frames between the framesets scored (the staff walk through in between).
    #[arg(long, default_value_t = 10)]
    every: u64,
    /// A keypoint model's sidecar, scored alone (the shipped colour and depth branches when
    /// absent).
    #[arg(long)]
    model: Option<std::path::PathBuf>,
    /// Runs of the depth branch on shifted crops (1, 2 or 4; the detector's default when
    /// absent).
    #[arg(long)]
    depth_shifts: Option<usize>,
    /// Runs of the depth zoom on shifted crops (1, 2 or 4; the detector's default when absent).
    #[arg(long)]
    zoom_shifts: Option<usize>,
    /// Whether the colour branch also runs again on its upper-body zoom when fused
    /// (`true`/`false`; the detector's default when absent).
    #[arg(long)]
    colour_zoom_fused: Option<bool>,
    /// Whether the depth branch also runs on the mirrored crops (`true`/`false`; the
    /// detector's default when absent).
    #[arg(long)]
    depth_flip: Option<bool>,
    /// Whether the depth branch's second stage also refines each forearm and the head on their
    /// own tight crops (`true`/`false`; the detector's default when absent).
    #[arg(long)]
    part_crops: Option<bool>,
    /// The share of the score so far a part crop's point needs to replace it (the detector's
    /// default when absent).
    #[arg(long)]
    part_ratio: Option<f64>,
    /// The share of its crop's side a part crop's point may move the one so far (the
    /// detector's default when absent).
    #[arg(long)]
    part_gate: Option<f64>,
}

/// Runs `autocbct eval`.
pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    match args.cmd {
        Some(EvalCommand::Keypoints2d(a)) => keypoints2d(a),
        None => super::eval_suite::run(&args.suite),
    }
}

/// The variants scored, in table order.
const VARIANTS: [(&str, Branches, bool); 5] = [
    ("RGB stage 1", Branches::Rgb, false),
    ("RGB", Branches::Rgb, true),
    ("depth stage 1", Branches::Depth, false),
    ("depth", Branches::Depth, true),
    ("fused", Branches::Fused, true),
];

fn load_detector(
    backend: &OrtBackend,
    model: Option<&std::path::Path>,
    views: usize,
) -> anyhow::Result<MultiViewDetector> {
    Ok(match model {
        Some(m) => MultiViewDetector::load(backend, m, views)?,
        None => MultiViewDetector::load_default(backend, views)?,
    })
}

/// Runs every variant on every view of `frames` framesets (every `every` frames) of a scenario.
fn score_scenario(
    det: &mut MultiViewDetector,
    sim: &SimulatedSuite,
    frames: u64,
    every: u64,
    progress: &dyn Fn(u64),
) -> anyhow::Result<(Vec<Scorecard>, Vec<f64>)> {
    let state = sim.initial_state.clone();
    let region = PatientRegion::for_suite(&sim.suite, &state, sim.patient.sample.head_first)
        .context("the scenario's table has no patient surface")?;
    // One card per variant, then the oracle's pick of the nearer branch per joint.
    let mut cards = vec![Scorecard::default(); VARIANTS.len() + 1];
    let mut times = vec![0.0; VARIANTS.len()];
    for k in 0..frames {
        let (fs, truth) = sim.frame(k * every, &state);
        let mut found = vec![Vec::new(); VARIANTS.len()];
        for (v, (_, branches, stage2)) in VARIANTS.iter().enumerate() {
            if !det.supports(*branches) {
                continue;
            }
            det.options.branches = *branches;
            det.options.second_stage = *stage2;
            let t1 = Instant::now();
            let views = det.detect(&fs, &sim.cameras, &region)?;
            times[v] += t1.elapsed().as_secs_f64() * 1e3 / frames as f64;
            for (d, tv) in views.iter().zip(&truth.views) {
                cards[v].add(&d.joints, &tv.paper15);
            }
            found[v] = views;
        }
        // The full colour and depth branches (variants 1 and 3), when both ran.
        for ((r, d), tv) in found[1].iter().zip(&found[3]).zip(&truth.views) {
            let best = nearer_of(&r.joints, &d.joints, &tv.paper15);
            cards[VARIANTS.len()].add(&best, &tv.paper15);
        }
        progress(k + 1);
    }
    Ok((cards, times))
}

fn keypoints2d(args: Keypoints2dArgs) -> anyhow::Result<()> {
    let rt = autocbct::ml::runtime::runtime(&|l| eprintln!("{l}"))?;
    let backend = OrtBackend::new(rt, 1);
    for name in &args.scenario {
        let scenario = Scenario::by_name_or_path(name)?;
        let seed = args.seed.unwrap_or(scenario.seed);
        let n_seeds = args.seeds.max(1);
        let mut cards = vec![Scorecard::default(); VARIANTS.len() + 1];
        let mut times = vec![0.0; VARIANTS.len()];
        let mut det = None;
        let mut views = 0;
        let t0 = Instant::now();
        for s in seed..seed + n_seeds {
            let sim = SimulatedSuite::new(scenario.clone(), s)
                .with_context(|| format!("building scenario {name} seed {s}"))?;
            views = sim.cameras.len();
            let det = match &mut det {
                Some(d) => d,
                None => {
                    let d = det.insert(load_detector(&backend, args.model.as_deref(), views)?);
                    if let Some(n) = args.depth_shifts {
                        d.options.depth_shifts = n;
                    }
                    if let Some(n) = args.zoom_shifts {
                        d.options.zoom_shifts = n;
                    }
                    if let Some(z) = args.colour_zoom_fused {
                        d.options.colour_zoom_fused = z;
                    }
                    if let Some(f) = args.depth_flip {
                        d.options.depth_flip = f;
                    }
                    if let Some(p) = args.part_crops {
                        d.options.part_crops = p;
                    }
                    if let Some(r) = args.part_ratio {
                        d.options.part_score_ratio = r;
                    }
                    if let Some(g) = args.part_gate {
                        d.options.part_gate = g;
                    }
                    d
                }
            };
            let (c, t) = score_scenario(det, &sim, args.frames, args.every, &|k| {
                eprint!("\r{name} seed {s}: frameset {k}/{} ", args.frames)
            })?;
            for (a, b) in cards.iter_mut().zip(&c) {
                a.merge(b);
            }
            for (a, b) in times.iter_mut().zip(&t) {
                *a += b / n_seeds as f64;
            }
        }
        let Some(det) = det else { continue };
        eprintln!("({:.1} s)", t0.elapsed().as_secs_f64());
        let seeds = if n_seeds == 1 {
            format!("seed {seed}")
        } else {
            format!("seeds {seed}..{}", seed + n_seeds - 1)
        };
        println!(
            "\n## {name} ({seeds}, {} framesets x {views} views each; {})\n",
            args.frames,
            if det.has_depth() {
                "colour and depth branches"
            } else {
                "colour branch only"
            }
        );
        println!(
            "| Joint | RGB PCK@0.1 | PCK@0.15 | px | depth PCK@0.1 | PCK@0.15 | px | fused PCK@0.1 | PCK@0.15 | px |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|");
        let cell = |c: &Scorecard, i: Option<usize>| {
            let j = i.map_or_else(|| c.total(), |i| c.joints[i].clone());
            if j.n == 0 {
                "– | – | –".to_owned()
            } else {
                format!("{:.1} | {:.1} | {:.1}", j.pck10(), j.pck15(), j.mpjpe_px())
            }
        };
        for (i, short) in PAPER15_SHORT.iter().enumerate() {
            println!(
                "| {short} | {} | {} | {} |",
                cell(&cards[1], Some(i)),
                cell(&cards[3], Some(i)),
                cell(&cards[4], Some(i))
            );
        }
        println!(
            "| **all** | {} | {} | {} |",
            cell(&cards[1], None),
            cell(&cards[3], None),
            cell(&cards[4], None)
        );
        println!("| paper (fused RGB-D) | | | | | | | 88.9 | 97.4 | |");
        println!();
        for (branch, card) in [("RGB", &cards[0]), ("depth", &cards[2])] {
            let s1 = card.total();
            if s1.n > 0 {
                println!(
                    "{branch} without the second stage: PCK@0.1 {:.1}, PCK@0.15 {:.1}, {:.1} px",
                    s1.pck10(),
                    s1.pck15(),
                    s1.mpjpe_px()
                );
            }
        }
        let oracle = cards[VARIANTS.len()].total();
        if oracle.n > 0 {
            println!(
                "the nearer branch per joint, picked by an oracle that knows the truth (what picking can reach): PCK@0.1 {:.1}, PCK@0.15 {:.1}, {:.1} px",
                oracle.pck10(),
                oracle.pck15(),
                oracle.mpjpe_px()
            );
        }
        let fused = if det.supports(Branches::Fused) {
            &cards[4]
        } else {
            &cards[1]
        };
        println!(
            "visibility: {} of {} joints outside the frustum got v < 0.5 ({:.1} %); {} of {} hidden by staff or the C-arm got v < 0.5",
            fused.outside.1,
            fused.outside.0,
            fused.outside_flagged_pct(),
            fused.occluded.1,
            fused.occluded.0
        );
        println!(
            "latency per frameset (all views in parallel): RGB stage 1 {:.1} ms, RGB {:.1} ms, depth stage 1 {:.1} ms, depth {:.1} ms, fused {:.1} ms",
            times[0], times[1], times[2], times[3], times[4]
        );
    }
    Ok(())
}
