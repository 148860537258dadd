//! `autocbct bench move`: what "Move to target" costs before the C-arm starts, and what watching
//! the way costs while it moves. Planning the move (the head-end plan, and where it meets the
//! table's model the turned approaches and the orders of motion) runs on the console's thread
//! when the technologist presses the button; the collision hook's check of the route against the
//! room cloud (in pieces of 2 cm of table travel where the table moves) then runs in the
//! background while the console says "Checking the route". During the move, the move watch
//! checks the next 2 s of the way on every new frameset: timed here from the start of the
//! route's last leg (for a staged route, where the table travels: the dearer check).

use std::time::Duration;

use anyhow::Context as _;
use autocbct::app::move_watch::{HORIZON_S, remaining, within};
use autocbct::bench::{self, BenchResult};
use autocbct::carm::plan::PlanOptions;
use autocbct::carm::protocol::{self, Protocol};
use autocbct::cloud::fuse::{FuseOptions, fuse};
use autocbct::vtr::VtrConfig;
use autocbct::vtr::approach;
use autocbct::vtr::clearance::TableClearance;

/// How often the move watch gets a new frameset: the perception worker's whole step (the
/// simulator's render, the room cloud, the keypoints, the patient model, the collision cloud)
/// on a scenario, one step after another as the worker runs them. The watch stops the motion
/// when none has come for [`autocbct::app::move_watch::BLIND_S`].
pub fn frameset_period(wanted: &dyn Fn(&str) -> bool) -> anyhow::Result<Vec<BenchResult>> {
    let mut out = Vec::new();
    for scenario in ["lab-radial", "cluttered", "draped"] {
        let name = format!("move-watch-frameset-{scenario}");
        if !wanted(&name) {
            continue;
        }
        let mut p = open_pipeline(scenario)?;
        let r = bench::measure(
            &name,
            "the perception worker's step: render, cloud, keypoints, patient model (both cores)",
            Some(Duration::from_secs_f64(
                autocbct::app::move_watch::BLIND_S / 4.0,
            )),
            Duration::from_secs(8),
            8,
            || {
                let _ = p.step();
            },
        );
        println!(
            "{}   ({:.1} framesets in the watch's {:.0} s)",
            r.row(),
            autocbct::app::move_watch::BLIND_S / r.median.as_secs_f64(),
            autocbct::app::move_watch::BLIND_S
        );
        out.push(r);
    }
    Ok(out)
}

/// The console's perception pipeline on a shipped scenario at its own seed.
fn open_pipeline(scenario: &str) -> anyhow::Result<autocbct::app::source::Pipeline> {
    let seed = autocbct::sim::Scenario::by_name_or_path(scenario)?.seed;
    autocbct::app::source::Pipeline::open(&autocbct::app::source::SourceSpec::Sim {
        scenario: scenario.into(),
        seed,
    })
    .map_err(|e| anyhow::anyhow!("opening {scenario}: {e}"))
}

/// What one check of the cameras against their calibration markers costs (the perception
/// worker runs it every [`autocbct::app::camera_watch::CHECK_EVERY`] framesets, and on every
/// frameset while the C-arm moves): marker detection in each colour view, the three views in
/// parallel, on the lab-radial scenario's first frameset.
pub fn camera_watch(wanted: &dyn Fn(&str) -> bool) -> anyhow::Result<Option<BenchResult>> {
    if !wanted("camera-watch") {
        return Ok(None);
    }
    let s = autocbct::sim::Scenario::by_name_or_path("lab-radial")?;
    let seed = s.seed;
    let sim =
        autocbct::sim::SimulatedSuite::new(s, seed).context("building the simulated suite")?;
    let (frameset, _) = sim.frame(0, &sim.initial_state);
    let table_top = sim
        .suite
        .patient_surface(&sim.suite.pose(&sim.initial_state));
    let mut watch = autocbct::app::camera_watch::CameraWatch::new(sim.markers.clone());
    let r = bench::measure(
        "camera-watch",
        &format!(
            "markers checked in {} colour views, in parallel",
            frameset.views.len()
        ),
        None,
        Duration::from_secs(4),
        10,
        || {
            watch.recheck();
            watch.update(&frameset, &sim.cameras, table_top.as_ref());
        },
    );
    println!("{}", r.row());
    Ok(Some(r))
}

