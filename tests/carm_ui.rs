//! Screenshots of both C-arms and the table in the 3D view, each at three poses; and the
//! console driving an external controller (`autocbct carm-sim` in a child process) over the
//! link protocol, to the target and through the loss of the link; and a controller that
//! refuses the stop when the console is closed under a motion.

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

/// The integration engineer's path: the console on the simulated suite connects to an external
/// controller at its start (`--controller`), the move to the radial artery goes over the link and
/// arrives where the controller reports it, and when the controller dies the console says the
/// link is lost and refuses to send the next move; another controller, connected under
/// Controller link, takes the move. Each step is in the session's messages.
#[test]
fn the_console_drives_an_external_controller_and_says_when_its_link_is_lost() {
    use common::flow::*;
    use egui_kittest::kittest::{NodeT as _, Queryable as _};
    use std::time::Duration;
    if !common::gpu_available("controller") || !ort_available() {
        return;
    }
    let server = common::carm_sim::start_server("s3cret", 10.0);
    // Connected at the start, as `--controller` does.
    let options = autocbct::app::ConsoleOptions {
        controller: Some((server.addr.clone(), "s3cret".into())),
        ..sim_options("lab-radial", own_seed("lab-radial"))
    };
    let mut h = common::console_harness([1400.0, 900.0], options, ScriptedPicker::default());
    wait_for_the_patient_model(&mut h, "the patient model");
    let addr = server.addr.clone();
    step_until(&mut h, "the connection", Duration::from_secs(30), |app| {
        status_says(app, &format!("Connected to controller at {addr}"))
    });
    h.get_by_label("Controller link").click();
    h.run_steps(2);
    assert!(status_says(
        h.state_mut(),
        "the C-arm and the table now move by it"
    ));
    h.get_by_label("Right radial artery").click();
    h.run_steps(2);
    // The cameras show the simulated suite, not the controller's room: the move is held, and
    // nothing is sent, until the operator confirms its room is clear.
    let held = h
        .state_mut()
        .carm_panel()
        .unwrap()
        .hold()
        .map(str::to_owned);
    assert!(
        held.as_deref().is_some_and(|w| w.contains(&format!(
            "the cameras show the simulated suite: lab-radial (seed {}), not the room of the controller at {addr}",
            own_seed("lab-radial")
        ))),
        "{held:?}"
    );
    assert!(
        h.get_by_label("Move to target")
            .accesskit_node()
            .is_disabled()
    );
    hold_frame(&mut h, 20);
    h.run_steps(2);
    h.snapshot_options("controller-room-unconfirmed", &live_console_tolerance());
    h.state_mut().live().expect("a live source").play();
    h.state_mut().move_to_target();
    h.run_steps(2);
    assert!(
        !controller_state(&server.addr).moving,
        "a held move was sent"
    );
    confirm_the_room(&mut h, &addr);
    press_move_to_target(&mut h);
    wait_for_the_route_check(&mut h);
    assert!(
        status_says(
            h.state_mut(),
            "sent: the C-arm goes to the right radial artery"
        ),
        "{:?}",
        h.state_mut().carm_panel().unwrap().status
    );
    step_until(&mut h, "the arrival", Duration::from_secs(120), |app| {
        arrived(app)
            || matches!(
                app.carm_panel().unwrap().status,
                autocbct::app::carm_panel::MoveStatus::Stopped(_)
            )
    });
    assert!(
        arrived(h.state_mut()),
        "{:?}",
        h.state_mut().carm_panel().unwrap().status
    );
    // Where the controller says the C-arm is, a second client asks it directly.
    let reported = controller_state(&server.addr).positions;
    let console = h.state_mut().carm_panel().unwrap().state();
    let flat = h
        .state_mut()
        .carm_panel()
        .unwrap()
        .suite()
        .flatten(&console);
    assert_eq!(reported.len(), flat.len());
    for (r, c) in reported.iter().zip(&flat) {
        assert!(
            (r - c).abs() < 1e-6,
            "controller {reported:?}, console {flat:?}"
        );
    }
    // The controller dies: the loss is said, and the next move is not sent.
    drop(server);
    step_until(&mut h, "the link's loss", Duration::from_secs(30), |app| {
        status_says(app, "Controller link lost: ")
    });
    assert!(status_says(
        h.state_mut(),
        "the C-arm can neither be moved nor stopped from the console"
    ));
    h.get_by_label("Head top").click();
    h.run_steps(1);
    press_move_to_target(&mut h);
    wait_for_the_route_check(&mut h);
    let status = h.state_mut().carm_panel().unwrap().status.clone();
    assert!(
        !matches!(status, autocbct::app::carm_panel::MoveStatus::Moving { .. }),
        "a move went to a dead controller: {status:?}"
    );
    assert!(status_says(
        h.state_mut(),
        "The move to the head top was refused"
    ));
    // Held on one frame for the screenshot: how many frames ran by now depends on the machine
    // (the controller moves in real time), and each frame's noise changes the cloud and tiles.
    hold_frame(&mut h, 40);
    h.run_steps(2);
    h.snapshot_options("controller-link-lost", &live_console_tolerance());
    h.state_mut().live().expect("a live source").play();
    // Another controller, connected from the panel (its C-arm at home): the move to the radial
    // artery goes over the new link.
    let server = common::carm_sim::start_server("other", 10.0);
    h.state_mut()
        .carm_panel()
        .unwrap()
        .set_controller_link(&server.addr, "other");
    h.get_by_label("Connect").click();
    let addr = server.addr.clone();
    step_until(
        &mut h,
        "the new connection",
        Duration::from_secs(30),
        |app| status_says(app, &format!("Connected to controller at {addr}")),
    );
    h.get_by_label("Right radial artery").click();
    h.run_steps(1);
    // A new link: its room is confirmed anew.
    assert!(
        h.state_mut()
            .carm_panel()
            .unwrap()
            .unconfirmed_room()
            .is_some()
    );
    confirm_the_room(&mut h, &addr);
    // The C-arm jumped to the new controller's home: the move waits for the cameras to see it
    // there, and a route checked while the patient model still settles on the new view is
    // dropped when the target follows the model (pressed again, as the operator would).
    let mut presses = 0;
    while !matches!(
        h.state_mut().carm_panel().unwrap().status,
        autocbct::app::carm_panel::MoveStatus::Moving { .. }
            | autocbct::app::carm_panel::MoveStatus::Arrived
    ) {
        presses += 1;
        assert!(presses <= 5, "the move over the new link was never sent");
        let start = std::time::Instant::now();
        while h
            .get_by_label("Move to target")
            .accesskit_node()
            .is_disabled()
        {
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "Move to target stayed disabled"
            );
            h.step();
        }
        press_move_to_target(&mut h);
        wait_for_the_route_check(&mut h);
    }
    step_until(
        &mut h,
        "the arrival over the new link",
        Duration::from_secs(120),
        |app| {
            arrived(app)
                || matches!(
                    app.carm_panel().unwrap().status,
                    autocbct::app::carm_panel::MoveStatus::Stopped(_)
                        | autocbct::app::carm_panel::MoveStatus::Refused(_)
                )
        },
    );
    let arrivals = h
        .state_mut()
        .status()
        .messages()
        .iter()
        .filter(|m| {
            m.text
                .ends_with("arrived: the isocenter is on the right radial artery")
        })
        .count();
    assert_eq!(
        arrivals,
        2,
        "{:?}",
        h.state_mut().carm_panel().unwrap().status
    );
    // A simulated source brings its own C-arm: the link is closed, and said to be.
    h.state_mut().open_source(
        autocbct::app::source::SourceSpec::Sim {
            scenario: "lab-head".into(),
            seed: 1,
        },
        true,
    );
    assert!(status_says(
        h.state_mut(),
        &format!("The link to the controller at {addr} was closed")
    ));
    assert!(h.state_mut().carm_panel().unwrap().controller().is_none());
}

