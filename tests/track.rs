//! The whole patient pipeline (2D keypoints → triangulation → temporal → body → targets) on
//! rendered framesets, against the simulated suite's truth.

use std::sync::Arc;

use autocbct::body::Body;
use autocbct::body::estimate::BodyEstimator;
use autocbct::body::joints::PAPER15_SHORT;
use autocbct::body::regressor::{BodyRegressor, default_path};
use autocbct::detect::{MultiViewDetector, PatientRegion};
use autocbct::ml::ort_backend::OrtBackend;
use autocbct::sim::{Scenario, SimulatedSuite};
use autocbct::track::{Tracker, TrackerOptions};

mod common;

use common::ort_backend as backend;

struct Errors {
    joints_cm: Vec<f64>,
    targets_xy_cm: std::collections::BTreeMap<String, f64>,
}

fn run(scenario: &str, frames: u64, backend: &OrtBackend) -> Errors {
    run_on(
        Scenario::by_name_or_path(scenario).unwrap(),
        frames,
        backend,
    )
}

/// The shipped tracker on a simulated suite's cameras.
fn tracker_for(sim: &SimulatedSuite, backend: &OrtBackend) -> Tracker {
    let det = MultiViewDetector::load_default(backend, sim.cameras.len()).unwrap();
    assert!(det.has_depth(), "the shipped depth branch and fusion load");
    let body = Arc::new(Body::load_default().unwrap());
    let est = BodyEstimator::new(body, BodyRegressor::load(backend, &default_path()).unwrap());
    Tracker::new(det, sim.cameras.clone(), est, TrackerOptions::default())
}

/// The mean 3D error of a frameset's consolidated joints against the truth, cm.
fn mean_joint_error_cm(f: &autocbct::track::TrackFrame, truth: &[[f64; 3]]) -> f64 {
    let e: Vec<f64> = f
        .joints
        .iter()
        .zip(truth)
        .filter_map(|(j, t)| {
            let p = j.as_ref()?.point;
            Some(((p.x - t[0]).powi(2) + (p.y - t[1]).powi(2) + (p.z - t[2]).powi(2)).sqrt())
        })
        .collect();
    100.0 * e.iter().sum::<f64>() / e.len().max(1) as f64
}

fn run_on(scenario: Scenario, frames: u64, backend: &OrtBackend) -> Errors {
    let sim = SimulatedSuite::new(scenario, 1).unwrap();
    let mut tracker = tracker_for(&sim, backend);
    let state = sim.initial_state.clone();
    let region =
        PatientRegion::for_suite(&sim.suite, &state, sim.patient.sample.head_first).unwrap();
    let mut joint_err = vec![(0.0, 0usize); 15];
    let mut target_err = std::collections::BTreeMap::<String, (f64, usize)>::new();
    for k in 0..frames {
        let (fs, truth) = sim.frame(k, &state);
        let f = tracker.step(&fs, &region).unwrap();
        // Score after the temporal window has something in it.
        if k < 5 {
            continue;
        }
        for (i, j) in f.joints.iter().enumerate() {
            if let Some(s) = j {
                let t = truth.paper15[i];
                let e = ((s.point.x - t[0]).powi(2)
                    + (s.point.y - t[1]).powi(2)
                    + (s.point.z - t[2]).powi(2))
                .sqrt();
                joint_err[i].0 += e;
                joint_err[i].1 += 1;
            }
        }
        let b = f.body.as_ref().expect("a body every frame");
        for t in &b.targets {
            let key = t.location.id.key().to_owned();
            if let Some(tr) = truth.rois.get(&key) {
                let p = t.location.position;
                let e = (p.x - tr[0]).hypot(p.y - tr[1]);
                let s = target_err.entry(key).or_default();
                s.0 += e;
                s.1 += 1;
            }
        }
    }
    Errors {
        joints_cm: joint_err
            .iter()
            .map(|(s, n)| {
                if *n == 0 {
                    f64::NAN
                } else {
                    100.0 * s / *n as f64
                }
            })
            .collect(),
        targets_xy_cm: target_err
            .into_iter()
            .map(|(k, (s, n))| (k, 100.0 * s / n as f64))
            .collect(),
    }
}

