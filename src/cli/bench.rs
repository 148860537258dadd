//! `autocbct bench`: runs the benchmarks whose names contain the filter and prints a table.

use std::time::Duration;

use anyhow::Context as _;
use autocbct::bench::{self, BenchResult, Contender};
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
    results.extend(cloud(&wanted)?);
    results.extend(vtr(&wanted)?);
    results.extend(super::bench_moves::moves(&wanted)?);
    results.extend(super::bench_moves::search(&wanted)?);
    results.extend(super::bench_moves::watch_beside(&wanted)?);
    results.extend(super::bench_moves::frameset_period(&wanted)?);
    results.extend(super::bench_moves::camera_watch(&wanted)?);
    if wanted("patient-3d")
        && let Some(r) = patient_3d()?
    {
        println!("{}", r.row());
        results.push(r);
    }
    results.extend(keypoints(&wanted)?);
    if results.is_empty() {
        anyhow::bail!("no benchmark matches '{filter}'");
    }
    Ok(())
}

/// The 2D keypoint detector: each branch on one view, and all three views fused (in parallel).
fn keypoints(wanted: &dyn Fn(&str) -> bool) -> anyhow::Result<Vec<BenchResult>> {
    use autocbct::detect::{Branches, MultiViewDetector, PatientRegion};
    let names = [
        "keypoints-rgb-1view",
        "keypoints-depth-1view",
        "keypoints-fused-3views",
        "keypoints-fused-3views-one-session",
        "position-check-3views",
    ];
    if !names.iter().any(|n| wanted(n)) {
        return Ok(Vec::new());
    }
    let rt = match autocbct::ml::runtime::runtime(&|l| eprintln!("{l}")) {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("keypoints skipped: {e}");
            return Ok(Vec::new());
        }
    };
    let backend = autocbct::ml::ort_backend::OrtBackend::new(rt, 1);
    let s = autocbct::sim::Scenario::by_name_or_path("lab-radial")?;
    let seed = s.seed;
    let sim =
        autocbct::sim::SimulatedSuite::new(s, seed).context("building the simulated suite")?;
    let (fs, _) = sim.frame(0, &sim.initial_state);
    let region = PatientRegion::for_suite(&sim.suite, &sim.initial_state, true)
        .context("the table has no patient surface")?;
    let one = autocbct::sensors::FrameSet {
        views: fs.views[..1].to_vec(),
        ..fs.clone()
    };
    let mut out = Vec::new();
    for (name, branches, frames, what) in [
        (
            names[0],
            Branches::Rgb,
            &one,
            "MoveNet on the upright crop + the zoomed second stage, 1 view",
        ),
        (
            names[1],
            Branches::Depth,
            &one,
            "the height-map network on the patient crop + its zoom + the part crops, 1 view",
        ),
        (
            names[2],
            Branches::Fused,
            &fs,
            "colour (+ zoom) + depth (+ zoom, part crops) + fusion + visibility, 3 views in parallel",
        ),
    ] {
        let paired = name == names[2] && wanted(names[3]);
        if !wanted(name) && !paired {
            continue;
        }
        let mut det = MultiViewDetector::load_default(&backend, 3)?;
        det.options.branches = branches;
        if paired {
            // The same with one session per depth network and view, in turn with it.
            let mut single = MultiViewDetector::load_default_single_sessions(&backend, 3)?;
            single.options.branches = branches;
            let target = Some(Duration::from_millis(100));
            let contenders = [
                Contender { name, what, target },
                Contender {
                    name: names[3],
                    what: "the same with one session per depth network and view (not two), timed in turn with it",
                    target: None,
                },
            ];
            for r in bench::measure_interleaved(
                contenders,
                Duration::from_secs(8),
                30,
                || {
                    let _ = det.detect(frames, &sim.cameras, &region);
                },
                || {
                    let _ = single.detect(frames, &sim.cameras, &region);
                },
            ) {
                println!("{}", r.row());
                out.push(r);
            }
            continue;
        }
        let r = bench::measure(
            name,
            what,
            Some(Duration::from_millis(if name == names[2] {
                100
            } else {
                35
            })),
            Duration::from_secs(4),
            30,
            || {
                let _ = det.detect(frames, &sim.cameras, &region);
            },
        );
        println!("{}", r.row());
        out.push(r);
    }
    if wanted(names[4]) {
        // The patient position's check: the colour branch's first stage as set and the other
        // way round (autocbct::track::position), on top of the frameset's own detection.
        let mut det = MultiViewDetector::load_default(&backend, 3)?;
        det.options = autocbct::track::position::check_options(&det);
        let other = PatientRegion {
            head_first: !region.head_first,
            ..region.clone()
        };
        let r = bench::measure(
            names[4],
            "the patient position's check: colour first stage as set and the other way round, 3 views in parallel (on the first frameset and every 20th)",
            Some(Duration::from_millis(40)),
            Duration::from_secs(4),
            30,
            || {
                let _ = det.detect(&fs, &sim.cameras, &region);
                let _ = det.detect(&fs, &sim.cameras, &other);
            },
        );
        println!("{}", r.row());
        out.push(r);
    }
    Ok(out)
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_owned))
        .unwrap_or_else(|| "unknown".into())
}

