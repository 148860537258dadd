//! The move watch, scripted through the real console: while the C-arm moves to its target or
//! runs a scan, each new frameset's room cloud is checked against the way ahead, and the motion
//! is stopped when something comes into it (checked against the simulator's truth of the way
//! travelled), when the cameras show nothing new for the watch's horizon, or when a camera
//! stops watching. Closing the console ends the watch: it asks first, and stops the motion.

mod common;

use std::time::{Duration, Instant};

use autocbct::app::carm_panel::MoveStatus;
use autocbct::app::move_watch::BLIND_S;
use autocbct::carm::SuiteState;
use common::flow::*;
use egui_kittest::kittest::{NodeT as _, Queryable};

/// The simulator's truth for the IV pole of the cluttered room with `seed`, along the straight
/// joint-space path `from` → `to`: whether the C-arm or the table come within `margin_m`, and
/// how close they come.
fn iv_pole_truth(
    seed: u64,
) -> impl Fn(&SuiteState, &SuiteState, f64) -> autocbct::sim::truth::ObstacleHit {
    let s = autocbct::sim::Scenario::by_name_or_path("cluttered").unwrap();
    let sim = autocbct::sim::SimulatedSuite::new(s, seed).unwrap();
    move |from, to, margin_m| {
        let path = autocbct::sim::truth::path_states(from, to);
        autocbct::sim::truth::collisions_along(&sim, &path, margin_m)
            .obstacles
            .into_iter()
            .find(|o| o.name.starts_with("IV pole"))
            .expect("the IV pole's truth")
    }
}

/// The way travelled along `route` to where the C-arm stopped: the waypoints passed, then the
/// stop.
fn travelled(route: &[SuiteState], stopped: &SuiteState) -> Vec<SuiteState> {
    let ahead = autocbct::app::move_watch::remaining(route, stopped);
    let passed = route.len() - (ahead.len() - 1);
    let mut t = route[..passed].to_vec();
    t.push(stopped.clone());
    t
}

/// Steps while `running` holds, letting each frameset's check of the way ahead finish before
/// the next frameset (a check of the next 2 s takes well under the 0.25 s between framesets
/// here; under a loaded test run it may not, and the tests are about what the watch does, not
/// how fast the machine is).
fn step_with_the_watch(
    h: &mut egui_kittest::Harness<'static, autocbct::app::ConsoleApp>,
    running: impl Fn(&mut autocbct::app::ConsoleApp) -> bool,
) {
    let start = Instant::now();
    while running(h.state_mut()) {
        while h.state_mut().move_watch().running() {
            std::thread::sleep(Duration::from_millis(5));
        }
        h.step();
        assert!(
            start.elapsed() < Duration::from_secs(180),
            "timed out waiting for the stop"
        );
    }
}

/// Takes the cluttered room's IV pole out (a scenario control) and waits for a frameset
/// without it; returns the pole's equipment index.
fn take_the_iv_pole_out(
    h: &mut egui_kittest::Harness<'static, autocbct::app::ConsoleApp>,
) -> usize {
    h.get_by_label("IV pole").click();
    step_until(
        h,
        "a frameset without the pole",
        Duration::from_secs(120),
        |app| app.live().and_then(|l| l.in_sync()).is_some(),
    );
    h.state_mut()
        .live()
        .unwrap()
        .sim
        .as_ref()
        .and_then(|s| s.equipment.iter().position(|e| e.starts_with("IV pole")))
        .expect("the cluttered room has an IV pole")
}

