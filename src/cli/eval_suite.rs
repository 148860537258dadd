//! `autocbct eval --suite lab|clinical --out report/`: the paper's tables reproduced on the
//! simulated suite against its ground truth, written as a Markdown report with PNG plots.
//!
//! Every run renders a patient at a table and C-arm start pose, tracks it with the whole
//! pipeline (fused 2D keypoints, triangulation, temporal consolidation, body fit), positions the
//! C-arm on three targets (right femoral artery, right radial artery, head top) and measures
//! where the isocenter lands against the true target, checks each move's path as the console's
//! collision hook does against the truth of that path, runs the head protocol's virtual test run
//! against the truth's collision sets, and repeats the radial artery with each part of the
//! pipeline switched off (the ablation). Times that depend on the machine (compute) are kept
//! apart from the simulated ones, so two runs with the same seed give the same figures.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use glam::DVec3;

use autocbct::body::estimate::BodyEstimator;
use autocbct::body::joints::KeypointSet;
use autocbct::body::regressor::{self, BodyRegressor};
use autocbct::body::{Body, PosedBody, RoiId};
use autocbct::carm::driver::sim::SimDriver;
use autocbct::carm::driver::{CArmDriver, JointLimit, MoveRequest};
use autocbct::carm::plan::PlanOptions;
use autocbct::carm::protocol::{self, Protocol};
use autocbct::carm::system::SuiteState;
use autocbct::cloud::fuse::{FuseOptions, fuse};
use autocbct::detect::score::Scorecard;
use autocbct::detect::{MultiViewDetector, PatientRegion};
use autocbct::ml::ort_backend::OrtBackend;
use autocbct::sim::{Scenario, SimulatedSuite};
use autocbct::track::{Tracker, TrackerOptions};
use autocbct::vtr::approach;
use autocbct::vtr::clearance::TableClearance;

use super::eval_report::{self, Report, RunResult, Target};

/// Framesets tracked per run before positioning.
pub const FRAMES: u64 = 8;

/// `autocbct eval --suite`.
#[derive(Debug, clap::Args)]
pub struct SuiteArgs {
    /// `lab` (3 table positions × 3 C-arm starts × the repetitions) or `clinical` (60 subjects
    /// with drapes, staff and clutter).
    #[arg(long)]
    pub suite: Option<String>,
    /// Where the report goes.
    #[arg(long, default_value = "report")]
    pub out: PathBuf,
    /// Repetitions per table and C-arm position (lab; the paper's protocol has 10).
    #[arg(long, default_value_t = 10)]
    pub reps: u64,
    /// The first seed.
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// Only the first this many runs of the suite, for a quick look (the report says how many
    /// of the suite's runs it holds).
    #[arg(long)]
    pub runs: Option<usize>,
}

/// One run's set-up.
struct RunSpec {
    scenario: String,
    seed: u64,
    table: (f64, f64),
    propeller_deg: f64,
}

fn runs(args: &SuiteArgs, suite: &str) -> anyhow::Result<Vec<RunSpec>> {
    let mut out = Vec::new();
    match suite {
        "lab" => {
            for (t, table) in [(-0.05, -0.10), (0.0, 0.0), (0.05, 0.10)]
                .into_iter()
                .enumerate()
            {
                for (c, propeller_deg) in [0.0, 30.0, -30.0].into_iter().enumerate() {
                    for r in 0..args.reps {
                        out.push(RunSpec {
                            scenario: "lab-head".into(),
                            seed: args.seed + (t as u64 * 3 + c as u64) * 100 + r,
                            table,
                            propeller_deg,
                        });
                    }
                }
            }
        }
        "clinical" => {
            // 26 and 34 subjects, as the paper's two clinical groups.
            for i in 0..60u64 {
                let scenario = if i < 26 {
                    ["draped", "staff-walkthrough"][(i % 2) as usize]
                } else {
                    ["cluttered", "draped", "staff-walkthrough"][(i % 3) as usize]
                };
                out.push(RunSpec {
                    scenario: scenario.into(),
                    seed: args.seed + i,
                    table: (0.0, 0.0),
                    propeller_deg: 0.0,
                });
            }
        }
        other => anyhow::bail!("--suite {other}: lab or clinical"),
    }
    Ok(out)
}