/// Triangulation, temporal consolidation and the body estimate for one frameset of 15 joints
/// seen by the simulated suite's three cameras, with 2 px noise and 10 % outliers.
pub fn patient_3d() -> anyhow::Result<Option<BenchResult>> {
    use autocbct::body::estimate::BodyEstimator;
    use autocbct::body::fit::KeypointObs;
    use autocbct::body::joints::KeypointSet;
    use autocbct::body::regressor::{BodyRegressor, default_path};
    use autocbct::temporal::{Consolidator, Scored, TemporalOptions};
    use autocbct::track::line_of_sight::{LineOfSightOptions, triangulate_in_sight};
    use autocbct::triangulate::{Observation, Triangulator, TriangulatorOptions};
    use nalgebra::{Point2, Point3};
    let rt = match autocbct::ml::runtime::runtime(&|l| eprintln!("{l}")) {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("patient-3d skipped: {e}");
            return Ok(None);
        }
    };
    let backend = autocbct::ml::ort_backend::OrtBackend::new(rt, 1);
    let s = autocbct::sim::Scenario::by_name_or_path("lab-head")?;
    let sim = autocbct::sim::SimulatedSuite::new(s, 7).context("building the simulated suite")?;
    let posed = sim.patient_at(0.0, &sim.initial_state);
    let truth: Vec<Point3<f64>> = sim
        .body
        .keypoints
        .keypoints(KeypointSet::Paper15, &posed)
        .iter()
        .map(|p| Point3::new(p.x, p.y, p.z))
        .collect();
    let mut rng = autocbct::util::rng::Rng::new(11);
    let frames: Vec<Vec<Vec<Option<Observation>>>> = (0..50)
        .map(|_| {
            truth
                .iter()
                .map(|p| {
                    sim.cameras
                        .iter()
                        .map(|c| {
                            let (uv, _) = c.project(p)?;
                            let (du, dv) = if rng.chance(0.1) {
                                (rng.range(-120.0, 120.0), rng.range(-120.0, 120.0))
                            } else {
                                (rng.normal() * 2.0, rng.normal() * 2.0)
                            };
                            Some(Observation {
                                uv: Point2::new(uv.x + du, uv.y + dv),
                                confidence: rng.range(0.6, 1.0),
                                visibility: 1.0,
                            })
                        })
                        .collect()
                })
                .collect()
        })
        .collect();
    let mut tri = Triangulator::new(sim.cameras.clone(), TriangulatorOptions::default());
    let tracker_slack_m = autocbct::track::TrackerOptions::default().joint_bounds_slack_m;
    if let Some(region) = autocbct::detect::PatientRegion::for_suite(
        &sim.suite,
        &sim.initial_state,
        sim.patient.sample.head_first,
    ) {
        tri.set_bounds(tracker_slack_m.map(|s| region.joint_bounds(s)));
    }
    // The line-of-sight check reads a rendered frameset's depth, as the tracker does.
    let (fs, _) = sim.frame(0, &sim.initial_state);
    let depths: Vec<_> = fs.views.iter().map(|v| Some(&*v.depth)).collect();
    let line_of_sight = LineOfSightOptions::default();
    let mut temporal = Consolidator::new(15, TemporalOptions::default());
    let regressor = BodyRegressor::load(&backend, &default_path())?;
    let mut est = BodyEstimator::new(sim.body.clone(), regressor);
    let focal = sim.cameras[0].intrinsics.fx;
    let mut i = 0;
    let r = bench::measure(
        "patient-3d",
        "triangulate 15 joints x 3 views with the line-of-sight check, consolidate, regress + refine + targets (one core)",
        Some(Duration::from_millis(5)),
        Duration::from_secs(4),
        30,
        || {
            let frame = &frames[i % frames.len()];
            i += 1;
            let scored: Vec<Option<Scored>> = frame
                .iter()
                .map(|obs| {
                    triangulate_in_sight(&mut tri, obs, &depths, Some(&line_of_sight))
                        .point
                        .map(|t| Scored {
                            point: t.point,
                            scores: t.scores(),
                        })
                })
                .collect();
            let kept = temporal.push(&scored);
            let mut obs = [None; 15];
            for (o, z) in obs.iter_mut().zip(&kept) {
                *o = z.map(|z| {
                    KeypointObs::from_scores(
                        glam::DVec3::new(z.point.x, z.point.y, z.point.z),
                        z.scores,
                        2.5,
                        focal,
                    )
                });
            }
            let _ = est.estimate(&obs);
        },
    );
    Ok(Some(r))
}