#[test]
fn the_c_arm_stops_when_something_comes_back_into_its_way() {
    if !common::gpu_available("move_watch") || !ort_available() {
        return;
    }
    let mut results = egui_kittest::SnapshotResults::new();
    let mut h = console_on_seed("cluttered", 1000);
    wait_for_the_patient_model(&mut h, "the cluttered patient model");
    let pole = take_the_iv_pole_out(&mut h);
    h.get_by_label("Right radial artery").click();
    h.run_steps(1);
    let start = h.state_mut().carm_panel().unwrap().state();
    press_move_to_target(&mut h);
    wait_for_the_route_check(&mut h);
    let status = h.state_mut().carm_panel().unwrap().status.clone();
    assert!(
        matches!(status, MoveStatus::Moving { .. }),
        "without the pole the way is clear: {status:?}"
    );
    let route = h
        .state_mut()
        .carm_panel()
        .unwrap()
        .last_route
        .clone()
        .unwrap()
        .1;
    // Someone wheels the pole back in as the C-arm sets off (the next frameset shows it).
    h.state_mut().live().unwrap().set_equipment(pole, true);
    step_with_the_watch(&mut h, moving);
    let status = h.state_mut().carm_panel().unwrap().status.clone();
    let MoveStatus::Stopped(why) = &status else {
        panic!("the C-arm was not stopped: {status:?}");
    };
    assert!(why.contains("the way ahead"), "{why}");
    assert!(why.contains("An object"), "{why}");
    step_until(
        &mut h,
        "the C-arm to come to rest",
        Duration::from_secs(60),
        |app| !app.carm_panel().unwrap().is_moving(),
    );
    let app = h.state_mut();
    assert!(
        app.carm_panel().unwrap().refused_at().is_some(),
        "the stop shows where"
    );
    assert!(status_says(app, "The C-arm was stopped"));
    let stopped = app.carm_panel().unwrap().state();
    // The truth, with the pole in the room: the whole route meets it, the way travelled does not.
    let truth = iv_pole_truth(1000);
    assert!(
        route.windows(2).any(|w| truth(&w[0], &w[1], 0.02).hit),
        "the route meets the pole"
    );
    let mut closest = f64::INFINITY;
    for w in travelled(&route, &stopped).windows(2) {
        let p = truth(&w[0], &w[1], 0.0);
        assert!(!p.hit, "the C-arm touched the pole before it stopped");
        closest = closest.min(p.min_distance_m.unwrap_or(f64::INFINITY));
    }
    let moved_deg = start
        .carm
        .iter()
        .zip(&stopped.carm)
        .map(|(a, b)| (b - a).abs().to_degrees())
        .fold(0.0, f64::max);
    eprintln!(
        "stopped after {moved_deg:.1}° of C-arm travel, {:.1} cm from the pole at the closest (the truth measures within 10 cm), after {} checks of the way ahead; {why}",
        closest * 100.0,
        h.state_mut().move_watch().checks
    );
    h.run_steps(2);
    h.snapshot_options("flow-stopped-on-the-way", &live_console_tolerance());
    results.extend_harness(&mut h);
    results.unwrap();
}

/// Picks the head top, moves there (at 10× the simulated speed) and waits for the test run the
/// arrival starts.
fn to_the_head_top_and_its_test_run(
    h: &mut egui_kittest::Harness<'static, autocbct::app::ConsoleApp>,
) {
    h.get_by_label("Head top").click();
    h.run_steps(1);
    h.state_mut().carm_panel().unwrap().sim_speed = 10.0;
    press_move_to_target(h);
    step_until(h, "the arrival", Duration::from_secs(120), arrived);
    step_until(h, "the test run", Duration::from_secs(180), |app| {
        app.vtr_panel().outcome.is_some() && !app.vtr_panel().running()
    });
}