/// Runs the suite and writes the report.
pub fn run(args: &SuiteArgs) -> anyhow::Result<()> {
    let suite = args.suite.clone().unwrap_or_else(|| "lab".into());
    let mut specs = runs(args, &suite)?;
    let suite_runs = specs.len();
    if let Some(n) = args.runs {
        anyhow::ensure!(n > 0, "--runs 0: at least one run is needed for a report");
        specs.truncate(n);
    }
    let rt = autocbct::ml::runtime::runtime(&|l| eprintln!("{l}"))?;
    let backend = OrtBackend::new(rt, 1);
    let body = Body::shared_default()?;
    let protocols = protocol::builtin_dir();
    let head = Protocol::by_name(&protocols, "head-cbct-200")?;
    let wrist = Protocol::by_name(&protocols, "wrist-dsa")?;
    let femoral = Protocol::by_name(&protocols, "femoral-dsa")?;
    let mut tracker: Option<Tracker> = None;
    let mut results = Vec::with_capacity(specs.len());
    let t0 = Instant::now();
    for (k, spec) in specs.iter().enumerate() {
        let scenario = Scenario::by_name_or_path(&spec.scenario)?;
        let sim = SimulatedSuite::with_body(scenario, spec.seed, body.clone())
            .with_context(|| format!("{} seed {}", spec.scenario, spec.seed))?;
        let tracker = match &mut tracker {
            Some(t) => {
                t.set_cameras(sim.cameras.clone());
                t
            }
            None => {
                let det = MultiViewDetector::load_default(&backend, sim.cameras.len())?;
                let est = BodyEstimator::new(
                    body.clone(),
                    BodyRegressor::load(&backend, &regressor::default_path())?,
                );
                tracker.insert(Tracker::new(
                    det,
                    sim.cameras.clone(),
                    est,
                    TrackerOptions::default(),
                ))
            }
        };
        let r = run_one(&sim, spec, tracker, &body, [&femoral, &wrist, &head])?;
        results.push(r);
        let done = k + 1;
        let eta = t0.elapsed().as_secs_f64() / done as f64 * (specs.len() - done) as f64;
        eprint!(
            "\r{suite}: run {done}/{} ({:.0} s, about {:.0} s left) ",
            specs.len(),
            t0.elapsed().as_secs_f64(),
            eta
        );
    }
    eprintln!();
    let report = Report {
        suite: suite.clone(),
        runs: results,
        suite_runs,
        seed: args.seed,
        wall_s: t0.elapsed().as_secs_f64(),
    };
    eval_report::write(&report, &args.out)?;
    super::eval_runs::write(&report, &args.out)?;
    println!(
        "wrote {} ({} runs in {:.0} s)",
        args.out.join("README.md").display(),
        report.runs.len(),
        report.wall_s
    );
    Ok(())
}

/// The start pose: the scenario's, with the table offset and the propeller turned, with the
/// offsets it was made with. A start past a joint's limit, or with the C-arm touching the table
/// or anything else (the table raised 5 cm and slid 10 cm toward the stand put its head end in
/// the C's arc on 17–25 of 100 lab-head seeds: `examples/start_contact.rs`), is no room to
/// measure in: the propeller's turn alone is tried, then the scenario's own start.
fn start_state(sim: &SimulatedSuite, spec: &RunSpec) -> (SuiteState, (f64, f64), f64) {
    let suite = &sim.suite;
    let offset = |table: (f64, f64), propeller_deg: f64| {
        let mut s = sim.initial_state.clone();
        for (name, d) in [("table_height", table.0), ("table_longitudinal", table.1)] {
            if let Some(v) = suite.get(&s, name) {
                suite.set(&mut s, name, v + d);
            }
        }
        if let Some(v) = suite.get(&s, "propeller") {
            suite.set(&mut s, "propeller", v + propeller_deg.to_radians());
        }
        s
    };
    for (table, propeller_deg) in [
        (spec.table, spec.propeller_deg),
        ((0.0, 0.0), spec.propeller_deg),
    ] {
        let s = offset(table, propeller_deg);
        if suite.limit_violation(&s).is_none() && sim.contact_at(&s).is_none() {
            return (s, table, propeller_deg);
        }
    }
    (sim.initial_state.clone(), (0.0, 0.0), 0.0)
}