#[test]
fn the_pipeline_places_the_patient_and_the_targets() {
    let Some(backend) = backend() else { return };
    for scenario in ["lab-head", "lab-radial", "cluttered"] {
        let e = run(scenario, 25, &backend);
        let line: Vec<String> = PAPER15_SHORT
            .iter()
            .zip(&e.joints_cm)
            .map(|(n, v)| format!("{n} {v:.1}"))
            .collect();
        eprintln!("{scenario}: 3D joint error, cm: {}", line.join(", "));
        let mean = e.joints_cm.iter().sum::<f64>() / 15.0;
        eprintln!("{scenario}: mean {mean:.2} cm (the paper: 2.30 cm)");
        eprintln!("{scenario}: target error in X-Y, cm: {:?}", e.targets_xy_cm);
        assert!(
            e.joints_cm.iter().all(|v| v.is_finite()),
            "every joint tracked"
        );
        assert!(mean < 4.0, "{scenario}: mean joint error {mean:.2} cm");
        let head = e.targets_xy_cm["head_top"];
        let radial = e.targets_xy_cm["radial_artery_right"];
        assert!(head < 3.0, "{scenario}: head top {head:.2} cm");
        assert!(
            radial < 3.0,
            "{scenario}: right radial artery {radial:.2} cm"
        );
    }
}

/// Cameras with a wide-angle lens (barrel distortion, 40 px at the image corners), rendered
/// through it: the detector cuts its crops from the undistorted image (the networks were trained
/// on pinhole ones), the triangulation undistorts the points, and the height crops and the room
/// cloud back-project through the lens. The patient comes out almost as well placed as through
/// pinholes (measured: mean joint error 0.79 against 0.61 cm; head top 0.19 against 0.20, right
/// radial artery 0.35 against 0.23 cm; with crops of the raw distorted image it was 0.85 cm,
/// the chest target 1.17 cm off against 0.25 now).
#[test]
fn a_wide_angle_lens_places_the_patient_as_well_as_a_pinhole() {
    let Some(backend) = backend() else { return };
    let pinhole = Scenario::by_name_or_path("lab-radial").unwrap();
    let mut lens = pinhole.clone();
    for c in &mut lens.camera {
        c.distortion = [-0.25, 0.08, 0.001, -0.001, 0.0];
    }
    let mean = |e: &Errors| e.joints_cm.iter().sum::<f64>() / 15.0;
    let (p, l) = (run_on(pinhole, 15, &backend), run_on(lens, 15, &backend));
    for (what, e) in [("pinhole", &p), ("lens", &l)] {
        eprintln!(
            "lab-radial through a {what}: mean joint error {:.2} cm, targets in X-Y, cm: {:?}",
            mean(e),
            e.targets_xy_cm
        );
    }
    assert!(
        l.joints_cm.iter().all(|v| v.is_finite()),
        "every joint tracked"
    );
    assert!(
        mean(&l) < mean(&p) + 0.5,
        "{:.2} against {:.2} cm",
        mean(&l),
        mean(&p)
    );
    for key in ["head_top", "radial_artery_right"] {
        let (a, b) = (l.targets_xy_cm[key], p.targets_xy_cm[key]);
        assert!(a < b + 0.5 && a < 3.0, "{key}: {a:.2} against {b:.2} cm");
    }
}

/// A camera whose calibration is off by a tilt of 5° (knocked after calibration) disagrees
/// with the other two: the triangulation leaves it out of most of its joints (measured: 54 of
/// 58), and the others almost never, which is what the console's tiles report per camera. (At
/// 2.5° it was left out of 8 of 60: the three-view point absorbs a small error.)
#[test]
fn a_knocked_camera_is_the_one_left_out() {
    let Some(backend) = backend() else { return };
    let sim = SimulatedSuite::new(Scenario::by_name_or_path("lab-head").unwrap(), 1).unwrap();
    let det = MultiViewDetector::load_default(&backend, sim.cameras.len()).unwrap();
    let body = Arc::new(Body::load_default().unwrap());
    let est = BodyEstimator::new(
        body,
        BodyRegressor::load(&backend, &default_path()).unwrap(),
    );
    let mut cameras = sim.cameras.clone();
    // Tilted by 5° about its own x axis.
    let tilt =
        nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), 5f64.to_radians());
    cameras[2].room_from_cam.rotation *= tilt;
    let mut tracker = Tracker::new(det, cameras, est, TrackerOptions::default());
    let state = sim.initial_state.clone();
    let region =
        PatientRegion::for_suite(&sim.suite, &state, sim.patient.sample.head_first).unwrap();
    let mut totals = vec![(0u32, 0u32); 3];
    for k in 0..4 {
        let (fs, _) = sim.frame(k, &state);
        let f = tracker.step(&fs, &region).unwrap();
        assert_eq!(f.camera_use.len(), 3);
        for (t, u) in totals.iter_mut().zip(&f.camera_use) {
            t.0 += u.offered;
            t.1 += u.left_out;
        }
    }
    let share: Vec<f64> = totals
        .iter()
        .map(|(o, l)| f64::from(*l) / f64::from((*o).max(1)))
        .collect();
    println!("left out per camera over 4 framesets: {totals:?} -> {share:.2?}");
    assert!(totals.iter().all(|(o, _)| *o >= 30), "{totals:?}");
    assert!(share[2] > 0.5, "the knocked camera: {share:?}");
    assert!(share[0] < 0.2 && share[1] < 0.2, "the others: {share:?}");
}

