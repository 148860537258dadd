//! Screenshots of the patient model in the 3D view: the default body in its rest pose, and three
//! lying poses from the prior in two shapes.

mod common;

use autocbct::app::body_panel::PosePreset;
use autocbct::app::{ConsoleOptions, files::ScriptedPicker};
use autocbct::body::prior::ArmPlacement;
use autocbct::render3d::camera::ViewPreset;

fn shoot(
    results: &mut egui_kittest::SnapshotResults,
    name: &str,
    pose: PosePreset,
    betas: [f64; 2],
    seed: u64,
    preset: Option<ViewPreset>,
) {
    let mut h = common::console_harness(
        [900.0, 560.0],
        ConsoleOptions::default(),
        ScriptedPicker::default(),
    );
    {
        let app = h.state_mut();
        app.hide_selftest_scene();
        app.body_preview()
            .expect("default body loads")
            .set(pose, betas, seed);
    }
    h.run_steps(1);
    {
        let app = h.state_mut();
        app.frame_layer(autocbct::app::body_panel::LAYER);
        if let Some(p) = preset {
            app.apply_view_preset(p);
        }
    }
    h.run_steps(2);
    h.snapshot(name);
    results.extend_harness(&mut h);
}

#[test]
fn body_screenshots() {
    if !common::gpu_available("body_screenshots") {
        return;
    }
    let mut results = egui_kittest::SnapshotResults::new();
    shoot(
        &mut results,
        "body-rest",
        PosePreset::Rest,
        [0.0, 0.0],
        1,
        None,
    );
    let poses = [
        ("sides", ArmPlacement::AtSides, 11),
        ("boards", ArmPlacement::OnArmBoards, 12),
        ("overhead", ArmPlacement::OverHead, 13),
    ];
    for (label, arms, seed) in poses {
        for (shape, betas) in [("average", [0.0, 0.0]), ("large", [-2.0, 2.0])] {
            shoot(
                &mut results,
                &format!("body-lying-{label}-{shape}"),
                PosePreset::Lying(arms),
                betas,
                seed,
                Some(ViewPreset::FromAbove),
            );
        }
    }
    results.unwrap();
}
