//! MCAP recordings: what the simulator writes reads back identically; damaged files keep their
//! good frames; ROS 2 bags written by the official Python writer are read.

use std::collections::BTreeMap;
use std::path::Path;

use autocbct::sensors::recording::{self, RecordingWriter};

mod common;
use autocbct::sim::{Scenario, SimulatedSuite};

const TOL: u64 = 20_000_000;

fn write_sim(path: &Path, frames: u64) -> (SimulatedSuite, Vec<autocbct::sensors::FrameSet>) {
    let sim =
        SimulatedSuite::new(Scenario::by_name_or_path("staff-walkthrough").unwrap(), 9).unwrap();
    let mut w = RecordingWriter::create(path).unwrap();
    w.write_cameras(&sim.cameras, 0).unwrap();
    let mut written = Vec::new();
    for i in 0..frames {
        let (fs, gt) = sim.frame(i, &sim.initial_state);
        w.write_frameset(&fs).unwrap();
        w.write_json("/groundtruth", "autocbct.GroundTruth", &gt, fs.stamp_ns)
            .unwrap();
        written.push(fs);
    }
    w.write_metadata(
        "autocbct.simulation",
        BTreeMap::from([("seed".to_owned(), "9".to_owned())]),
    )
    .unwrap();
    w.finish().unwrap();
    (sim, written)
}

#[test]
fn sim_to_mcap_to_reader_gives_identical_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rec.mcap");
    let (sim, written) = write_sim(&path, 4);
    let rec = recording::read(&path, TOL).unwrap();
    assert!(rec.report.error.is_none(), "{:?}", rec.report.error);
    assert_eq!(rec.report.dropped_frames, 0);
    assert_eq!(rec.framesets, written);
    assert_eq!(rec.truth.len(), 4);
    assert_eq!(rec.metadata["autocbct.simulation"]["seed"], "9");
    for cam in &sim.cameras {
        let r = rec
            .cameras
            .iter()
            .find(|c| c.name == cam.name)
            .unwrap()
            .camera()
            .expect("intrinsics and pose recorded");
        assert_eq!(r.intrinsics, cam.intrinsics);
        assert!(
            (r.room_from_cam.translation.vector - cam.room_from_cam.translation.vector).norm()
                < 1e-12
        );
        assert!(
            r.room_from_cam
                .rotation
                .angle_to(&cam.room_from_cam.rotation)
                < 1e-12
        );
    }
}

#[test]
fn a_truncated_or_corrupt_recording_reports_and_keeps_the_frames_before_the_damage() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rec.mcap");
    write_sim(&path, 6);
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let rec = recording::read(&cut, TOL).unwrap();
    let err = rec.report.error.clone().expect("the damage is reported");
    assert!(err.contains("cut.mcap"), "{err}");
    assert!(
        !rec.framesets.is_empty() && rec.framesets.len() < 6,
        "{} frames kept",
        rec.framesets.len()
    );
    // The console opens what was read, and says so: its label counts the framesets it loops
    // over, and its notice (a warning in the session's messages) says the file was read in part.
    let p = autocbct::app::source::Pipeline::open(&autocbct::app::source::SourceSpec::Recording {
        path: cut.clone(),
        calibration: None,
    })
    .unwrap();
    let kept = rec.framesets.len();
    assert_eq!(
        p.label,
        format!(
            "recording cut.mcap ({kept} frameset{}, replayed in a loop)",
            if kept == 1 { "" } else { "s" }
        )
    );
    let notice = p.notice.clone().expect("a notice");
    assert!(
        notice.starts_with(&format!(
            "The recording {} was read in part: the reading stopped early (the file is damaged after ",
            cut.display()
        )) && notice.ends_with(&format!(
            "the console replays the {kept} complete frameset(s) read"
        )),
        "{notice}"
    );
    // The whole file: no notice.
    let whole =
        autocbct::app::source::Pipeline::open(&autocbct::app::source::SourceSpec::Recording {
            path: path.clone(),
            calibration: None,
        })
        .unwrap();
    assert_eq!(whole.notice, None);
    assert_eq!(
        whole.label,
        "recording rec.mcap (6 framesets, replayed in a loop)"
    );
    // Corrupt bytes in the middle.
    let mut bad = bytes.clone();
    let mid = bad.len() / 2;
    for b in &mut bad[mid..mid + 4096] {
        *b ^= 0x5a;
    }
    let corrupt = dir.path().join("corrupt.mcap");
    std::fs::write(&corrupt, &bad).unwrap();
    let rec = recording::read(&corrupt, TOL).unwrap();
    assert!(rec.report.error.is_some());
    assert!(rec.framesets.len() < 6);
    // Not an MCAP at all.
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"hello").unwrap();
    let err = recording::read(&junk, TOL).unwrap_err().to_string();
    assert!(err.contains("junk.mcap"), "{err}");
}