/// A scenario at its own seed, the truth of its first frameset and the console's collision
/// cloud of it.
fn first_frameset(
    scenario: &str,
) -> anyhow::Result<(
    autocbct::sim::SimulatedSuite,
    autocbct::sim::truth::GroundTruth,
    std::sync::Arc<autocbct::cloud::PointCloud>,
)> {
    let s = autocbct::sim::Scenario::by_name_or_path(scenario)?;
    let seed = s.seed;
    let sim =
        autocbct::sim::SimulatedSuite::new(s, seed).context("building the simulated suite")?;
    let (fs, truth) = sim.frame(0, &sim.initial_state);
    let pairs: Vec<_> = fs.views.iter().zip(&sim.cameras).collect();
    let cloud = std::sync::Arc::new(fuse(&pairs, &FuseOptions::for_collision_checks()));
    Ok((sim, truth, cloud))
}

/// A move planned on a scenario's first frameset: from the start to the truth's ROI `roi`,
/// with `protocol`, and what its check needs.
struct PlannedMove {
    sim: autocbct::sim::SimulatedSuite,
    cloud: std::sync::Arc<autocbct::cloud::PointCloud>,
    clearance: TableClearance,
    config: VtrConfig,
    proto: Protocol,
    target: nalgebra::Point3<f64>,
    planned: approach::ClearPlan,
}

impl PlannedMove {
    /// Plans the move to `roi` with `protocol` on `scenario`'s first frameset.
    fn new(scenario: &str, roi: &str, protocol_name: &str) -> anyhow::Result<Self> {
        let (sim, truth, cloud) = first_frameset(scenario)?;
        let clearance = TableClearance::new(&sim.suite);
        let proto = Protocol::by_name(&protocol::builtin_dir(), protocol_name)?;
        let t = truth
            .rois
            .get(roi)
            .with_context(|| format!("the scenario's truth has no {roi}"))?;
        let target = nalgebra::Point3::new(t[0], t[1], t[2]);
        let planned = approach::plan_clear(
            &sim.suite,
            &clearance,
            &sim.initial_state,
            target,
            &proto,
            &PlanOptions::default(),
        )
        .with_context(|| format!("planning the move to {roi} on {scenario}"))?;
        Ok(Self {
            sim,
            cloud,
            clearance,
            config: VtrConfig::default(),
            proto,
            target,
            planned,
        })
    }
}

/// What the move watch checks from the start of `route`'s last leg (for a staged route, where
/// the table travels: the dearer check): the next [`HORIZON_S`] of the way.
fn watch_ahead(
    suite: &autocbct::carm::Suite,
    route: &[autocbct::carm::SuiteState],
) -> Vec<autocbct::carm::SuiteState> {
    let velocity: Vec<f64> = autocbct::carm::driver::JointLimit::of_suite(suite)
        .iter()
        .map(|l| l.velocity)
        .collect();
    let from = &route[route.len().saturating_sub(2)];
    within(&remaining(route, from), &velocity, HORIZON_S)
}

/// What a refusal costs when no way to the target is clear: the check of the planned way and
/// of each other way "Move to target" then tries (`approach::other_ways`), one after another as
/// the console's route check runs them, on the draped scenario's groin, where every way sweeps
/// the C through the drape at the table's side (the truth's ROI as the target, the console's
/// collision cloud of the first frameset). Timed twice: alone, and beside the perception
/// pipeline stepping on another thread as the console's worker does (render, cloud, keypoints,
/// patient model on the same scenario), which is what the console's search for another way
/// shares the cores with and what its time budget
/// ([`autocbct::app::carm_panel::OTHER_WAYS_BUDGET`]) has to allow for.
pub fn search(wanted: &dyn Fn(&str) -> bool) -> anyhow::Result<Vec<BenchResult>> {
    let alone = "move-search-draped-rf";
    let beside = "move-search-draped-rf-beside-pipeline";
    if !wanted(alone) && !wanted(beside) {
        return Ok(Vec::new());
    }
    let m = PlannedMove::new("draped", "femoral_artery_right", "femoral-dsa")?;
    let (suite, start, cloud, config) = (&m.sim.suite, &m.sim.initial_state, &m.cloud, &m.config);
    let (clearance, proto, target, planned) = (&m.clearance, &m.proto, m.target, &m.planned);
    let opts = PlanOptions::default();
    // The way the search ends on: 0 the planned one, k the k-th other way, none.
    let mut cleared: Option<usize> = None;
    let mut ways = 0;
    let mut search_once = || {
        let check = |route: &[autocbct::carm::SuiteState]| {
            autocbct::vtr::hook::check_path(cloud, suite, route, config)
                .is_ok_and(|r| r.verdict == autocbct::vtr::Verdict::Clear)
        };
        if check(&planned.route) {
            cleared = Some(0);
            return;
        }
        let others = approach::other_ways(suite, clearance, start, target, proto, &opts, planned);
        ways = others.len();
        // As the console: the first way the check clears ends the search.
        cleared = others.iter().position(|w| check(&w.route)).map(|k| k + 1);
    };
    let mut out = Vec::new();
    let what = "refused: the planned way's check, then other_ways and each one's check";
    if wanted(alone) {
        let r = bench::measure(
            alone,
            what,
            None,
            Duration::from_secs(10),
            3,
            &mut search_once,
        );
        out.push(r);
    }
    if wanted(beside) {
        let load = PipelineLoad::start("draped", true)?;
        let what = format!("{what}, beside the perception pipeline stepping");
        let r = bench::measure(
            beside,
            &what,
            None,
            Duration::from_secs(10),
            3,
            &mut search_once,
        );
        let steps = load.stop("pipeline-step-beside-search")?;
        println!("{}", steps.row());
        out.push(r);
    }
    let ended = cleared.map_or_else(|| "none clear".to_owned(), |k| format!("way {k} clear"));
    for r in &out {
        println!("{}   ({ways} other ways; {ended})", r.row());
    }
    Ok(out)
}

