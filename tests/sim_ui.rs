//! Screenshots of the simulated suite: the camera views of the cluttered and draped scenarios in
//! colour and colour-mapped depth, and the fused room cloud in the console's 3D view.

mod common;

use autocbct::app::source::SourceSpec;
use autocbct::app::{ConsoleOptions, files::ScriptedPicker};
use autocbct::sensors::colormap::depth_to_rgb;
use autocbct::sim::{Scenario, SimulatedSuite};

/// Three views side by side, colour on top and depth below, at half resolution.
fn composite(fs: &autocbct::sensors::FrameSet) -> image::RgbaImage {
    let (w, h) = (fs.views[0].rgb.width / 2, fs.views[0].rgb.height / 2);
    let mut out = image::RgbaImage::new(w * fs.views.len() as u32, h * 2);
    for (i, v) in fs.views.iter().enumerate() {
        let depth = depth_to_rgb(&v.depth, 500, 5000);
        for y in 0..h {
            for x in 0..w {
                let c = v.rgb.get(2 * x, 2 * y);
                out.put_pixel(i as u32 * w + x, y, image::Rgba([c[0], c[1], c[2], 255]));
                let k = ((2 * y * v.depth.width + 2 * x) * 3) as usize;
                out.put_pixel(
                    i as u32 * w + x,
                    h + y,
                    image::Rgba([depth[k], depth[k + 1], depth[k + 2], 255]),
                );
            }
        }
    }
    out
}

#[test]
fn camera_views_of_the_cluttered_and_draped_scenarios() {
    let mut results = egui_kittest::SnapshotResults::new();
    for name in ["cluttered", "draped"] {
        let s = Scenario::by_name_or_path(name).unwrap();
        let seed = s.seed;
        let sim = SimulatedSuite::new(s, seed).unwrap();
        let (fs, _) = sim.frame(5, &sim.initial_state);
        results.add(egui_kittest::try_image_snapshot(
            &composite(&fs),
            format!("views-{name}"),
        ));
    }
    results.unwrap();
}

#[test]
fn the_fused_room_cloud_in_the_3d_view() {
    if !common::gpu_available("the_fused_room_cloud_in_the_3d_view") {
        return;
    }
    let options = ConsoleOptions {
        source: Some(SourceSpec::Sim {
            scenario: "cluttered".into(),
            seed: 3,
        }),
        inline_pipeline: true,
        ..Default::default()
    };
    let mut h = common::console_harness([1200.0, 800.0], options, ScriptedPicker::default());
    h.run_steps(3);
    {
        let app = h.state_mut();
        let snap = app.live().unwrap().latest().cloned().expect("a snapshot");
        assert!(snap.cloud.len() > 50_000, "{} points", snap.cloud.len());
        app.frame_equipment();
    }
    h.run_steps(1);
    {
        // The equipment and the C-arm stand in front of some joints in some views: the
        // line-of-sight check leaves those views out, and the tiles say so.
        use egui_kittest::kittest::Queryable;
        let app = h.state_mut();
        let snap = app.live().unwrap().latest().cloned().expect("a snapshot");
        let patient = snap.patient.as_ref().expect("the patient model runs");
        assert!(
            patient.camera_use.iter().any(|(_, u)| u.hidden > 0),
            "{:?}",
            patient.camera_use
        );
        assert!(
            h.query_all_by_label_contains("hidden from its view")
                .next()
                .is_some()
        );
        // Each hidden detection is drawn as a hollow ring on its tile.
        use autocbct::app::tiles::Overlay;
        let names: Vec<String> = patient.views.iter().map(|v| v.camera.clone()).collect();
        let rings = autocbct::app::patient::overlays(patient, &names)
            .iter()
            .flatten()
            .filter(|o| matches!(o, Overlay::Ring { .. }))
            .count();
        let flagged = patient.hidden.iter().flatten().filter(|h| **h).count();
        assert!(
            rings > 0 && rings == flagged,
            "{rings} rings, {flagged} flagged"
        );
    }
    // The simulated staff and the sensor noise move between frames, the inline pipeline renders
    // as many frames as the wall clock allows, and the source panel and the status bar print the
    // stage times the machine took: up to a few thousand pixels of text may differ. A changed
    // layout differs in far more.
    let tolerant = egui_kittest::SnapshotOptions::new().max_failed_pixels(6000);
    h.snapshot_options("suite-cluttered", &tolerant);
    {
        let app = h.state_mut();
        let names: Vec<String> = app
            .scene()
            .layers()
            .map(|(n, _)| n.to_owned())
            .filter(|n| n.starts_with("40-") || n.starts_with("41-"))
            .collect();
        for n in names {
            app.set_layer_visible(&n, false);
        }
    }
    h.run_steps(1);
    h.snapshot_options("suite-cloud-only", &tolerant);
}