/// The room cloud of three views (the collision checks' dense one), through pinhole cameras
/// and, timed in turn with it, the same pixels read through a wide-angle lens model.
fn cloud(wanted: &dyn Fn(&str) -> bool) -> anyhow::Result<Vec<BenchResult>> {
    use autocbct::cloud::fuse::{FuseOptions, fuse};
    let names = ["cloud-3views", "cloud-3views-lens"];
    if !names.iter().any(|n| wanted(n)) {
        return Ok(Vec::new());
    }
    let s = autocbct::sim::Scenario::by_name_or_path("cluttered")?;
    let seed = s.seed;
    let sim =
        autocbct::sim::SimulatedSuite::new(s, seed).context("building the simulated suite")?;
    let (fs, _) = sim.frame(0, &sim.initial_state);
    let mut lens = sim.cameras.clone();
    for c in &mut lens {
        c.intrinsics.distortion = [-0.25, 0.08, 0.001, -0.001, 0.0];
    }
    let options = FuseOptions::for_collision_checks();
    let pinhole: Vec<_> = fs.views.iter().zip(&sim.cameras).collect();
    let distorted: Vec<_> = fs.views.iter().zip(&lens).collect();
    let results = bench::measure_interleaved(
        [
            Contender {
                name: names[0],
                what: "back-project, filter and voxelize 3 depth images 640x480 (5 mm)",
                target: None,
            },
            Contender {
                name: names[1],
                what: "the same through a lens with distortion (k1 -0.25)",
                target: None,
            },
        ],
        Duration::from_secs(6),
        10,
        || {
            let _ = fuse(&pinhole, &options);
        },
        || {
            let _ = fuse(&distorted, &options);
        },
    );
    for r in &results {
        println!("{}", r.row());
    }
    Ok(results.into())
}

/// The virtual test run (crop, subtract, voxelize, a 200° sweep, regions) on the cluttered
/// scenario's fused cloud, at the paper's granularity and at 10 mm, and the naive parry-only run
/// at both, in the same process.
pub fn vtr(wanted: &dyn Fn(&str) -> bool) -> anyhow::Result<Vec<BenchResult>> {
    use autocbct::carm::plan::apply_protocol_start;
    use autocbct::cloud::fuse::{FuseOptions, fuse};
    use autocbct::vtr::{VtrConfig, protocol_trajectory};
    let names = [
        "vtr-30x20x20",
        "vtr-10mm",
        "vtr-naive-parry-30x20x20",
        "vtr-naive-parry-10mm",
    ];
    if !names.iter().any(|n| wanted(n)) {
        return Ok(Vec::new());
    }
    let mut s = autocbct::sim::Scenario::by_name_or_path("cluttered")?;
    s.staff.clear();
    let seed = s.seed;
    let sim =
        autocbct::sim::SimulatedSuite::new(s, seed).context("building the simulated suite")?;
    let mut start = sim.initial_state.clone();
    apply_protocol_start(&sim.suite, &mut start, &sim.protocol)?;
    let (fs, _) = sim.frame(0, &start);
    let pairs: Vec<_> = fs.views.iter().zip(&sim.cameras).collect();
    let cloud = fuse(
        &pairs,
        &FuseOptions {
            voxel_m: 0.004,
            ..FuseOptions::default()
        },
    );
    let traj = protocol_trajectory(&sim.suite, &start, &sim.protocol);
    let mut out = Vec::new();
    for (name, voxel) in [
        ("30x20x20", [0.03, 0.02, 0.02]),
        ("10mm", [0.01, 0.01, 0.01]),
    ] {
        let cfg = VtrConfig {
            voxel_m: voxel,
            ..VtrConfig::default()
        };
        let fast = format!("vtr-{name}");
        if wanted(&fast) {
            let r = bench::measure(
                &fast,
                &format!(
                    "{} points, {} protocol, {} cores",
                    cloud.len(),
                    sim.protocol.name,
                    rayon::current_num_threads()
                ),
                (name == "10mm").then(|| Duration::from_millis(50)),
                Duration::from_secs(4),
                10,
                || {
                    let _ = autocbct::vtr::run(&cloud, &sim.suite, &traj, &cfg);
                },
            );
            println!("{}", r.row());
            if let Ok(one) = autocbct::vtr::run(&cloud, &sim.suite, &traj, &cfg) {
                let t = &one.timings;
                println!(
                    "    stages of one run: crop and subtract {:.1} ms, voxelize {:.1} ms, sweep {:.1} ms ({} steps), regions {:.1} ms",
                    t.crop_subtract_ms,
                    t.voxelize_ms,
                    t.sweep_ms,
                    one.steps.len(),
                    t.regions_ms
                );
            }
            out.push(r);
        }
        let naive = format!("vtr-naive-parry-{name}");
        if wanted(&naive) {
            let r = bench::measure(
                &naive,
                "the same, every point and voxel against parry (one core)",
                None,
                Duration::from_secs(10),
                3,
                || {
                    let _ = autocbct::vtr::baseline::naive(&cloud, &sim.suite, &traj, &cfg);
                },
            );
            let ratio = out
                .iter()
                .find(|f| f.name == fast)
                .map(|f| r.median.as_secs_f64() / f.median.as_secs_f64());
            println!(
                "{}{}",
                r.row(),
                ratio.map_or(String::new(), |x| format!("   ({x:.0}x the fast run)"))
            );
            out.push(r);
        }
    }
    Ok(out)
}