/// What the move watch costs while the perception pipeline runs beside it, as in the console
/// during a move: the watch's check of the next 2 s of the lab-head scenario's move to the right
/// radial artery (from its last leg's start, where the table travels), one check after another,
/// beside the pipeline stepping on the same scenario; once with the pipeline on its own thread
/// pool (the console's set-up) and once with it on the global pool beside the checks. Each
/// prints how long the pipeline's steps took meanwhile: the watch sees the room as old as the
/// step that made its cloud, and stops the motion when none has come for
/// [`autocbct::app::move_watch::BLIND_S`].
pub fn watch_beside(wanted: &dyn Fn(&str) -> bool) -> anyhow::Result<Vec<BenchResult>> {
    let variants = [
        ("move-watch-rw-beside-pipeline", true),
        ("move-watch-rw-beside-pipeline-shared-pool", false),
    ];
    if !variants.iter().any(|(n, _)| wanted(n)) {
        return Ok(Vec::new());
    }
    let m = PlannedMove::new("lab-head", "radial_artery_right", "wrist-dsa")?;
    let (suite, cloud, config) = (&m.sim.suite, &m.cloud, &m.config);
    let ahead = watch_ahead(suite, &m.planned.route);
    let mut out = Vec::new();
    for (name, own_pool) in variants {
        if !wanted(name) {
            continue;
        }
        let load = PipelineLoad::start("lab-head", own_pool)?;
        let pool = if own_pool {
            "its own pool"
        } else {
            "the global pool"
        };
        let r = bench::measure(
            name,
            &format!(
                "the move watch's check of the next {HORIZON_S:.0} s, beside the pipeline on {pool}"
            ),
            None,
            Duration::from_secs(10),
            5,
            || {
                let _ = autocbct::vtr::hook::check_path(cloud, suite, &ahead, config);
            },
        );
        let suffix = if own_pool { "" } else { "-shared-pool" };
        let steps = load.stop(&format!("pipeline-step-beside-watch{suffix}"))?;
        println!("{}\n{}", r.row(), steps.row());
        out.push(r);
        out.push(steps);
    }
    Ok(out)
}

/// The perception pipeline stepping on a named thread of its own, as the console's worker runs
/// it, until stopped: the load a benchmark measures beside.
struct PipelineLoad {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<Vec<Duration>>,
}

impl PipelineLoad {
    /// Opens `scenario` at its own seed and starts stepping it, on the perception's own thread
    /// pool as the console does (`own_pool`) or on the global one, beside the checks.
    fn start(scenario: &str, own_pool: bool) -> anyhow::Result<Self> {
        use std::sync::atomic::{AtomicBool, Ordering};
        let mut pipeline = open_pipeline(scenario)?;
        if !own_pool {
            pipeline.share_the_global_pool();
        }
        // One step before the clock starts: the first loads the models.
        let _ = pipeline.step();
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("bench-pipeline-load".into())
            .spawn(move || {
                let mut steps = Vec::new();
                while !flag.load(Ordering::Relaxed) {
                    let t = std::time::Instant::now();
                    let _ = pipeline.step();
                    steps.push(t.elapsed());
                }
                steps
            })
            .context("starting the pipeline's thread")?;
        Ok(Self { stop, thread })
    }

