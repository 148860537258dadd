//! The console's skeleton: it builds offscreen, draws the 3D view with our wgpu pipelines, and
//! loads a PLY cloud through File > Open.

mod common;

use autocbct::app::{ConsoleOptions, files::ScriptedPicker, layers};
use autocbct::cloud::{PointCloud, ply};
use egui_kittest::kittest::Queryable as _;

#[test]
fn console_shows_points_mesh_and_grid() {
    if !common::gpu_available("console_shows_points_mesh_and_grid") {
        return;
    }
    let mut harness = common::console_harness(
        [1100.0, 700.0],
        ConsoleOptions::default(),
        ScriptedPicker::default(),
    );
    harness.run_steps(3);
    let app = harness.state();
    assert!(app.scene().get(layers::GRID).is_some());
    let points = app
        .scene()
        .layers()
        .filter(|(n, _)| n.starts_with(layers::SELFTEST))
        .map(|(_, l)| l.geometry.element_count())
        .sum::<usize>();
    assert!(points > 200_000, "self-test scene has {points} elements");
    let image = harness.render().expect("render");
    // The 3D view must not be a flat fill: the pipelines drew something.
    let centre = image.get_pixel(650, 350);
    let corner = image.get_pixel(1090, 80);
    assert_ne!(centre, corner, "the viewport looks empty");
    harness.snapshot("console");
}

#[test]
fn file_open_loads_a_ply_cloud() {
    if !common::gpu_available("file_open_loads_a_ply_cloud") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("room.ply");
    let cloud = PointCloud {
        positions_m: (0..1000).map(|i| [i as f32 * 0.001, 0.0, 0.0]).collect(),
        colors: vec![[10, 200, 30]; 1000],
    };
    ply::write_ply(&path, &cloud).unwrap();
    let picker = ScriptedPicker {
        answers: [path.clone()].into(),
    };
    let mut harness = common::console_harness([900.0, 600.0], ConsoleOptions::default(), picker);
    harness.run_steps(2);
    harness.get_by_label("File").click();
    harness.run_steps(2);
    harness.get_by_label("Open point cloud…").click();
    harness.run_steps(2);
    let loaded = harness.state().loaded_cloud().expect("a cloud is loaded");
    assert_eq!(loaded.points, 1000);
    assert_eq!(loaded.path, path);
}