/// A proxy in front of a controller that answers every `stop` itself with the error
/// `internal` and does not pass it on (a controller that has failed, or refuses the stop);
/// everything else goes through as it is. Its address.
fn refusing_stops(upstream: &str) -> String {
    use common::proxy::Rule;
    common::proxy::start(upstream, |msg| {
        if msg["type"] == "stop" {
            Rule::Answer(serde_json::json!({
                "v": 1, "type": "error", "id": msg["id"], "code": "internal",
                "message": "the controller failed: the stop cannot be executed",
            }))
        } else {
            Rule::Forward
        }
    })
}

/// Closing the console while the C-arm moves, with a controller that refuses the stop: the
/// console does not quit, keeps watching, and says why in the dialog and the messages.
#[test]
fn when_the_controller_refuses_the_stop_the_console_stays_open_and_says_so() {
    use common::flow::*;
    use egui_kittest::kittest::Queryable as _;
    use std::time::Duration;
    if !common::gpu_available("controller") || !ort_available() {
        return;
    }
    // At a twentieth of real speed, so that the move outlasts the console's slow test frames
    // (the move to the wrist takes a few seconds at real speed).
    let server = common::carm_sim::start_server("s3cret", 0.05);
    let proxy = refusing_stops(&server.addr);
    let options = autocbct::app::ConsoleOptions {
        controller: Some((proxy.clone(), "s3cret".into())),
        ..sim_options("lab-radial", own_seed("lab-radial"))
    };
    let mut h = common::console_harness([1400.0, 900.0], options, ScriptedPicker::default());
    wait_for_the_patient_model(&mut h, "the patient model");
    step_until(&mut h, "the connection", Duration::from_secs(30), |app| {
        status_says(app, &format!("Connected to controller at {proxy}"))
    });
    confirm_the_room(&mut h, &proxy);
    h.get_by_label("Right radial artery").click();
    h.run_steps(1);
    press_move_to_target(&mut h);
    wait_for_the_route_check(&mut h);
    assert!(
        h.state_mut().carm_panel().unwrap().is_moving(),
        "the move was sent: {:?}",
        h.state_mut().carm_panel().unwrap().status
    );
    request_close(&mut h);
    assert!(close_held(&h), "the close was not held");
    assert!(h.state_mut().is_asking_to_close());
    h.run_steps(2);
    h.get_by_label("Stop the C-arm and quit").click();
    h.run_steps(2);
    assert!(
        h.state_mut().is_asking_to_close(),
        "the dialog stays when the stop is refused"
    );
    assert_eq!(
        h.query_all_by_label_contains("stop was not accepted")
            .count(),
        2,
        "the dialog says why, and so does the status bar"
    );
    assert!(
        status_says(h.state_mut(), "The C-arm's stop was not accepted ("),
        "{:?}",
        messages(h.state_mut())
    );
    assert!(
        status_says(h.state_mut(), "the stop cannot be executed"),
        "the controller's reason is in the message"
    );
    // The controller's own word: the motion goes on, and the console still watches it.
    let state = controller_state(&server.addr);
    assert!(
        state.moving,
        "the stop never reached the controller: {state:?}"
    );
    assert!(h.state_mut().carm_panel().unwrap().is_moving());
    request_close(&mut h);
    assert!(close_held(&h), "a second close is held too");
}