    /// Stops the pipeline; how long its steps took meanwhile, as the benchmark `name`.
    fn stop(self, name: &str) -> anyhow::Result<BenchResult> {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let steps = self
            .thread
            .join()
            .map_err(|_| anyhow::anyhow!("the pipeline's thread panicked"))?;
        anyhow::ensure!(!steps.is_empty(), "the pipeline made no frameset meanwhile");
        Ok(bench::from_samples(
            name,
            "the perception pipeline's step meanwhile",
            None,
            steps,
        ))
    }
}

/// The targets timed: the ROI, its protocol, and the benchmark's name.
const TARGETS: [(&str, &str, &str); 3] = [
    ("femoral_artery_right", "femoral-dsa", "rf"),
    ("radial_artery_right", "wrist-dsa", "rw"),
    ("head_top", "head-cbct-200", "head-top"),
];

/// Plans and checks the moves to the right femoral artery, the right radial artery and the head
/// top on the lab-head scenario's first frameset (the truth's ROIs as targets, the console's
/// collision cloud).
pub fn moves(wanted: &dyn Fn(&str) -> bool) -> anyhow::Result<Vec<BenchResult>> {
    let names: Vec<String> = TARGETS
        .iter()
        .flat_map(|(_, _, n)| {
            [
                format!("move-plan-{n}"),
                format!("move-check-{n}"),
                format!("move-watch-{n}"),
            ]
        })
        .collect();
    if !names.iter().any(|n| wanted(n)) {
        return Ok(Vec::new());
    }
    let (sim, truth, cloud) = first_frameset("lab-head")?;
    let suite = &sim.suite;
    let start = sim.initial_state.clone();
    let clearance = TableClearance::new(suite);
    let config = VtrConfig::default();
    let dir = protocol::builtin_dir();
    let mut out = Vec::new();
    for (roi, proto, name) in TARGETS {
        let proto = Protocol::by_name(&dir, proto)?;
        let t = truth
            .rois
            .get(roi)
            .with_context(|| format!("the scenario's truth has no {roi}"))?;
        let target = nalgebra::Point3::new(t[0], t[1], t[2]);
        let plan = || {
            approach::plan_clear(
                suite,
                &clearance,
                &start,
                target,
                &proto,
                &PlanOptions::default(),
            )
        };
        let planned = plan().with_context(|| format!("planning the move to {roi}"))?;
        let plan_name = format!("move-plan-{name}");
        if wanted(&plan_name) {
            let r = bench::measure(
                &plan_name,
                &format!(
                    "plan the move to {roi} with its approach and order ({:.0}°, {})",
                    planned.approach_yaw_rad.to_degrees(),
                    planned.order.describe()
                ),
                None,
                Duration::from_secs(3),
                5,
                || {
                    let _ = plan();
                },
            );
            println!("{}", r.row());
            out.push(r);
        }
        let check_name = format!("move-check-{name}");
        if wanted(&check_name) {
            let verdict = autocbct::vtr::hook::check_path(&cloud, suite, &planned.route, &config)
                .map(|r| format!("{:?}", r.verdict))
                .unwrap_or_else(|e| format!("not checked: {e}"));
            let r = bench::measure(
                &check_name,
                &format!(
                    "the collision hook's check of its route ({} waypoints, {} points; {verdict})",
                    planned.route.len(),
                    cloud.len()
                ),
                None,
                Duration::from_secs(4),
                3,
                || {
                    let _ = autocbct::vtr::hook::check_path(&cloud, suite, &planned.route, &config);
                },
            );
            println!("{}", r.row());
            out.push(r);
        }
        let watch_name = format!("move-watch-{name}");
        if wanted(&watch_name) {
            let ahead = watch_ahead(suite, &planned.route);
            let r = bench::measure(
                &watch_name,
                &format!(
                    "the move watch's check of the next {HORIZON_S:.0} s of the way from the last leg's start"
                ),
                None,
                Duration::from_secs(4),
                3,
                || {
                    let _ = autocbct::vtr::hook::check_path(&cloud, suite, &ahead, &config);
                },
            );
            println!("{}", r.row());
            out.push(r);
        }
    }
    Ok(out)
}
