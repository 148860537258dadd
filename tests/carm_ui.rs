//! Screenshots of both C-arms and the table in the 3D view, each at three poses.

mod common;

use autocbct::app::carm_panel::CArmPanel;
use autocbct::app::{ConsoleOptions, files::ScriptedPicker};
use autocbct::carm::BuiltinCArm;
use autocbct::carm::plan::{PlanOptions, plan};
use autocbct::carm::protocol::{self, Protocol};

fn poses(panel: &CArmPanel) -> Vec<(&'static str, Vec<(String, f64)>)> {
    let suite = panel.suite();
    let head = Protocol::by_name(&protocol::builtin_dir(), "head-cbct-200").unwrap();
    let planned = plan(
        suite,
        &suite.home(),
        nalgebra::Point3::new(0.0, 0.4, 0.05),
        &head,
        &PlanOptions::default(),
    )
    .expect("head target reachable");
    let names = suite.joint_names();
    vec![
        ("home", vec![]),
        (
            "lao60-cran20",
            vec![
                ("propeller".into(), 60f64.to_radians()),
                ("roll".into(), 20f64.to_radians()),
                ("table_height".into(), 0.8),
                ("sid".into(), 1.05),
            ],
        ),
        (
            "head-cbct-start",
            names
                .into_iter()
                .zip(suite.flatten(&planned.state))
                .collect(),
        ),
    ]
}

#[test]
fn carm_screenshots() {
    if !common::gpu_available("carm_screenshots") {
        return;
    }
    let mut results = egui_kittest::SnapshotResults::new();
    for (which, label) in [
        (BuiltinCArm::Floor, "floor"),
        (BuiltinCArm::Ceiling, "ceiling"),
    ] {
        let reference = CArmPanel::builtin(which).unwrap();
        for (pose, targets) in poses(&reference) {
            let mut h = common::console_harness(
                [960.0, 640.0],
                ConsoleOptions::default(),
                ScriptedPicker::default(),
            );
            {
                let app = h.state_mut();
                app.hide_selftest_scene();
                let mut panel = CArmPanel::builtin(which).unwrap();
                panel.sim_speed = 50.0;
                if !targets.is_empty() {
                    panel
                        .command_joints(targets.clone())
                        .expect("pose within limits");
                }
                app.set_carm(panel);
            }
            h.run_steps(12);
            {
                let app = h.state_mut();
                let panel = app.carm_panel().unwrap();
                assert!(!panel.is_moving(), "{label} {pose}: still moving");
                if let Some((_, v)) = targets.iter().find(|(n, _)| n == "propeller") {
                    let s = panel.state();
                    let got = panel.suite().get(&s, "propeller").unwrap();
                    assert!(
                        (got - v).abs() < 1e-6,
                        "{label} {pose}: propeller {got} != {v}"
                    );
                }
                app.frame_equipment();
            }
            h.run_steps(1);
            h.snapshot(format!("carm-{label}-{pose}"));
            results.extend_harness(&mut h);
        }
    }
    results.unwrap();
}