/// The planner moves the table to bring a target into reach, and the patient moves with it.
/// The tracker consolidates on the table top, so the patient model follows the table at once.
/// Consolidated in the room, every joint would have seemed to jump 14 cm. The jump was held off
/// as noise until the drift test confirmed it. Measured before the change, on the first frameset
/// after the move: the joints 13.2 cm from the patient, the radial artery 8.8 cm (and 0.5–0.7 cm
/// and 0.2–0.5 cm on either side of the move with it).
#[test]
fn the_patient_model_follows_the_table_when_it_moves() {
    let Some(backend) = backend() else { return };
    let sim = SimulatedSuite::new(Scenario::by_name_or_path("lab-radial").unwrap(), 1).unwrap();
    let mut tracker = tracker_for(&sim, &backend);
    let mut state = sim.initial_state.clone();
    let head_first = sim.patient.sample.head_first;
    for k in 0..14 {
        if k == 8 {
            // 10 cm along the table and 10 cm across it: 14 cm in all.
            for (joint, by) in [("table_longitudinal", 0.10), ("table_lateral", 0.10)] {
                let v = sim.suite.get(&state, joint).unwrap();
                sim.suite.set(&mut state, joint, v + by);
            }
        }
        let region = PatientRegion::for_suite(&sim.suite, &state, head_first).unwrap();
        let (fs, truth) = sim.frame(k, &state);
        let f = tracker.step(&fs, &region).unwrap();
        let joints_cm = mean_joint_error_cm(&f, &truth.paper15);
        let radial_cm = f.body.as_ref().ok().and_then(|b| {
            let t = b
                .targets
                .iter()
                .find(|t| t.location.id.key() == "radial_artery_right")?;
            let tr = truth.rois.get("radial_artery_right")?;
            let p = t.location.position;
            Some(100.0 * (p.x - tr[0]).hypot(p.y - tr[1]))
        });
        eprintln!(
            "frameset {k}: mean joint error {joints_cm:.2} cm, right radial artery {radial_cm:?} cm"
        );
        if k >= 5 {
            assert!(
                joints_cm < 4.0,
                "frameset {k}: the joints are {joints_cm:.2} cm off"
            );
            let r = radial_cm.expect("the radial artery located");
            assert!(r < 3.0, "frameset {k}: the radial artery is {r:.2} cm off");
        }
    }
}

/// A real motion on rendered framesets: the patient slides 20 cm along the table in 1 s (up to
/// 3 cm per frameset). The consolidated joints follow it as it happens (measured: at most 2.1 cm
/// behind during the slide), and are back to their still-patient error (under 1.2 cm) within one
/// window (w = 25 framesets) of its end (measured: 3 framesets after).
#[test]
fn the_consolidated_joints_follow_a_patient_who_slides_20_cm() {
    let Some(backend) = backend() else { return };
    let mut scenario = Scenario::by_name_or_path("lab-radial").unwrap();
    // From frame 10 (1.0 s at 10 framesets/s) to frame 20.
    scenario.patient.shift = Some(autocbct::sim::scenario::PatientShift {
        at_s: 1.0,
        over_s: 1.0,
        by_m: [0.0, 0.20],
    });
    let sim = SimulatedSuite::new(scenario, 1).unwrap();
    let mut tracker = tracker_for(&sim, &backend);
    let state = sim.initial_state.clone();
    let region =
        PatientRegion::for_suite(&sim.suite, &state, sim.patient.sample.head_first).unwrap();
    let mut caught_up = None;
    for k in 0..46u64 {
        let (fs, truth) = sim.frame(k, &state);
        let f = tracker.step(&fs, &region).unwrap();
        let mean_cm = mean_joint_error_cm(&f, &truth.paper15);
        eprintln!("frameset {k}: mean joint error {mean_cm:.2} cm");
        match k {
            5..10 => assert!(mean_cm < 1.2, "frameset {k}, still: {mean_cm:.2} cm"),
            10..20 => assert!(mean_cm < 4.0, "frameset {k}, sliding: {mean_cm:.2} cm"),
            _ if k >= 20 && caught_up.is_none() && mean_cm < 1.2 => caught_up = Some(k),
            _ if caught_up.is_some() => {
                assert!(mean_cm < 1.5, "frameset {k}, settled: {mean_cm:.2} cm");
            }
            _ => {}
        }
    }
    let k = caught_up.expect("the joints caught up with the patient");
    eprintln!(
        "caught up at frameset {k}, {} after the motion ended",
        k - 20
    );
    assert!(k <= 20 + 25, "caught up at frameset {k}");
}