/// Ticks, under the move's hold, that the room of the controller at `addr` is clear (the
/// cameras show lab-radial at its own seed); the console logs it and lifts the hold.
fn confirm_the_room(h: &mut egui_kittest::Harness<'static, autocbct::app::ConsoleApp>, addr: &str) {
    use common::flow::*;
    use egui_kittest::kittest::Queryable as _;
    h.get_by_label(&format!(
        "The room of the controller at {addr} is clear (a test bench)"
    ))
    .click();
    h.run_steps(2);
    let said = format!("Confirmed by the operator: the room of the controller at {addr} is clear");
    assert!(
        status_says(h.state_mut(), &said),
        "{said}: {:?}",
        h.state_mut()
            .status()
            .messages()
            .iter()
            .rev()
            .take(4)
            .map(|m| m.text.clone())
            .collect::<Vec<_>>()
    );
    assert_eq!(h.state_mut().carm_panel().unwrap().unconfirmed_room(), None);
}

/// The controller's state as a second client sees it, asking it directly.
fn controller_state(addr: &str) -> autocbct::carm::driver::CArmState {
    use autocbct::carm::driver::CArmDriver as _;
    use std::time::{Duration, Instant};
    let probe =
        autocbct::carm::driver::client::TcpLink::connect(addr, "s3cret", Duration::from_secs(5))
            .unwrap();
    let start = Instant::now();
    while probe.state().seq == 0 {
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "no state from the controller"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    probe.state()
}
