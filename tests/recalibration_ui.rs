//! Recalibrating a camera from the console: cam1 is knocked, the calibration watch leaves it
//! out and the test run at the target is made without it; the service engineer presses
//! **Recalibrate cam1** on its tile, the camera comes back with a pose checked against the
//! simulator's truth of where the knock turned it, and the test run is made again with it. The
//! calibration in use is then saved from the File menu (refused while a camera is left out);
//! until it is saved, closing the console is held and the operator asked.

mod common;

use std::time::Duration;

use autocbct::calib::watch::Verdict;
use common::flow::*;
use egui_kittest::kittest::Queryable;

#[test]
fn a_knocked_camera_is_recalibrated_from_its_tile_and_used_again() {
    if !common::gpu_available("recalibration") || !ort_available() {
        return;
    }
    let mut results = egui_kittest::SnapshotResults::new();
    let dir = tempfile::tempdir().unwrap();
    let saved = dir.path().join("cameras.toml");
    let options = sim_options("lab-radial", own_seed("lab-radial"));
    let picker = autocbct::app::files::ScriptedPicker {
        answers: [saved.clone(), saved.clone()].into(),
    };
    let mut h = common::console_harness([1400.0, 900.0], options, picker);
    wait_for_the_patient_model(&mut h, "the patient model");
    let cam1 = |app: &mut autocbct::app::ConsoleApp| {
        let snap = app.live().unwrap().latest().cloned().unwrap();
        let camera = snap.cameras.iter().find(|c| c.name == "cam1").cloned();
        let verdict = snap
            .camera_checks
            .iter()
            .find(|c| c.camera == "cam1")
            .map(|c| c.verdict);
        (camera.unwrap(), verdict, snap.cameras_in_cloud())
    };
    let (calibrated, _, _) = cam1(h.state_mut());
    h.get_by_label("Knock cam1").click();
    step_until(&mut h, "the knock caught", Duration::from_secs(60), |app| {
        cam1(app).1 == Some(Verdict::Moved)
    });
    h.run_steps(1);
    assert!(
        !cam1(h.state_mut()).2.contains(&"cam1".to_owned()),
        "left out"
    );
    // Its old pose is not saved as if it held.
    h.state_mut().save_calibration();
    assert!(status_says(
        h.state_mut(),
        "The calibration was not saved: cam1 moved since calibration; recalibrate first"
    ));
    assert!(!saved.exists());
    move_to_the_radial_artery(&mut h);
    let runs = h.state_mut().vtr_panel().runs;
    assert_eq!(
        h.state_mut()
            .vtr_panel()
            .outcome
            .as_ref()
            .unwrap()
            .cameras_left_out,
        ["cam1"]
    );
    h.run_steps(1);
    assert!(
        !start_scan_enabled(&h),
        "a run without cam1 waits for a confirmation"
    );
    h.get_by_label("Recalibrate cam1").click();
    step_until(
        &mut h,
        "the recalibration",
        Duration::from_secs(60),
        |app| status_says(app, "cam1 recalibrated"),
    );
    h.run_steps(2);
    let (recalibrated, verdict, in_cloud) = cam1(h.state_mut());
    assert_eq!(verdict, Some(Verdict::Holds), "checked again, it holds");
    assert!(
        in_cloud.contains(&"cam1".to_owned()),
        "used again: {in_cloud:?}"
    );
    // The truth: the knock turned cam1 by 2° about its image's vertical axis.
    let mut truth = calibrated.room_from_cam;
    truth.rotation *=
        nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::y_axis(), 2f64.to_radians());
    let (off_m, off_deg) = autocbct::calib::rig::moved(&truth, &recalibrated.room_from_cam);
    let (was_m, was_deg) = autocbct::calib::rig::moved(&truth, &calibrated.room_from_cam);
    eprintln!(
        "recalibrated cam1 {:.1} mm and {:.3}° from its true pose (the old calibration: {:.1} mm, {:.2}°)",
        off_m * 1e3,
        off_deg,
        was_m * 1e3,
        was_deg
    );
    assert!(off_m < 0.01 && off_deg < 0.2, "{off_m} m, {off_deg}°");
    assert_eq!(recalibrated.intrinsics, calibrated.intrinsics);
    // The test run made without cam1 is made again with it: clear, nothing to confirm.
    step_until(
        &mut h,
        "the test run with cam1",
        Duration::from_secs(180),
        |app| app.vtr_panel().runs > runs && !app.vtr_panel().running(),
    );
    let left_out = h
        .state_mut()
        .vtr_panel()
        .outcome
        .as_ref()
        .unwrap()
        .cameras_left_out
        .clone();
    assert!(left_out.is_empty(), "{left_out:?}");
    h.run_steps(2);
    assert!(
        start_scan_enabled(&h),
        "the clear run with every camera enables Start scan"
    );
    h.snapshot_options("tiles-camera-recalibrated", &live_console_tolerance());
    // The new pose lives in memory only: a close is held until it is saved or let go.
    request_close(&mut h);
    assert!(
        close_held(&h),
        "a close with cam1's new pose unsaved was not held"
    );
    h.run_steps(1);
    h.get_by_label_contains("cam1 was recalibrated in this session");
    h.snapshot_options("quit-unsaved-calibration", &live_console_tolerance());
    h.get_by_label("Stay").click();
    h.run_steps(1);
    assert!(!h.state_mut().is_asking_to_close());
    // Saved from the dialog, the console quits.
    request_close(&mut h);
    assert!(close_held(&h));
    h.run_steps(1);
    h.get_by_label("Save calibration…").click();
    h.run_steps(2);
    assert!(status_says(
        h.state_mut(),
        "Calibration of 3 cameras written to"
    ));
    assert!(saved.exists());
    std::fs::remove_file(&saved).unwrap();
    assert!(!h.state_mut().is_asking_to_close());
    // What eframe does after the Close the dialog sent: the close goes through, and the
    // session's last message says so.
    request_close(&mut h);
    assert!(!close_held(&h), "a close with everything saved was held");
    eframe::App::on_exit(h.state_mut());
    assert!(status_says(
        h.state_mut(),
        "Session ended: the console was closed"
    ));
    // Saved from the File menu, the file holds the new pose.
    h.get_by_label("File").click();
    h.run_steps(2);
    h.get_by_label("Save calibration…").click();
    h.run_steps(2);
    assert!(status_says(
        h.state_mut(),
        "Calibration of 3 cameras written to"
    ));
    let file = autocbct::calib::files::read_cameras(&saved).unwrap();
    let written = file.iter().find(|c| c.camera.name == "cam1").unwrap();
    let (d_m, d_deg) =
        autocbct::calib::rig::moved(&written.camera.room_from_cam, &recalibrated.room_from_cam);
    assert!(d_m < 1e-9 && d_deg < 1e-6, "{d_m} m, {d_deg}°");
    results.extend_harness(&mut h);
    results.unwrap();
}