fn run_one(
    sim: &SimulatedSuite,
    spec: &RunSpec,
    tracker: &mut Tracker,
    body: &Body,
    protocols: [&Protocol; 3],
) -> anyhow::Result<RunResult> {
    let suite = &sim.suite;
    // The C-arm's and the table's models, for planning each move as the console does.
    let clearance = TableClearance::new(suite);
    let (start, table_offset_m, propeller_start_deg) = start_state(sim, spec);
    let region = PatientRegion::for_suite(suite, &start, sim.patient.sample.head_first)
        .context("the table has no patient surface")?;
    let frames: Vec<_> = (0..FRAMES).map(|k| sim.frame(k * 3, &start)).collect();
    let truth = &frames[frames.len() - 1].1;
    let mut result = RunResult {
        scenario: spec.scenario.clone(),
        seed: spec.seed,
        table_offset_m,
        propeller_start_deg,
        table_offset_dropped: table_offset_m != spec.table,
        ..RunResult::default()
    };
    // The ablation's variants, the full pipeline first.
    for variant in 0..eval_report::ABLATION.len() {
        let mut opts = TrackerOptions::default();
        match variant {
            1 => {
                opts.crown = None;
                opts.forearm = None;
            }
            2 => opts.consolidate = false,
            3 => opts.triangulation.weighted = false,
            4 => opts.auxiliary_scores = false,
            5 => opts.line_of_sight = None,
            _ => {}
        }
        tracker.set_options(opts);
        tracker.detector_mut().options.second_stage = variant != 1;
        tracker.detector_mut().options.part_crops = variant != 6;
        let mut last = None;
        let mut s1 = Scorecard::default();
        for (fs, gt) in &frames {
            let f = tracker.step(fs, &region)?;
            if variant == 0 {
                for (v, t) in f.views.iter().zip(&gt.views) {
                    s1.add(&v.joints, &t.paper15);
                }
            }
            last = Some(f);
        }
        let Some(f) = last else { continue };
        let Ok(est) = &f.body else {
            result.ablation_rw_m[variant] = None;
            continue;
        };
        let target = |id: RoiId| est.targets.iter().find(|t| t.location.id == id);
        let rw = target(RoiId::RadialArteryRight).and_then(|t| {
            position(
                sim,
                &clearance,
                &start,
                t.location.position,
                &truth.rois,
                RoiId::RadialArteryRight,
                protocols[1],
            )
        });
        result.ablation_rw_m[variant] = rw.map(|p| p.error_xy_m);
        if variant != 0 {
            continue;
        }
        result.s1 = s1;
        // Table S2: the fitted mesh's keypoints against the truth.
        let mut posed = PosedBody::for_model(&body.model);
        body.model.forward(&est.fit.params, &mut posed);
        let kp = body.keypoints.keypoints(KeypointSet::Paper15, &posed);
        result.s2 = kp
            .iter()
            .zip(&truth.paper15)
            .map(|(p, t)| {
                let d = *p - DVec3::from(*t);
                [d.x.abs(), d.y.abs(), d.length()]
            })
            .collect();
        let aims = [
            (RoiId::FemoralArteryRight, protocols[0]),
            (RoiId::RadialArteryRight, protocols[1]),
            (RoiId::HeadTop, protocols[2]),
        ];
        for (slot, (id, proto)) in aims.into_iter().enumerate() {
            let from_depth = match id {
                RoiId::HeadTop => f.crown.is_some(),
                RoiId::RadialArteryRight => f.forearms[0].is_some(),
                _ => false,
            };
            result.targets[slot] = target(id).and_then(|t| {
                position(
                    sim,
                    &clearance,
                    &start,
                    t.location.position,
                    &truth.rois,
                    id,
                    proto,
                )
                .map(|p| Target {
                    from_depth,
                    radius95_m: t.radius95_m,
                    ..p
                })
            });
        }
        // Each move's collision check, on the room as seen at the start, against its truth.
        if let Some((fs, _)) = frames.last() {
            let pairs: Vec<_> = fs.views.iter().zip(&sim.cameras).collect();
            let cloud = std::sync::Arc::new(fuse(&pairs, &FuseOptions::for_collision_checks()));
            // The scenario time of the frameset the cloud is of (the staff stand there then).
            let cloud_at_s = sim.time_of((FRAMES - 1) * 3);
            for (slot, (id, proto)) in aims.into_iter().enumerate() {
                let Some(t) = result.targets[slot].clone() else {
                    continue;
                };
                let (Some(planned), Some(aim)) = (t.way.as_ref(), target(id)) else {
                    continue;
                };
                // When the room refuses the planned way, the other ways, as the console tries
                // them.
                let p = aim.location.position;
                let others = || {
                    approach::other_ways(
                        suite,
                        &clearance,
                        &start,
                        nalgebra::Point3::new(p.x, p.y, p.z),
                        proto,
                        &PlanOptions::default(),
                        planned,
                    )
                };
                let (check, taken) =
                    super::eval_moves::check(sim, &cloud, cloud_at_s, &t.route, others)?;
                result.moves[slot] = Some(check);
                // The move made goes the way taken: it lands where that way ends.
                if let Some(way) = taken {
                    result.targets[slot] =
                        landing(sim, &start, way, &truth.rois, id).map(|l| Target {
                            from_depth: t.from_depth,
                            radius95_m: t.radius95_m,
                            ..l
                        });
                }
            }
        }
        // The head protocol's virtual test run at the head position, against the truth.
        if let Some(Target {
            state: Some(at), ..
        }) = &result.targets[2]
        {
            let (fs, _) = sim.frame(FRAMES * 3, at);
            let pairs: Vec<_> = fs.views.iter().zip(&sim.cameras).collect();
            let cloud = fuse(&pairs, &FuseOptions::for_collision_checks());
            let traj = autocbct::vtr::protocol_trajectory(suite, at, protocols[2]);
            let t1 = Instant::now();
            let v = autocbct::vtr::run(&cloud, suite, &traj, &autocbct::vtr::VtrConfig::default())?;
            let compute_ms = t1.elapsed().as_secs_f64() * 1e3;
            let truth = autocbct::sim::truth::collisions(sim, at, protocols[2], 0.02);
            result.vtr = Some(eval_report::VtrRun {
                detected: v.verdict == autocbct::vtr::Verdict::Collision,
                truly_hit: truth.obstacles.iter().any(|o| o.hit),
                truth_clearance_m: truth
                    .obstacles
                    .iter()
                    .filter_map(|o| o.min_distance_m)
                    .reduce(f64::min),
                compute_ms,
                physical_s: traj.last().map_or(0.0, |(t, _)| *t),
            });
        }
    }
    Ok(result)
}