/// The scan run is watched as a move is: cleared by its test run without the IV pole, the head
/// spin is stopped when the pole is wheeled back into its sweep, before it reaches the pole.
#[test]
fn a_scan_stops_when_the_iv_pole_comes_back_into_its_sweep() {
    if !common::gpu_available("move_watch") || !ort_available() {
        return;
    }
    let mut results = egui_kittest::SnapshotResults::new();
    // Seed 6: the head protocol's sweep meets only the IV pole (see workflow_ui).
    let mut h = console_on_seed("cluttered", 6);
    wait_for_the_patient_model(&mut h, "the cluttered patient model");
    let pole = take_the_iv_pole_out(&mut h);
    to_the_head_top_and_its_test_run(&mut h);
    assert!(
        h.state_mut().vtr_panel().clear(),
        "clear without the pole: {:?}",
        h.state_mut().workflow_states()
    );
    h.run_steps(2);
    assert!(start_scan_enabled(&h), "Start scan is enabled");
    let sweep: Vec<SuiteState> = h
        .state_mut()
        .vtr_panel()
        .outcome
        .as_ref()
        .unwrap()
        .trajectory
        .iter()
        .map(|(_, s)| s.clone())
        .collect();
    // The spin at its own speed (8 s for 200°), and the pole wheeled back in as it starts.
    h.state_mut().carm_panel().unwrap().sim_speed = 1.0;
    h.get_by_label("Start scan").click();
    h.step();
    assert!(status_says(h.state_mut(), "Scan head-cbct-200 started"));
    h.state_mut().live().unwrap().set_equipment(pole, true);
    step_with_the_watch(&mut h, |app| {
        app.carm_panel().unwrap().watched_motion().is_some()
    });
    let status = h.state_mut().carm_panel().unwrap().status.clone();
    let MoveStatus::Stopped(why) = &status else {
        panic!("the scan was not stopped: {status:?}");
    };
    assert!(why.contains("the way ahead"), "{why}");
    step_until(
        &mut h,
        "the C-arm at rest",
        Duration::from_secs(60),
        |app| !app.carm_panel().unwrap().is_moving(),
    );
    assert!(status_says(h.state_mut(), "The scan was stopped"));
    assert_eq!(
        h.state_mut().carm_panel().unwrap().scan_progress(),
        Some(autocbct::app::carm_panel::ScanProgress::StoppedEarly)
    );
    assert!(
        h.state_mut().carm_panel().unwrap().refused_at().is_some(),
        "the stop shows where"
    );
    let stopped = h.state_mut().carm_panel().unwrap().state();
    let truth = iv_pole_truth(6);
    assert!(
        sweep.windows(2).any(|w| truth(&w[0], &w[1], 0.02).hit),
        "the sweep meets the pole"
    );
    for w in travelled(&sweep, &stopped).windows(2) {
        assert!(
            !truth(&w[0], &w[1], 0.0).hit,
            "the C-arm touched the pole before the scan stopped"
        );
    }
    let spun_deg = sweep[0]
        .carm
        .iter()
        .zip(&stopped.carm)
        .map(|(a, b)| (b - a).abs().to_degrees())
        .fold(0.0, f64::max);
    // Where along the sweep the truth first has the C-arm within 2 cm of the pole.
    let contact_deg = sweep.windows(2).find_map(|w| {
        let f = truth(&w[0], &w[1], 0.02).first_hit_s?;
        let at = autocbct::vtr::trajectory::interpolate(&w[0], &w[1], f);
        Some(
            sweep[0]
                .carm
                .iter()
                .zip(&at.carm)
                .map(|(a, b)| (b - a).abs().to_degrees())
                .fold(0.0, f64::max),
        )
    });
    let contact_deg = contact_deg.expect("the truth says where the sweep meets the pole");
    assert!(
        spun_deg < contact_deg,
        "stopped after {spun_deg:.1}°, the pole is met at {contact_deg:.1}°"
    );
    eprintln!(
        "the scan stopped after {spun_deg:.1}° of its 200°; the truth meets the pole (2 cm) at {contact_deg:.1}°; {why}"
    );
    // The pole's return made the test run due; it runs once the C-arm stands. Waited for, and
    // the source held on one frame, the screenshot does not depend on the machine's speed.
    step_until(
        &mut h,
        "the test run after the stop",
        Duration::from_secs(180),
        |app| app.vtr_panel().outcome.is_some() && !app.vtr_panel().running(),
    );
    hold_frame(&mut h, 40);
    h.run_steps(2);
    h.snapshot_options("flow-scan-stopped", &live_console_tolerance());
    results.extend_harness(&mut h);
    results.unwrap();
}

/// True while the C-arm panel says the move runs.
fn moving(app: &mut autocbct::app::ConsoleApp) -> bool {
    matches!(app.carm_panel().unwrap().status, MoveStatus::Moving { .. })
}