#[test]
fn a_broken_ply_is_reported_and_the_view_kept() {
    if !common::gpu_available("a_broken_ply_is_reported_and_the_view_kept") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.ply");
    std::fs::write(&path, b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nproperty float y\nproperty float z\nend_header\n\x00\x00").unwrap();
    let mut harness = common::console_harness(
        [900.0, 600.0],
        ConsoleOptions {
            cloud: Some(path),
            ..Default::default()
        },
        ScriptedPicker::default(),
    );
    harness.run_steps(2);
    let msg = harness
        .state()
        .status()
        .latest()
        .expect("a message")
        .text
        .clone();
    assert!(
        msg.contains("broken.ply") && msg.contains("row 0 of 10"),
        "{msg}"
    );
    assert!(harness.state().loaded_cloud().is_none());
}

/// The status bar shows the newest message only; an error a newer message replaced is still in
/// the Messages window (the bar's button counts it), and every message is in the event log on disk, with its time and
/// severity.
#[test]
fn every_message_is_kept_in_the_messages_window_and_the_event_log() {
    if !common::gpu_available("every_message_is_kept_in_the_messages_window_and_the_event_log") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let broken = dir.path().join("broken.ply");
    std::fs::write(
        &broken,
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n0\n",
    )
    .unwrap();
    let good = dir.path().join("room.ply");
    let cloud = PointCloud {
        positions_m: (0..500).map(|i| [i as f32 * 0.002, 0.0, 0.0]).collect(),
        colors: vec![[200, 200, 30]; 500],
    };
    ply::write_ply(&good, &cloud).unwrap();
    let log_path = dir.path().join("state/autocbct/events.log");
    let mut harness = common::console_harness(
        [1000.0, 640.0],
        ConsoleOptions {
            cloud: Some(broken.clone()),
            event_log: Some(log_path.clone()),
            ..Default::default()
        },
        ScriptedPicker {
            answers: [good.clone()].into(),
        },
    );
    harness.run_steps(2);
    harness.get_by_label("File").click();
    harness.run_steps(2);
    harness.get_by_label("Open point cloud…").click();
    harness.run_steps(2);
    let messages: Vec<(autocbct::app::status::Severity, String)> = harness
        .state()
        .status()
        .messages()
        .iter()
        .map(|m| (m.severity, m.text.clone()))
        .collect();
    let error = messages
        .iter()
        .find(|(s, _)| *s == autocbct::app::status::Severity::Error)
        .map(|(_, t)| t.clone())
        .expect("the broken cloud's error");
    assert!(error.contains("broken.ply"), "{error}");
    let latest = harness.state().status().latest().unwrap().text.clone();
    assert!(
        latest.contains("room.ply"),
        "the newest is the good cloud: {latest}"
    );
    // The bar counts the warning the newer message took off it; the window shows it.
    harness.get_by_label("Messages (1 error)").click();
    harness.run_steps(2);
    harness.get_by_label(&format!("Error: {error}"));
    harness.get_by_label(&format!(
        "Times in UTC. Also written to {}",
        log_path.display()
    ));
    harness.snapshot_options(
        "messages-window",
        // The times of day and the temporary folder's name in the paths differ between runs
        // (a few thousand pixels); a changed layout differs in far more.
        &egui_kittest::SnapshotOptions::new().max_failed_pixels(10_000),
    );
    // On disk: the session's first line, then every message in order, one line each.
    let text = std::fs::read_to_string(&log_path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(
        lines[0].contains(" INFO  session started: autocbct "),
        "{text}"
    );
    assert_eq!(lines.len(), messages.len() + 1, "{text}");
    for (line, (severity, msg)) in lines[1..].iter().zip(&messages) {
        let level = match severity {
            autocbct::app::status::Severity::Info => "INFO ",
            autocbct::app::status::Severity::Warning => "WARN ",
            autocbct::app::status::Severity::Error => "ERROR",
        };
        assert_eq!(line[21..], format!("{level} {msg}"), "{text}");
    }
}

/// A recording that cannot be opened: the console says so where it cannot be missed, in the
/// source panel and over the 3D view, and draws the room without the render self-test scene
/// (a torus of coloured points around the table, which could be taken for a room cloud).
#[test]
fn a_source_that_cannot_be_opened_is_shown_as_no_source_over_the_view() {
    if !common::gpu_available("a_source_that_cannot_be_opened_is_shown_as_no_source") {
        return;
    }
    // A file that is not there (a relative path, so that the screenshot's text is the same on
    // every machine); a file that is not an MCAP is refused the same way, naming it
    // (`tests/recording.rs`).
    let path = std::path::PathBuf::from("recordings/suite-3.mcap");
    assert!(!path.exists());
    let mut harness = common::console_harness(
        [1100.0, 700.0],
        ConsoleOptions {
            source: Some(autocbct::app::source::SourceSpec::Recording {
                path,
                calibration: None,
            }),
            inline_pipeline: true,
            ..Default::default()
        },
        ScriptedPicker::default(),
    );
    harness.run_steps(3);
    let app = harness.state();
    assert!(
        app.status().messages().iter().any(|m| m
            .text
            .contains("The source could not be opened: recording recordings/suite-3.mcap")),
        "the error is in the messages"
    );
    assert!(
        app.scene()
            .layers()
            .all(|(n, _)| !n.starts_with(layers::SELFTEST)),
        "no self-test scene"
    );
    assert!(app.scene().get(layers::GRID).is_some(), "the room is drawn");
    harness.get_by_label(
        "No camera source: the room and the patient are not watched, and no move can be checked",
    );
    harness.snapshot("source-failed");
}

/// Pausing the cameras and resuming them is said in the messages, and so in the event log: a
/// move or scan run held afterwards was held for it. Space does what the button does.
#[test]
fn pausing_and_resuming_the_cameras_is_said() {
    if !common::gpu_available("pausing_and_resuming_the_cameras_is_said") {
        return;
    }
    let mut h = common::flow::console_on("lab-radial");
    h.run_steps(3);
    h.get_by_label("Pause").click();
    h.run_steps(2);
    assert!(h.state_mut().live().unwrap().is_paused());
    assert!(
        common::flow::status_says(h.state_mut(), "The cameras are paused"),
        "{:?}",
        common::flow::messages(h.state())
    );
    h.key_press(egui::Key::Space);
    h.run_steps(2);
    assert!(!h.state_mut().live().unwrap().is_paused());
    assert!(
        common::flow::status_says(h.state_mut(), "The cameras run again"),
        "{:?}",
        common::flow::messages(h.state())
    );
}

/// The patient position set the wrong way round: the cameras' check contradicts it, says so,
/// and holds the pick until the operator sets the position they see (or keeps the one set,
/// which the messages record). Set right, the target is picked.
#[test]
fn a_patient_position_the_cameras_contradict_holds_the_pick() {
    if !common::gpu_available("a_patient_position_the_cameras_contradict_holds_the_pick") {
        return;
    }
    use autocbct::track::position::Verdict;
    let mut h = common::flow::console_on("lab-radial");
    common::flow::wait_for_the_patient_model(&mut h, "the patient model");
    let check = h.state().patient_position().expect("a position");
    assert!(check.head_first, "the scenario's patient lies head first");
    assert_eq!(check.verdict(), Verdict::Agrees);
    // Set feet first: the model starts again the other way round, and the cameras object.
    h.get_by_label("Feet first").click();
    common::flow::step_until(
        &mut h,
        "the check's contradiction",
        std::time::Duration::from_secs(60),
        |app| {
            app.patient_position()
                .is_some_and(|c| !c.head_first && c.verdict() == Verdict::Contradicted)
        },
    );
    h.run_steps(1);
    assert!(
        common::flow::status_says(
            h.state_mut(),
            "Picking a target and Move to target are held: the cameras see the patient lying head first"
        ),
        "{:?}",
        common::flow::messages(h.state())
    );
    // The workflow strip says why, where the technologist looks first.
    let states = h.state().workflow_states();
    assert!(
        matches!(&states.0[0], autocbct::app::workflow::StepState::Blocked(why) if why.contains("lying head first")),
        "{states:?}"
    );
    // The body tracked upside down may not even fit (a hip seen by one camera): whether or
    // not the body map offers the region, the pick is refused for the position first.
    let refused = h
        .state_mut()
        .pick_target(autocbct::body::RoiId::RadialArteryRight)
        .expect_err("the pick is held");
    assert!(
        refused.contains("the cameras see the patient lying head first")
            && refused.ends_with("Set the patient position, or keep it"),
        "{refused}"
    );
    // Held on one frame, as the other screenshots of the live console are, and tracked on it
    // a few times over, so that the sensor noise and the model are the same on every run.
    common::flow::hold_frame(&mut h, 40);
    h.run_steps(6);
    h.snapshot_options(
        "patient-position-contradicted",
        &common::flow::live_console_tolerance(),
    );
    // Kept against the check: said, and the pick no longer held.
    h.get_by_label("Keep feet first").click();
    common::flow::step_until(
        &mut h,
        "the position kept",
        std::time::Duration::from_secs(60),
        |app| app.patient_position().is_some_and(|c| c.kept),
    );
    assert!(common::flow::status_says(
        h.state_mut(),
        "The operator kept the patient position feet first against the cameras' check"
    ));
    assert!(h.state().patient_position().unwrap().hold().is_none());
    // Set as the cameras see it: the check agrees, and the target is picked.
    h.get_by_label("Head first").click();
    common::flow::step_until(
        &mut h,
        "head first again",
        std::time::Duration::from_secs(60),
        |app| {
            app.patient_position()
                .is_some_and(|c| c.head_first && c.verdict() == Verdict::Agrees)
        },
    );
    assert!(common::flow::status_says(
        h.state_mut(),
        "Patient position set to head first: the patient model starts again"
    ));
    common::flow::wait_for_the_patient_model(&mut h, "the patient model again");
    h.get_by_label("Right radial artery").click();
    h.run_steps(2);
    assert!(
        common::flow::status_says(h.state_mut(), "Target: Right radial artery"),
        "{:?}",
        common::flow::messages(h.state())
    );
}
