//! Calibration on the simulated markers: the detector finds them where the truth says, and PnP
//! recovers every camera's pose.

use autocbct::calib::detect::detect;
use autocbct::calib::files;
use autocbct::calib::rig::{calibrate_camera, detections_from_truth, marker_corners_room, moved};
use autocbct::sim::{Scenario, SimulatedSuite};

fn sim(realistic: bool) -> SimulatedSuite {
    let mut s = Scenario::by_name_or_path("lab-head").unwrap();
    s.sensor.realistic = realistic;
    SimulatedSuite::new(s, 21).unwrap()
}

fn corners(sim: &SimulatedSuite) -> std::collections::BTreeMap<u32, [nalgebra::Point3<f64>; 4]> {
    let pose = sim.suite.pose(&sim.initial_state);
    marker_corners_room(&sim.markers, &sim.suite.patient_surface(&pose).unwrap())
}

#[test]
fn noise_free_detections_give_the_poses_within_5mm_and_0_2_degrees() {
    let sim = sim(false);
    let (_, gt) = sim.frame(0, &sim.initial_state);
    let map = corners(&sim);
    for (cam, vt) in sim.cameras.iter().zip(&gt.views) {
        let det = detections_from_truth(&vt.markers);
        let fit = calibrate_camera(&cam.name, &cam.intrinsics, &[det], &map).unwrap();
        let (dt, dr) = moved(&cam.room_from_cam, &fit.camera.room_from_cam);
        println!(
            "{}: {} markers, {:.3} mm, {:.4}°, rms {:.3} px",
            cam.name,
            fit.markers,
            dt * 1e3,
            dr,
            fit.rms_px
        );
        assert!(dt < 0.005 && dr < 0.2, "{}: {dt:.4} m, {dr:.3}°", cam.name);
    }
}

#[test]
fn the_detector_finds_the_markers_where_the_truth_says() {
    let sim = sim(true);
    let (fs, gt) = sim.frame(0, &sim.initial_state);
    let mut matched = 0;
    for (view, vt) in fs.views.iter().zip(&gt.views) {
        let dets = detect(&view.rgb);
        for d in &dets {
            let t = vt
                .markers
                .iter()
                .find(|m| m.id == d.id)
                .expect("no false ids");
            for k in 0..4 {
                let e = ((d.corners[k].x - t.corners[k][0]).powi(2)
                    + (d.corners[k].y - t.corners[k][1]).powi(2))
                .sqrt();
                assert!(
                    e < 2.0,
                    "{} marker {} corner {k}: {e:.2} px off",
                    view.camera,
                    d.id
                );
            }
            matched += 1;
        }
    }
    assert!(matched >= 10, "{matched} markers detected");
}

#[test]
fn detections_in_noisy_renders_give_the_poses_within_15mm_and_0_5_degrees() {
    let sim = sim(true);
    let map = corners(&sim);
    let frames: Vec<_> = (0..3).map(|i| sim.frame(i, &sim.initial_state).0).collect();
    for (ci, cam) in sim.cameras.iter().enumerate() {
        let dets: Vec<_> = frames.iter().map(|f| detect(&f.views[ci].rgb)).collect();
        let fit = calibrate_camera(&cam.name, &cam.intrinsics, &dets, &map).unwrap();
        let (dt, dr) = moved(&cam.room_from_cam, &fit.camera.room_from_cam);
        let u = fit.uncertainty.expect("the markers pin the pose down");
        // Where the fitted pose puts what the true camera sees at the isocenter.
        let iso_cam = cam.room_from_cam.inverse() * nalgebra::Point3::origin();
        let iso_m = (fit.camera.room_from_cam * iso_cam).coords.norm();
        println!(
            "{}: {} markers, {:.2} mm, {:.3}°, rms {:.2} px, ±{:.1} mm, ±{:.3}°; at the \
             isocenter {:.2} mm, ±{:.1} mm",
            cam.name,
            fit.markers,
            dt * 1e3,
            dr,
            fit.rms_px,
            u.position_m * 1e3,
            u.angle_rad.to_degrees(),
            iso_m * 1e3,
            u.at_isocenter_m * 1e3
        );
        assert!(dt < 0.015 && dr < 0.5, "{}: {dt:.4} m, {dr:.3}°", cam.name);
        // The stated uncertainties cover the errors, and pass the trust threshold.
        assert!(dt < 3.0 * u.position_m, "{}: {dt:.4} m", cam.name);
        assert!(iso_m < 3.0 * u.at_isocenter_m, "{}: {iso_m:.4} m", cam.name);
        assert!(u.at_isocenter_m < autocbct::calib::rig::MAX_ISOCENTER_SIGMA_M);
    }
}