#[test]
fn a_ros2_realsense_bag_from_the_official_writer_is_read() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/realsense_ros2.mcap");
    let rec = recording::read(&path, TOL).unwrap();
    assert!(rec.report.error.is_none(), "{:?}", rec.report.error);
    let names: Vec<&str> = rec.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["cam_a/camera", "cam_b/camera", "cam_c/camera"]);
    assert_eq!(rec.framesets.len(), 2);
    assert_eq!(
        rec.report.dropped_frames, 1,
        "the fixture's third frame lacks cam_c's depth"
    );
    for c in &rec.cameras {
        let k = c.intrinsics.as_ref().expect("camera_info read");
        assert_eq!((k.width, k.height), (64, 48));
        assert!((k.fx - 50.0).abs() < 1e-9 && (k.cy - 23.5).abs() < 1e-9);
    }
    let v = &rec.framesets[1].views[1];
    // The fixture writes bgr8 with known values and 16UC1 depth = 1000 + x + 10 y mm.
    assert_eq!(v.rgb.get(3, 2), [30, 20, 10]);
    assert_eq!(v.depth.get(5, 7), 1000 + 5 + 70);
}

/// A RealSense bag has the cameras' intrinsics but not their poses in the room; a calibration
/// file (`cameras.toml`) gives them, matched by name. A camera the file lacks, or one whose
/// images are not the size it was calibrated for, is refused by name, and the recording is left
/// as it was.
#[test]
fn a_calibration_file_gives_a_bag_its_poses_and_a_mismatch_is_named() {
    use autocbct::geometry::camera::Camera;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/realsense_ros2.mcap");
    let rec = recording::read(&path, TOL).unwrap();
    assert!(rec.cameras.iter().all(|c| c.camera().is_none()), "no poses");
    let calibration: Vec<Camera> = rec
        .cameras
        .iter()
        .enumerate()
        .map(|(i, c)| Camera {
            name: c.name.clone(),
            intrinsics: c.intrinsics.unwrap(),
            room_from_cam: nalgebra::Isometry3::translation(i as f64, 2.0, 2.5),
        })
        .collect();
    let mut calibrated = rec.clone();
    calibrated.use_calibration(&calibration).unwrap();
    for (c, want) in calibrated.cameras.iter().zip(&calibration) {
        assert_eq!(c.camera().as_ref(), Some(want));
    }
    let mut lacking = rec.clone();
    let err = lacking.use_calibration(&calibration[..2]).unwrap_err();
    assert_eq!(
        err,
        "camera cam_c/camera of the recording is not in the calibration (which has cam_a/camera, cam_b/camera)"
    );
    assert!(
        lacking.cameras.iter().all(|c| c.camera().is_none()),
        "left as it was"
    );
    let mut small = calibration.clone();
    small[1].intrinsics.width = 32;
    small[1].intrinsics.height = 24;
    let err = rec.clone().use_calibration(&small).unwrap_err();
    assert_eq!(
        err,
        "camera cam_b/camera: the calibration is for 32×24 images, the recording's are 64×48"
    );
}

