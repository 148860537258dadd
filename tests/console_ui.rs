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
