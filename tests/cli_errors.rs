//! The binary's contract at its edges: `doctor` reports ONNX Runtime and runs its self-check, and
//! bad input (a wrong library path, a broken or foreign PLY) ends in a clear error and a non-zero
//! exit, never a panic.

use std::process::Command;

fn autocbct() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_autocbct"));
    c.env("AUTOCBCT_NO_PROVISION", "1");
    c
}

fn ort_expected() -> bool {
    std::env::var_os("AUTOCBCT_REQUIRE_ORT").is_some() || autocbct::ml::runtime::locate().is_ok()
}

#[test]
fn doctor_reports_onnx_runtime_and_runs_the_tiny_model() {
    if !ort_expected() {
        eprintln!(
            "SKIPPED: ONNX Runtime is not installed here (set AUTOCBCT_REQUIRE_ORT to fail instead)"
        );
        return;
    }
    let out = autocbct().arg("doctor").output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "doctor failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("ONNX Runtime 1.31"), "{stdout}");
    let expected = autocbct::ml::selftest::tiny_model_expected();
    assert!(stdout.contains("self-check: passed"), "{stdout}");
    assert!(stdout.contains(&format!("{expected:?}")), "{stdout}");
}

#[test]
fn doctor_with_a_missing_library_fails_clearly() {
    let out = autocbct()
        .arg("doctor")
        .env("ORT_DYLIB_PATH", "/nonexistent")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("ORT_DYLIB_PATH is set to /nonexistent"),
        "{stderr}"
    );
    assert!(stderr.contains("Fix:"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn doctor_with_a_library_that_is_not_one_fails_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("libonnxruntime.so.1.31.1");
    std::fs::write(&fake, "not a library").unwrap();
    let out = autocbct()
        .arg("doctor")
        .env("ORT_DYLIB_PATH", &fake)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("not a shared library"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn console_refuses_a_truncated_ply_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("truncated.ply");
    let cloud = autocbct::cloud::PointCloud {
        positions_m: vec![[0.0; 3]; 100],
        colors: vec![],
    };
    autocbct::cloud::ply::write_ply(&path, &cloud).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let out = autocbct().arg("--cloud").arg(&path).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("truncated.ply") && stderr.contains("ends early"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn console_refuses_a_controller_without_its_token() {
    let out = autocbct()
        .args(["--controller", "127.0.0.1:7410"])
        .env_remove("AUTOCBCT_CARM_TOKEN")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains(
            "--controller 127.0.0.1:7410: set the controller's token in the environment variable AUTOCBCT_CARM_TOKEN"
        ),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn the_console_takes_its_options_with_or_without_its_subcommand_and_no_other_takes_them() {
    // `autocbct console --scenario ...` is `autocbct --scenario ...`: the scenario is looked
    // up (and this one refused, naming it and those there are) before any window opens.
    for args in [
        &["--scenario", "nosuch"][..],
        &["console", "--scenario", "nosuch"][..],
    ] {
        let out = autocbct().args(args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(
            stderr.contains("--scenario nosuch: no scenario named 'nosuch' (have: cluttered,"),
            "{args:?}: {stderr}"
        );
    }
    // Another subcommand does not take the console's options, rather than ignore them.
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("out.mcap");
    for args in [
        vec!["sim", "--cloud", "room.ply", "--frames", "1", "--out"],
        vec!["--scenario", "draped", "sim", "--frames", "1", "--out"],
    ] {
        let out = autocbct().args(&args).arg(&mcap).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(
            stderr.contains("unexpected argument") || stderr.contains("cannot be used with"),
            "{args:?}: {stderr}"
        );
        assert!(!mcap.exists(), "{args:?} wrote the recording");
    }
}

#[test]
fn console_refuses_a_file_that_is_not_a_ply() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scan.obj");
    std::fs::write(&path, "v 0 0 0\nv 1 0 0\n").unwrap();
    let out = autocbct().arg("--cloud").arg(&path).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("scan.obj") && stderr.contains("not a PLY"),
        "{stderr}"
    );
}

fn triangulate_fixture(
    dir: &std::path::Path,
    detections: serde_json::Value,
) -> std::process::Output {
    let sim = autocbct::sim::SimulatedSuite::new(
        autocbct::sim::Scenario::by_name_or_path("lab-head").unwrap(),
        1,
    )
    .unwrap();
    let calib = dir.join("calibration.toml");
    autocbct::calib::files::write_anipose(&calib, &sim.cameras, 0.0).unwrap();
    let det = dir.join("detections.json");
    std::fs::write(&det, detections.to_string()).unwrap();
    autocbct()
        .arg("triangulate")
        .arg("--calib")
        .arg(&calib)
        .arg("--keypoints")
        .arg(&det)
        .arg("--out")
        .arg(dir.join("out.json"))
        .output()
        .unwrap()
}

#[test]
fn triangulate_works_on_pose2sim_style_inputs_and_names_bad_frames_and_cameras() {
    let dir = tempfile::tempdir().unwrap();
    let sim = autocbct::sim::SimulatedSuite::new(
        autocbct::sim::Scenario::by_name_or_path("lab-head").unwrap(),
        1,
    )
    .unwrap();
    let (_, gt) = sim.frame(0, &sim.initial_state);
    let frame: Vec<Vec<Option<[f64; 3]>>> = gt
        .views
        .iter()
        .map(|v| {
            v.paper15
                .iter()
                .map(|j| j.in_frustum.then_some([j.uv[0], j.uv[1], 0.9]))
                .collect()
        })
        .collect();
    let names: Vec<&str> = autocbct::body::joints::PAPER15.to_vec();
    let good = serde_json::json!({"joints": names, "cameras": ["cam0", "cam1", "cam2"], "frames": [frame.clone(), frame.clone()]});
    let out = triangulate_fixture(dir.path(), good);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let res: autocbct::triangulate::detections::TriangulationOut =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("out.json")).unwrap())
            .unwrap();
    let p = res.frames[1][0].xyz.expect("right ankle triangulated");
    let t = gt.paper15[0];
    assert!(((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + (p[2] - t[2]).powi(2)).sqrt() < 1e-3);
    // A camera the calibration does not have.
    let bad = serde_json::json!({"joints": names, "cameras": ["cam0", "cam1", "cam9"], "frames": [frame.clone()]});
    let out = triangulate_fixture(dir.path(), bad);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("cam9") && err.contains("frame 0"),
        "{err}"
    );
    // The same camera twice (its views would count as independent ones).
    let twice = serde_json::json!({"joints": names, "cameras": ["cam0", "cam1", "cam0"], "frames": [frame.clone()]});
    let out = triangulate_fixture(dir.path(), twice);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("camera 'cam0' is named twice"),
        "{err}"
    );
    // A frame with a wrong number of joints for one camera.
    let mut short = frame.clone();
    short[1].pop();
    let bad = serde_json::json!({"joints": names, "cameras": ["cam0", "cam1", "cam2"], "frames": [frame, short]});
    let out = triangulate_fixture(dir.path(), bad);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && err.contains("frame 1")
            && err.contains("'cam1'")
            && err.contains("14 joints"),
        "{err}"
    );
}