/// The lab-radial console with the move to the right radial artery sent (at the simulator's
/// real speed it takes longer than the watch's horizon).
fn moving_to_the_radial_artery() -> egui_kittest::Harness<'static, autocbct::app::ConsoleApp> {
    let mut h = console_on("lab-radial");
    wait_for_the_patient_model(&mut h, "the patient model");
    h.get_by_label("Right radial artery").click();
    h.run_steps(1);
    press_move_to_target(&mut h);
    wait_for_the_route_check(&mut h);
    assert!(moving(h.state_mut()), "the move was sent");
    h
}

/// Holds the source on its newest frameset: the feed freezes.
fn freeze_the_feed(h: &mut egui_kittest::Harness<'static, autocbct::app::ConsoleApp>) {
    let live = h.state_mut().live().unwrap();
    let frozen = live.latest().unwrap().frameset.index;
    live.hold_frame(frozen);
}

/// A watch that sees nothing cannot vouch for the way: the camera feed freezes (the source is
/// held on one frame) while the C-arm moves, and the motion stops once no new frameset has come
/// for the watch's horizon.
#[test]
fn a_move_stops_when_the_camera_feed_freezes() {
    if !common::gpu_available("move_watch") || !ort_available() {
        return;
    }
    let mut h = moving_to_the_radial_artery();
    freeze_the_feed(&mut h);
    let mut frames = 0;
    while moving(h.state_mut()) {
        h.step();
        frames += 1;
        assert!(frames < 40, "the C-arm kept moving on a frozen feed");
    }
    // kittest's frames are 0.25 s of the console's clock; the first may still bring the
    // frameset that was being made when the feed froze.
    let blind_frames = (BLIND_S / 0.25) as usize + 1;
    assert!(
        (blind_frames..=blind_frames + 2).contains(&frames),
        "stopped after {frames} frames of 0.25 s"
    );
    let status = h.state_mut().carm_panel().unwrap().status.clone();
    let MoveStatus::Stopped(why) = &status else {
        panic!("the C-arm was not stopped: {status:?}");
    };
    assert!(why.contains("showed nothing new"), "{why}");
    assert!(why.contains("the source is paused"), "{why}");
    assert!(status_says(h.state_mut(), "The C-arm was stopped"));
    step_until(
        &mut h,
        "the C-arm at rest",
        Duration::from_secs(60),
        |app| !app.carm_panel().unwrap().is_moving(),
    );
    assert_ne!(
        h.state_mut().carm_panel().unwrap().status,
        MoveStatus::Arrived
    );
    eprintln!("stopped {frames} frames after the feed froze: {why}");
    // Still paused, the move is held (the room cloud it would be checked against is old), and
    // says why; playing again releases it.
    let hold = h
        .state_mut()
        .carm_panel()
        .unwrap()
        .hold()
        .map(str::to_owned)
        .expect("held while the source is paused");
    assert!(hold.contains("paused") && hold.contains("Play"), "{hold}");
    h.run_steps(1);
    assert!(
        h.get_by_label("Move to target")
            .accesskit_node()
            .is_disabled()
    );
    h.state_mut().live().unwrap().play();
    h.run_steps(2);
    assert_eq!(h.state_mut().carm_panel().unwrap().hold(), None, "released");
}

/// The silence is counted in real seconds, whatever the pace of the console's frames: with
/// frames 1 s apart (a console drawing slowly), a move on a frozen feed stops after three of
/// them, where frames of 0.25 s take nine; and the pause that froze it holds the next move as
/// soon as it has lasted 2 s.
#[test]
fn the_silence_is_counted_in_real_seconds_between_the_console_s_frames() {
    if !common::gpu_available("move_watch") || !ort_available() {
        return;
    }
    let mut h = moving_to_the_radial_artery();
    freeze_the_feed(&mut h);
    let mut t = h.ctx.input(|i| i.time);
    let mut frames = 0;
    while moving(h.state_mut()) {
        t += 1.0;
        h.input_mut().time = Some(t);
        h.step();
        frames += 1;
        assert!(frames < 12, "the C-arm kept moving on a frozen feed");
    }
    // The first frame may still bring the frameset that was being made when the feed froze.
    assert!(
        (3..=4).contains(&frames),
        "stopped after {frames} frames of 1 s"
    );
    let status = h.state_mut().carm_panel().unwrap().status.clone();
    let MoveStatus::Stopped(why) = &status else {
        panic!("the C-arm was not stopped: {status:?}");
    };
    assert!(why.contains("showed nothing new"), "{why}");
    let hold = h
        .state_mut()
        .carm_panel()
        .unwrap()
        .hold()
        .map(str::to_owned);
    assert!(
        hold.as_deref().is_some_and(|h| h.contains("paused")),
        "paused for {frames} s: {hold:?}"
    );
}