#[test]
fn a_knocked_camera_is_caught_and_left_out() {
    use autocbct::calib::watch::Verdict;
    use egui_kittest::kittest::Queryable;
    if !common::gpu_available("a_knocked_camera_is_caught_and_left_out") {
        return;
    }
    let options = ConsoleOptions {
        source: Some(SourceSpec::Sim {
            scenario: "lab-head".into(),
            seed: 1,
        }),
        inline_pipeline: true,
        ..Default::default()
    };
    let mut h = common::console_harness([1400.0, 900.0], options, ScriptedPicker::default());
    h.run_steps(3);
    let latest = |h: &mut egui_kittest::Harness<'static, autocbct::app::ConsoleApp>| {
        h.state_mut()
            .live()
            .unwrap()
            .latest()
            .cloned()
            .expect("a snapshot")
    };
    let before = latest(&mut h);
    assert_eq!(before.camera_checks.len(), 3);
    for c in before.camera_checks.iter() {
        assert_eq!(c.verdict, Verdict::Holds, "{c:?}");
    }
    h.get_by_label("Knock cam1").click();
    let mut caught = None;
    for _ in 0..20 {
        h.step();
        let s = latest(&mut h);
        if s.camera_checks.iter().any(|c| c.verdict == Verdict::Moved) {
            caught = Some(s);
            break;
        }
    }
    let after = caught.expect("the knocked camera is caught within 20 frames");
    let verdicts: Vec<_> = after.camera_checks.iter().map(|c| c.verdict).collect();
    assert_eq!(verdicts, [Verdict::Holds, Verdict::Moved, Verdict::Holds]);
    // Its view is out of the room cloud: two views' points instead of three.
    assert!(
        (after.cloud.len() as f64) < 0.85 * before.cloud.len() as f64,
        "{} points after, {} before",
        after.cloud.len(),
        before.cloud.len()
    );
    h.run_steps(2);
    h.get_by_label("cam1: MOVED, left out");
    assert!(
        h.query_by_label_contains("cam1 has moved since calibration")
            .is_some(),
        "the status bar says so"
    );
    let tolerant = egui_kittest::SnapshotOptions::new().max_failed_pixels(6000);
    h.snapshot_options("camera-moved", &tolerant);
}

/// A camera knocked by a 5° tilt after calibration (the marker watch, which would catch it
/// within seconds, is not part of this picture): the patient model leaves its detections out,
/// and its tile says so in amber (the green reprojections sit off the blue detections there).
/// Real tracker output on rendered framesets.
#[test]
fn a_tile_warns_when_its_camera_is_left_out_of_the_triangulation() {
    use autocbct::app::patient::{PatientTracking, overlays};
    use autocbct::app::tiles::Tiles;
    use egui_kittest::kittest::Queryable;
    if !common::gpu_available("a_tile_warns_when_its_camera_is_left_out_of_the_triangulation") {
        return;
    }
    if common::ort_backend().is_none() {
        return;
    }
    let sim = SimulatedSuite::new(Scenario::by_name_or_path("lab-head").unwrap(), 1).unwrap();
    let mut cameras = sim.cameras.clone();
    let tilt =
        nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), 5f64.to_radians());
    cameras[2].room_from_cam.rotation *= tilt;
    let names: Vec<String> = cameras.iter().map(|c| c.name.clone()).collect();
    let mut tracking =
        PatientTracking::open(cameras, sim.suite.clone(), sim.patient.sample.head_first).unwrap();
    let state = sim.initial_state.clone();
    let mut last = None;
    for k in 0..4 {
        let (fs, _) = sim.frame(k, &state);
        last = Some((tracking.step(&fs, &state).unwrap(), fs));
    }
    let (snap, fs) = last.unwrap();
    let left_out: Vec<f64> = snap
        .camera_use
        .iter()
        .map(|(_, u)| f64::from(u.left_out) / f64::from(u.offered.max(1)))
        .collect();
    assert!(
        left_out[2] > 0.5 && left_out[0] < 0.2 && left_out[1] < 0.2,
        "{left_out:?}"
    );
    let overlays = overlays(&snap, &names);
    let usage = snap.camera_use.clone();
    let mut tiles = Tiles::default();
    let mut h = egui_kittest::Harness::builder()
        .with_size(egui::vec2(820.0, 272.0))
        .wgpu()
        .build_ui(move |ui| {
            tiles.update(ui.ctx(), &fs);
            tiles.ui(ui, &overlays, &[], &usage, Default::default());
        });
    h.run_steps(2);
    assert!(
        h.query_by_label_contains("check its view and calibration")
            .is_some(),
        "the knocked camera's tile warns"
    );
    // The dots come from the networks: allow for another CPU's last bits moving a few pixels.
    let tolerant = egui_kittest::SnapshotOptions::new().max_failed_pixels(3000);
    h.snapshot_options("tiles-camera-left-out", &tolerant);

    // A click on the knocked camera's tile shows it large, with its detections and the fitted
    // body's joints drawn at that size; closing the window ends it.
    h.set_size(egui::vec2(820.0, 900.0));
    h.get_by_label("cam2 colour image").click();
    h.run_steps(3);
    let large = h.get_by_label("cam2 colour, large").rect();
    assert!(
        large.width() >= 600.0,
        "the large view is {} points wide",
        large.width()
    );
    assert!(h.query_by_label_contains("cam2 · colour").is_some());
    h.snapshot_options("tiles-camera-enlarged", &tolerant);
    h.get_by_label("Close window").click();
    h.run_steps(3);
    assert!(
        h.query_by_label("cam2 colour, large").is_none(),
        "the large view closes"
    );
}