#[test]
fn cameras_toml_and_anipose_round_trip() {
    let sim = sim(false);
    let dir = tempfile::tempdir().unwrap();
    let ours: Vec<files::CalibratedCamera> = sim
        .cameras
        .iter()
        .map(|c| files::CalibratedCamera {
            camera: c.clone(),
            rms_px: Some(0.3),
        })
        .collect();
    files::write_cameras(&dir.path().join("cameras.toml"), &ours).unwrap();
    let back = files::read_cameras(&dir.path().join("cameras.toml")).unwrap();
    files::write_anipose(&dir.path().join("calibration.toml"), &sim.cameras, 0.3).unwrap();
    let ani = files::read_anipose(&dir.path().join("calibration.toml")).unwrap();
    for ((a, b), c) in sim.cameras.iter().zip(&back).zip(&ani) {
        for other in [&b.camera, c] {
            assert_eq!(other.name, a.name);
            assert_eq!(other.intrinsics, a.intrinsics);
            let (dt, dr) = moved(&a.room_from_cam, &other.room_from_cam);
            assert!(dt < 1e-9 && dr < 1e-6);
        }
    }
    std::fs::write(dir.path().join("bad.toml"), "[[camera]]\nname = 3\n").unwrap();
    let err = files::read_cameras(&dir.path().join("bad.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("bad.toml"), "{err}");
    // Values that are not a camera's are named with the camera, in either format.
    let text = std::fs::read_to_string(dir.path().join("calibration.toml")).unwrap();
    let first = &sim.cameras[0];
    for (from, to, says) in [
        (
            format!("{:?}", first.intrinsics.fx),
            "0.0".to_owned(),
            "focal lengths",
        ),
        (
            format!("{:?}", first.intrinsics.cx),
            "nan".to_owned(),
            "principal point",
        ),
        (
            format!(
                "size = [ {}, {},]",
                first.intrinsics.width, first.intrinsics.height
            ),
            "size = [ -640, 480,]".to_owned(),
            "is not an image's",
        ),
        (
            format!("name = \"{}\"", sim.cameras[1].name),
            format!("name = \"{}\"", first.name),
            "used by another camera",
        ),
    ] {
        assert!(text.contains(&from), "{from} not in {text}");
        let bad = dir.path().join("bad-calibration.toml");
        std::fs::write(&bad, text.replacen(&from, &to, 1)).unwrap();
        let err = files::read_anipose(&bad).unwrap_err().to_string();
        assert!(
            err.contains("bad-calibration.toml") && err.contains(says),
            "{says}: {err}"
        );
    }
    let bad = dir.path().join("fisheye.toml");
    std::fs::write(&bad, text.replacen("]\n", "]\nfisheye = true\n", 1)).unwrap();
    let err = files::read_anipose(&bad).unwrap_err().to_string();
    assert!(err.contains("fisheye"), "{err}");
}

#[test]
fn the_shipped_marker_file_is_the_simulators_marker_set() {
    let path = autocbct::doctor::assets_dir().join("markers/default.toml");
    let shipped = autocbct::calib::rig::read_markers(&path).unwrap();
    assert_eq!(
        shipped,
        autocbct::sim::markers::default_markers(),
        "regenerate with `cargo run --example write_markers`"
    );
}

#[test]
fn the_live_check_flags_a_knocked_camera_and_only_that_one() {
    use autocbct::calib::watch::{Verdict, WatchOptions, check_camera};
    let mut sim = sim(true);
    let calibration = sim.cameras.clone();
    let corners = corners(&sim);
    let opt = WatchOptions::default();
    let check = |sim: &SimulatedSuite| {
        let (fs, _) = sim.frame(0, &sim.initial_state);
        fs.views
            .iter()
            .zip(&calibration)
            .map(|(v, c)| check_camera(c, &v.rgb, &corners, &opt))
            .collect::<Vec<_>>()
    };
    for c in check(&sim) {
        assert_eq!(c.verdict, Verdict::Holds, "{c:?}");
        assert!(c.median_px < 2.0 && c.markers >= 2, "{c:?}");
    }
    sim.nudge_camera(1, 1.5);
    let after = check(&sim);
    assert_eq!(after[1].verdict, Verdict::Moved, "{:?}", after[1]);
    assert!(
        after[1].message().contains("has moved"),
        "{}",
        after[1].message()
    );
    for i in [0, 2] {
        assert_eq!(after[i].verdict, Verdict::Holds, "{:?}", after[i]);
    }
}

/// Fewer markers pin a camera down less, and the fit says so: from the two markers of each view
/// that span the least of the image, the stated uncertainty of where it sees the isocenter
/// grows past what is trusted, and it still covers the error.
#[test]
fn fewer_markers_state_a_larger_uncertainty_that_covers_the_error() {
    let sim = sim(true);
    let map = corners(&sim);
    let frames: Vec<_> = (0..3).map(|i| sim.frame(i, &sim.initial_state).0).collect();
    for (ci, cam) in sim.cameras.iter().enumerate() {
        let dets: Vec<Vec<_>> = frames.iter().map(|f| detect(&f.views[ci].rgb)).collect();
        let all = calibrate_camera(&cam.name, &cam.intrinsics, &dets, &map).unwrap();
        // The two markers nearest each other in the image.
        let centre = |d: &autocbct::calib::detect::Detection| {
            d.corners
                .iter()
                .fold(nalgebra::Vector2::zeros(), |s, c| s + c.coords)
                / 4.0
        };
        let first = &dets[0];
        let mut pair = (0, 1, f64::INFINITY);
        for a in 0..first.len() {
            for b in a + 1..first.len() {
                let d = (centre(&first[a]) - centre(&first[b])).norm();
                if d < pair.2 {
                    pair = (a, b, d);
                }
            }
        }
        let ids = [first[pair.0].id, first[pair.1].id];
        let two: Vec<Vec<_>> = dets
            .iter()
            .map(|f| f.iter().filter(|d| ids.contains(&d.id)).cloned().collect())
            .collect();
        let fit = calibrate_camera(&cam.name, &cam.intrinsics, &two, &map).unwrap();
        let iso_cam = cam.room_from_cam.inverse() * nalgebra::Point3::origin();
        let dt = (fit.camera.room_from_cam * iso_cam).coords.norm();
        let (s_all, s_two) = (
            all.uncertainty.unwrap().at_isocenter_m,
            fit.uncertainty.map_or(f64::INFINITY, |u| u.at_isocenter_m),
        );
        println!(
            "{}: markers {ids:?}, {:.0} px apart: the isocenter {:.1} mm off, ±{:.1} mm (all {} \
             markers: ±{:.1} mm)",
            cam.name,
            pair.2,
            dt * 1e3,
            s_two * 1e3,
            all.markers,
            s_all * 1e3
        );
        assert_eq!(fit.markers, 2);
        assert!(s_two > 1.5 * s_all, "{}", cam.name);
        assert!(
            s_two > autocbct::calib::rig::MAX_ISOCENTER_SIGMA_M,
            "{}",
            cam.name
        );
        assert!(dt < 3.0 * s_two, "{}: {dt:.4} m", cam.name);
    }
}

/// While the C-arm spins and the table travels, the console checks the cameras on every
/// frameset (the move watch relies on them): the C-arm then hides markers from the cameras, and
/// the check must never take that for a camera that moved, which would stop the motion for
/// nothing. A camera knocked on the way is caught on the next frameset, and only that one.
#[test]
fn checked_on_every_frameset_of_a_motion_the_cameras_hold_until_one_is_knocked() {
    use autocbct::app::camera_watch::CameraWatch;
    use autocbct::calib::watch::Verdict;
    use autocbct::carm::protocol::{self, Protocol};
    let scenario = Scenario::by_name_or_path("cluttered").unwrap();
    let seed = scenario.seed;
    let mut sim = SimulatedSuite::new(scenario, seed).unwrap();
    let spin = Protocol::by_name(&protocol::builtin_dir(), "head-cbct-200").unwrap();
    let mut states: Vec<_> = autocbct::sim::truth::protocol_states(&sim, &sim.initial_state, &spin)
        .into_iter()
        .step_by(4)
        .map(|(_, s)| s)
        .collect();
    // Then the table carries the patient 30 cm toward the stand and 10 cm down.
    let last = states.last().unwrap().clone();
    let mut moved = last.clone();
    let get = |s: &autocbct::carm::SuiteState, j: &str| {
        let names = sim.suite.joint_names();
        let i = names.iter().position(|n| n == j).unwrap();
        s.joints().nth(i).unwrap()
    };
    sim.suite.set(
        &mut moved,
        "table_longitudinal",
        get(&last, "table_longitudinal") + 0.3,
    );
    sim.suite
        .set(&mut moved, "table_height", get(&last, "table_height") - 0.1);
    states.extend(
        autocbct::sim::truth::path_states(&last, &moved)
            .into_iter()
            .step_by(5)
            .map(|(_, s)| s),
    );
    let cameras = sim.cameras.clone();
    let mut watch = CameraWatch::new(sim.markers.clone());
    let mut verdicts = std::collections::BTreeMap::<String, [usize; 3]>::new();
    let knock_at = states.len() - 3;
    for (i, state) in states.iter().enumerate() {
        if i == knock_at {
            sim.nudge_camera(1, 2.0);
        }
        let (fs, _) = sim.frame(i as u64, state);
        let table_top = sim.suite.patient_surface(&sim.suite.pose(state));
        watch.recheck();
        watch.update(&fs, &cameras, table_top.as_ref());
        for c in watch.checks().iter() {
            let knocked = i >= knock_at && c.camera == "cam1";
            if knocked {
                assert_eq!(c.verdict, Verdict::Moved, "frameset {i}: {c:?}");
            } else {
                assert_ne!(
                    c.verdict,
                    Verdict::Moved,
                    "frameset {i} of {}, {state:?}: {c:?}",
                    states.len()
                );
                let n = verdicts.entry(c.camera.clone()).or_default();
                n[match c.verdict {
                    Verdict::Holds => 0,
                    Verdict::NotChecked => 1,
                    Verdict::Moved => 2,
                }] += 1;
            }
        }
    }
    eprintln!(
        "{} framesets; per camera [holds, not checked]: {verdicts:?}",
        states.len()
    );
    // The check sees enough markers to say "holds" on most framesets of the motion.
    for (camera, [holds, not_checked, _]) in &verdicts {
        assert!(
            holds > not_checked,
            "{camera}: {holds} holds, {not_checked} not checked"
        );
    }
}

/// The console's recalibration of one camera, refused where it cannot vouch for the pose: in a
/// room without markers, and for a camera that sends no view. Each refusal names the camera,
/// says why, and leaves the calibration as it was.
#[test]
fn the_console_refuses_to_recalibrate_without_markers_or_without_a_view() {
    use autocbct::app::source::{Command, Pipeline, SourceSpec};
    let dir = tempfile::tempdir().unwrap();
    let base =
        std::fs::read_to_string(autocbct::doctor::assets_dir().join("scenarios/lab-radial.toml"))
            .unwrap();
    let path = dir.path().join("lab-radial-no-markers.toml");
    std::fs::write(&path, format!("markers = false\n{base}")).unwrap();
    let scenario = path.to_string_lossy().into_owned();
    let seed = Scenario::by_name_or_path(&scenario).unwrap().seed;
    let mut p = Pipeline::open(&SourceSpec::Sim { scenario, seed }).unwrap();
    let before = p.step().cameras;
    for (camera, why) in [
        ("cam1", "no calibration markers are known for this room"),
        ("cam9", "has no view of it"),
    ] {
        p.apply(Command::Recalibrate(camera.into()));
        let mut snap = p.step();
        for _ in 0..autocbct::app::recalibrate::FRAMESETS {
            if snap.recalibrating.is_none() {
                break;
            }
            snap = p.step();
        }
        assert_eq!(
            snap.recalibrating, None,
            "{camera}: the recalibration ended"
        );
        let (_, outcome) = snap.recalibrated.clone().expect("an outcome");
        assert_eq!(outcome.camera, camera);
        let message = outcome.message();
        assert!(
            message.starts_with(&format!("{camera} could not be recalibrated: "))
                && message.contains(why)
                && message.ends_with("it stays left out"),
            "{message}"
        );
        assert_eq!(
            snap.cameras, before,
            "{camera}: the calibration is as it was"
        );
    }
}