/// A watch that sees less than it did cannot vouch for the way either: cam1 is knocked while
/// the C-arm moves, the calibration watch leaves it out, and the motion stops, naming it. Sent
/// again, the move goes on with the two cameras left (it began without cam1) and arrives.
#[test]
fn a_move_stops_when_a_camera_is_knocked_on_the_way() {
    if !common::gpu_available("move_watch") || !ort_available() {
        return;
    }
    let mut h = moving_to_the_radial_artery();
    h.get_by_label("Knock cam1").click();
    let mut frames = 0;
    while moving(h.state_mut()) {
        h.step();
        frames += 1;
        assert!(frames < 12, "the C-arm kept moving without cam1");
    }
    let status = h.state_mut().carm_panel().unwrap().status.clone();
    let MoveStatus::Stopped(why) = &status else {
        panic!("the C-arm was not stopped: {status:?}");
    };
    assert!(
        why.starts_with("cam1 stopped watching the way (it moved since calibration"),
        "{why}"
    );
    assert!(why.contains("press Move to target again"), "{why}");
    assert!(status_says(h.state_mut(), "The C-arm was stopped: cam1"));
    // Said once, by the watch that stopped it: the motion's own line does not repeat it.
    assert!(!status_says(
        h.state_mut(),
        "stopped before the right radial artery"
    ));
    eprintln!("stopped {frames} frames after the knock: {why}");
    step_until(
        &mut h,
        "the C-arm at rest",
        Duration::from_secs(60),
        |app| !app.carm_panel().unwrap().is_moving(),
    );
    h.run_steps(2);
    h.snapshot_options("flow-stopped-camera-lost", &live_console_tolerance());
    // Sent again: checked and watched with cam0 and cam2, which it began with.
    press_move_to_target(&mut h);
    wait_for_the_route_check(&mut h);
    assert!(
        moving(h.state_mut()),
        "the move was not sent again: {:?}",
        h.state_mut().carm_panel().unwrap().status
    );
    step_until(&mut h, "the arrival", Duration::from_secs(180), |app| {
        arrived(app) || matches!(app.carm_panel().unwrap().status, MoveStatus::Stopped(_))
    });
    assert!(
        arrived(h.state_mut()),
        "{:?}",
        h.state_mut().carm_panel().unwrap().status
    );
}