/// The console opens a bag with its calibration file (`--calib`), and without one says how to
/// make it.
#[test]
fn the_console_opens_a_bag_with_its_calibration_file() {
    use autocbct::app::source::{Pipeline, SourceSpec};
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/realsense_ros2.mcap");
    let err = Pipeline::open(&SourceSpec::Recording {
        path: path.clone(),
        calibration: None,
    })
    .err()
    .expect("no poses");
    assert!(
        err.contains("realsense_ros2.mcap") && err.contains("--calib cameras.toml"),
        "{err}"
    );
    let rec = recording::read(&path, TOL).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let calib = dir.path().join("cameras.toml");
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
    autocbct::calib::files::write_cameras(&calib, &cameras).unwrap();
    let mut p = Pipeline::open(&SourceSpec::Recording {
        path,
        calibration: Some(calib),
    })
    .unwrap();
    let snap = p.step();
    assert_eq!(
        snap.cameras,
        cameras.into_iter().map(|c| c.camera).collect::<Vec<_>>()
    );
}

/// A recording opened in the console in place of the simulated suite: the collision check of
/// the next move is made against the recording's room, never against the suite's last cloud
/// (before, the cloud's slot went with the suite's workflow, and the hook kept the suite's
/// last cloud for the rest of the session).
#[test]
fn after_a_recording_is_opened_the_collision_check_sees_the_recordings_room() {
    use common::flow::{console_on, step_until};
    use std::sync::Arc;
    use std::time::Duration;
    if !common::gpu_available("recording_collision_cloud") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("staff.mcap");
    write_sim(&path, 3);
    let mut h = console_on("lab-radial");
    step_until(
        &mut h,
        "the suite's room cloud",
        Duration::from_secs(120),
        |app| app.collision_cloud().is_some(),
    );
    let suite_cloud = h.state_mut().collision_cloud().unwrap();
    h.state_mut().open_source(
        autocbct::app::source::SourceSpec::Recording {
            path,
            calibration: None,
        },
        true,
    );
    let stale = |app: &mut autocbct::app::ConsoleApp| {
        app.collision_cloud()
            .is_some_and(|c| Arc::ptr_eq(&c, &suite_cloud))
    };
    assert!(
        !stale(h.state_mut()),
        "the suite's cloud outlived its source"
    );
    step_until(
        &mut h,
        "the recording's first frameset",
        Duration::from_secs(120),
        |app| app.live().is_some_and(|l| l.latest().is_some()),
    );
    h.run_steps(2);
    assert!(!stale(h.state_mut()), "the suite's cloud came back");
}

/// A recording that says how its patient lay (the simulator writes it) is tracked so, and the
/// cameras agree; one that does not say is tracked head first, and the cameras' check finds the
/// patient lying feet first.
#[test]
fn a_recording_gives_its_patient_position_and_the_cameras_check_it() {
    use autocbct::app::source::{Pipeline, SourceSpec};
    use autocbct::track::position::Verdict;
    if !common::flow::ort_available() {
        return;
    }
    let mut scenario = Scenario::by_name_or_path("lab-head").unwrap();
    scenario.patient.head_first = false;
    let sim = SimulatedSuite::new(scenario, 1).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for (name, says) in [("says.mcap", true), ("silent.mcap", false)] {
        let path = dir.path().join(name);
        let mut w = RecordingWriter::create(&path).unwrap();
        w.write_cameras(&sim.cameras, 0).unwrap();
        let mut meta = BTreeMap::from([("carm_system".to_owned(), "floor".to_owned())]);
        if says {
            meta.insert("head_first".to_owned(), "false".to_owned());
        }
        w.write_metadata("autocbct.simulation", meta).unwrap();
        for i in 0..2 {
            let (fs, _) = sim.frame(i, &sim.initial_state);
            w.write_frameset(&fs).unwrap();
        }
        w.finish().unwrap();
        let mut p = Pipeline::open(&SourceSpec::Recording {
            path,
            calibration: None,
        })
        .unwrap();
        let snap = p.step();
        let position = &snap.patient.as_ref().expect("a patient model").position;
        eprintln!("{name}: {}", position.summary());
        if says {
            assert!(!position.head_first);
            assert_eq!(position.verdict(), Verdict::Agrees);
        } else {
            assert!(position.head_first);
            assert_eq!(position.verdict(), Verdict::Contradicted);
            assert!(
                position
                    .hold()
                    .is_some_and(|h| h.contains("lying feet first"))
            );
        }
    }
}