/// Plans to an estimated target, simulates the motion, and measures where the isocenter lands
/// against the true target (moved with the table), in the X–Y plane.
fn position(
    sim: &SimulatedSuite,
    clearance: &TableClearance,
    start: &SuiteState,
    estimate: DVec3,
    true_rois: &std::collections::BTreeMap<String, [f64; 3]>,
    id: RoiId,
    proto: &Protocol,
) -> Option<Target> {
    // As the console plans it: the approach that keeps the C clear of the table, and the order
    // of motion that keeps it clear on the way.
    let Ok(way) = approach::plan_clear(
        &sim.suite,
        clearance,
        start,
        nalgebra::Point3::new(estimate.x, estimate.y, estimate.z),
        proto,
        &PlanOptions::default(),
    ) else {
        return Some(Target {
            error_xy_m: f64::INFINITY,
            ..Target::default()
        });
    };
    landing(sim, start, way, true_rois, id)
}

/// Where the isocenter lands against the true target (moved with the table), in the X–Y plane,
/// when the C-arm goes `way` from `start`.
fn landing(
    sim: &SimulatedSuite,
    start: &SuiteState,
    way: approach::ClearPlan,
    true_rois: &std::collections::BTreeMap<String, [f64; 3]>,
    id: RoiId,
) -> Option<Target> {
    let suite = &sim.suite;
    let truth = DVec3::from(*true_rois.get(id.key())?);
    let state = &way.plan.state;
    // The true target rides with the table.
    let (s0, s1) = (
        suite.patient_surface(&suite.pose(start))?,
        suite.patient_surface(&suite.pose(state))?,
    );
    let moved = s1 * s0.inverse() * nalgebra::Point3::new(truth.x, truth.y, truth.z);
    let iso = suite.beam(&suite.pose(state))?.isocenter;
    let error_xy_m = (iso.x - moved.x).hypot(iso.y - moved.y);
    Some(Target {
        error_xy_m,
        motion_s: motion_time(suite, &way.route),
        state: Some(state.clone()),
        route: way.route.clone(),
        way: Some(way),
        from_depth: false,
        radius95_m: f64::NAN,
    })
}

/// The simulated motion's duration, seconds (the built-in simulator's velocity and acceleration
/// limits), stepping its clock.
fn motion_time(suite: &autocbct::carm::Suite, route: &[SuiteState]) -> f64 {
    let (Some(from), Some(to)) = (route.first(), route.last()) else {
        return f64::NAN;
    };
    if route.len() > 2 {
        // A staged route is sent as a timed trajectory (the console's leg times).
        let velocity: Vec<f64> = JointLimit::of_suite(suite)
            .iter()
            .map(|j| j.velocity)
            .collect();
        return approach::leg_times(route, &velocity, approach::LEG_VELOCITY_SHARE)
            .last()
            .copied()
            .unwrap_or(f64::NAN);
    }
    let mut drv = SimDriver::manual(JointLimit::of_suite(suite), suite.flatten(from));
    let clock = drv.clock();
    let targets = suite
        .joint_names()
        .into_iter()
        .zip(suite.flatten(to))
        .collect();
    let Ok(id) = drv.move_to(&MoveRequest {
        targets,
        ..MoveRequest::default()
    }) else {
        return f64::NAN;
    };
    let dt = 0.02;
    let mut t = 0.0;
    while t < 120.0 {
        clock.advance(dt);
        t += dt;
        let s = drv.state();
        if s.arrived == Some(id) && !s.moving {
            return t;
        }
    }
    f64::INFINITY
}