#[test]
fn track_writes_joints_body_and_targets_and_refuses_an_uncalibrated_recording() {
    let dir = tempfile::tempdir().unwrap();
    // The RealSense fixture has no extrinsics: tracking needs calibrated cameras.
    let fixture =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/realsense_ros2.mcap");
    let out = autocbct()
        .args(["track", "--input"])
        .arg(&fixture)
        .arg("--out")
        .arg(dir.path().join("t.json"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("realsense_ros2.mcap") && stderr.contains("calibrate"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    // A calibration file gives the bag its poses; one that lacks a camera is refused by name.
    let calib = dir.path().join("cameras.toml");
    let rec = autocbct::sensors::recording::read(&fixture, 20_000_000).unwrap();
    let cameras: Vec<_> = rec
        .cameras
        .iter()
        .map(|c| autocbct::calib::files::CalibratedCamera {
            camera: autocbct::geometry::camera::Camera {
                name: c.name.clone(),
                intrinsics: c.intrinsics.unwrap(),
                room_from_cam: nalgebra::Isometry3::translation(0.0, 2.0, 2.5),
            },
            rms_px: None,
        })
        .collect();
    autocbct::calib::files::write_cameras(&calib, &cameras[1..]).unwrap();
    let track_with_calib = || {
        autocbct()
            .args(["track", "--input"])
            .arg(&fixture)
            .arg("--calib")
            .arg(&calib)
            .arg("--out")
            .arg(dir.path().join("t.json"))
            .output()
            .unwrap()
    };
    let out = track_with_calib();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("cameras.toml")
            && stderr.contains("camera cam_a/camera of the recording is not in the calibration"),
        "{stderr}"
    );
    autocbct::calib::files::write_cameras(&calib, &cameras).unwrap();
    let out = track_with_calib();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("which table?") && !stderr.contains("calibrate"),
        "calibrated, the bag gets as far as asking for its table: {stderr}"
    );
    if !ort_expected() {
        eprintln!("SKIPPED the tracking half: ONNX Runtime is not installed here");
        return;
    }
    let rec = dir.path().join("rec.mcap");
    let sim = autocbct()
        .args(["sim", "--scenario", "lab-radial", "--frames", "6", "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let json = dir.path().join("track.json");
    let out = autocbct()
        .args(["track", "--input"])
        .arg(&rec)
        .arg("--out")
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("patient_3d") && stdout.contains("p95"),
        "{stdout}"
    );
    let t: autocbct::track::output::TrackJson =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(t.frames.len(), 6);
    assert_eq!(t.joints.len(), 15);
    let last = t.frames.last().unwrap();
    assert!(last.body_error.is_none(), "{:?}", last.body_error);
    assert_eq!(last.theta.as_ref().map(Vec::len), Some(72));
    assert!(last.targets.contains_key("radial_artery_right"));
    assert!(last.joints.iter().all(Option::is_some));
    // Per camera, the share left out and the share hidden from its view, each a fraction.
    assert_eq!(t.camera_exclusion.len(), t.cameras.len());
    assert_eq!(t.camera_hidden.len(), t.cameras.len());
    // The simulated detectors' noise: a pixel or two, not zero and not tens.
    let noise = t
        .detection_noise_px
        .expect("a noise estimate after 6 framesets");
    assert!((0.2..6.0).contains(&noise), "{noise} px");
    assert!(
        t.camera_hidden
            .iter()
            .zip(&t.cameras)
            .all(|((n, s), c)| n == c && (0.0..=1.0).contains(s)),
        "{:?}",
        t.camera_hidden
    );
    // The patient lay head first (the recording says so), and the cameras agree.
    let position = t.patient_position.expect("the position in the output");
    assert_eq!(
        (position.set.as_str(), position.check.as_str()),
        ("head first", "agrees")
    );
    // Tracked feet first against the cameras: a warning that says so and how to fix it.
    let out = autocbct()
        .args(["track", "--feet-first", "--input"])
        .arg(&rec)
        .arg("--out")
        .arg(&json)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("the cameras see the patient lying head first")
            && stderr.contains("with --head-first"),
        "{stderr}"
    );
    let t: autocbct::track::output::TrackJson =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let position = t.patient_position.expect("the position in the output");
    assert_eq!(
        (position.set.as_str(), position.check.as_str()),
        ("feet first", "contradicted")
    );
}

#[test]
fn eval_lab_writes_the_report_with_the_papers_tables() {
    if !ort_expected() {
        eprintln!("SKIPPED: ONNX Runtime is not installed here");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = autocbct()
        .args([
            "eval", "--suite", "lab", "--reps", "1", "--runs", "3", "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let md = std::fs::read_to_string(dir.path().join("README.md")).unwrap();
    for section in [
        "Table S1",
        "Table S2",
        "Auto-positioning",
        "Virtual test run",
        "Ablation",
    ] {
        assert!(md.contains(section), "{section} missing:\n{md}");
    }
    assert!(md.contains("3 runs"), "{md}");
    assert!(
        md.contains("The first 3 of the suite's 9 runs only"),
        "{md}"
    );
    // The mean ℓ2 error of the fitted mesh's joints is a real figure, and a sane one.
    let mean_l2 = md
        .lines()
        .find(|l| l.starts_with("| **mean** |"))
        .and_then(|l| l.split("**").nth(3))
        .and_then(|v| v.parse::<f64>().ok())
        .expect("the S2 mean row");
    assert!(mean_l2 > 0.1 && mean_l2 < 6.0, "mean ℓ2 {mean_l2} cm");
    // The stated uncertainty is checked per target: three runs, a coverage in per cent, and a
    // stated radius that is a real width.
    let radial = md
        .lines()
        .skip_while(|l| !l.starts_with("## The targets' stated uncertainty"))
        .find(|l| l.starts_with("| right radial artery (RW) |"))
        .expect("the uncertainty table's radial artery row");
    let cells: Vec<&str> = radial.split('|').map(str::trim).collect();
    assert_eq!(cells[2], "3", "{radial}");
    let coverage: f64 = cells[3].trim_end_matches(" %").parse().expect(radial);
    assert!((0.0..=100.0).contains(&coverage), "{radial}");
    let radius_cm: f64 = cells[4].parse().expect(radial);
    assert!(radius_cm > 0.1 && radius_cm < 30.0, "{radial}");
    assert!(dir.path().join("table_s2_l2.png").is_file());
    assert!(dir.path().join("ablation_rw.png").is_file());
    let bad = autocbct()
        .args(["eval", "--suite", "moon", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("lab or clinical"));
}