/// A patient set the wrong way round is tracked upside down (the head top at the feet, with no
/// sign of trouble in the triangulation), and the position check finds it: frameset by
/// frameset, the colour branch's first stage is surer the other way round than as set. Set the right way,
/// the check agrees, on head-first and feet-first patients, with and without drapes.
#[test]
fn the_position_check_finds_a_patient_set_the_wrong_way_round() {
    use autocbct::track::position::{
        MARGIN, PositionCheck, Verdict, check_options, mean_confidences,
    };
    let Some(backend) = backend() else { return };
    for (name, head_first) in [
        ("lab-head", true),
        ("lab-head", false),
        ("draped", true),
        ("draped", false),
        ("lab-radial", false),
        ("cluttered", true),
        ("femoral-feet-first", false),
    ] {
        let mut scenario = Scenario::by_name_or_path(name).unwrap();
        scenario.patient.head_first = head_first;
        let sim = SimulatedSuite::new(scenario, 1).unwrap();
        assert_eq!(sim.patient.sample.head_first, head_first);
        let state = sim.initial_state.clone();
        for set in [head_first, !head_first] {
            let mut tracker = tracker_for(&sim, &backend);
            let region = PatientRegion::for_suite(&sim.suite, &state, set).unwrap();
            let mut check = PositionCheck::new(set);
            let mut margins = Vec::new();
            let mut head_top_m = None;
            for k in 0..6 {
                let (fs, truth) = sim.frame(k * 5, &state);
                let f = tracker.step(&fs, &region).unwrap();
                let other = PatientRegion {
                    head_first: !set,
                    ..region.clone()
                };
                let options = check_options(tracker.detector_mut());
                let as_set = tracker.detect_only(&fs, &region, options).unwrap();
                let flipped = tracker.detect_only(&fs, &other, options).unwrap();
                let [a, b] = mean_confidences(&as_set, &flipped).expect("the table in view");
                margins.push(a - b);
                if k == 0 {
                    assert!(check.run(&mut tracker, &fs, &region).unwrap());
                }
                let head = truth.paper15[13];
                head_top_m = f.joints[13].map(|j| {
                    ((j.point.x - head[0]).powi(2) + (j.point.y - head[1]).powi(2)).sqrt()
                });
            }
            let right = set == head_first;
            eprintln!(
                "{name}, lying {}, set {}: margins (as set - the other way) {:?}; head top {:.1} cm from the truth in X-Y",
                autocbct::track::position::position_name(head_first),
                autocbct::track::position::position_name(set),
                margins
                    .iter()
                    .map(|m| format!("{m:.3}"))
                    .collect::<Vec<_>>(),
                100.0 * head_top_m.unwrap_or(f64::NAN)
            );
            if right {
                assert!(margins.iter().all(|m| *m >= MARGIN), "{margins:?}");
                assert_eq!(check.verdict(), Verdict::Agrees);
                assert_eq!(check.hold(), None);
                let m = head_top_m.expect("the head top tracked");
                assert!(m < 0.1, "head top {m:.2} m off");
            } else {
                assert!(margins.iter().all(|m| *m <= -MARGIN), "{margins:?}");
                assert_eq!(check.verdict(), Verdict::Contradicted);
                assert!(check.hold().is_some());
                // What the check is for: the head tracked at the other end of the body (or not
                // at all).
                assert!(
                    head_top_m.is_none_or(|m| m > 1.0),
                    "head top {head_top_m:?} m off"
                );
            }
        }
    }
}