/// Closing the console ends its watch over the way: the source is not changed under the motion,
/// and a close asked for while the C-arm moves is held and the operator asked; the motion goes on, watched, while the question stands, and
/// "Stop the C-arm and quit" stops it before the console closes.
#[test]
fn closing_the_console_while_the_c_arm_moves_asks_first_and_stops_it_and_the_source_stays() {
    if !common::gpu_available("move_watch") || !ort_available() {
        return;
    }
    let mut h = moving_to_the_radial_artery();
    // Nor is the source changed under it.
    let label = h.state_mut().live().unwrap().label().to_owned();
    h.state_mut().open_source(
        autocbct::app::source::SourceSpec::Sim {
            scenario: "cluttered".into(),
            seed: 6,
        },
        true,
    );
    assert!(status_says(
        h.state_mut(),
        "The source was not changed: the C-arm is moving"
    ));
    assert_eq!(h.state_mut().live().unwrap().label(), label);
    request_close(&mut h);
    assert!(close_held(&h), "the close was not held");
    assert!(h.state_mut().is_asking_to_close());
    h.run_steps(2);
    assert!(
        moving(h.state_mut()),
        "the C-arm goes on, watched, while the question stands"
    );
    h.snapshot_options("quit-while-moving", &live_console_tolerance());
    h.get_by_label("Stop the C-arm and quit").click();
    h.step();
    assert!(!h.state_mut().is_asking_to_close());
    assert!(status_says(
        h.state_mut(),
        "The C-arm was stopped: the console was closed while it moved"
    ));
    step_until(
        &mut h,
        "the C-arm at rest",
        Duration::from_secs(60),
        |app| !app.carm_panel().unwrap().is_moving(),
    );
    // The motion, in the session's messages (and so in the event log).
    h.run_steps(1);
    assert!(status_says(
        h.state_mut(),
        "sent: the C-arm goes to the right radial artery"
    ));
    assert!(status_says(
        h.state_mut(),
        "Move 1 stopped before the right radial artery: stopped by the operator"
    ));
    assert!(
        !arrived(h.state_mut()),
        "{:?}",
        h.state_mut().carm_panel().unwrap().status
    );
    // What eframe does after the Close the dialog sent: the close goes through.
    request_close(&mut h);
    assert!(!close_held(&h), "the confirmed quit was held again");
}

/// A scan run the operator sent over the test run's warning is not stopped for what they
/// accepted: the head spin with the IV pole in its sweep (cluttered, seed 6), overridden, runs
/// to its end while the watch checks the way, since everything it meets lies in the regions the
/// test run showed.
#[test]
fn an_overridden_scan_is_not_stopped_for_the_regions_the_operator_accepted() {
    if !common::gpu_available("move_watch") || !ort_available() {
        return;
    }
    let mut h = console_on_seed("cluttered", 6);
    wait_for_the_patient_model(&mut h, "the cluttered patient model");
    to_the_head_top_and_its_test_run(&mut h);
    assert!(
        h.state_mut().vtr_panel().collision_stands(),
        "the IV pole is in the sweep"
    );
    h.state_mut().carm_panel().unwrap().sim_speed = 1.0;
    h.get_by_label("I have checked the room: override the collision warning")
        .click();
    h.run_steps(1);
    h.get_by_label("Start scan despite the warning").click();
    h.step();
    assert!(
        status_says(h.state_mut(), "OVERRIDE"),
        "{:?}",
        messages(h.state_mut())
    );
    assert!(
        h.state_mut()
            .carm_panel()
            .unwrap()
            .watched_motion()
            .is_some(),
        "the scan runs, watched"
    );
    let mut checks = 0;
    let start = Instant::now();
    while h
        .state_mut()
        .carm_panel()
        .unwrap()
        .watched_motion()
        .is_some()
    {
        while h.state_mut().move_watch().running() {
            std::thread::sleep(Duration::from_millis(5));
        }
        checks = checks.max(h.state_mut().move_watch().checks);
        h.step();
        assert!(
            start.elapsed() < Duration::from_secs(180),
            "the scan never ended"
        );
    }
    let status = h.state_mut().carm_panel().unwrap().status.clone();
    assert!(
        !matches!(status, MoveStatus::Stopped(_)),
        "the overridden scan was stopped: {status:?}"
    );
    let end = h.state_mut().carm_panel().unwrap().state();
    let propeller = h
        .state_mut()
        .carm_panel()
        .unwrap()
        .suite()
        .get(&end, "propeller")
        .unwrap()
        .to_degrees();
    assert!(
        (propeller - 100.0).abs() < 1.0,
        "the spin ended at {propeller:.1}°"
    );
    assert!(checks >= 3, "the watch checked the way {checks} times");
    h.run_steps(1);
    assert_eq!(
        h.state_mut().carm_panel().unwrap().scan_progress(),
        Some(autocbct::app::carm_panel::ScanProgress::Done)
    );
    assert!(
        status_says(h.state_mut(), "Scan head-cbct-200 done"),
        "the status bar says the spin ended"
    );
    eprintln!("the overridden spin ran to {propeller:.1}° under {checks} checks of the watch");
}
