//! The operator's whole workflow, scripted through the real console by its labels: the default
//! scenario's patient model, "Right radial artery" on the body map, "Move to target", the
//! arrival, the virtual test run, "Start scan"; then a cluttered room where a collision holds
//! the scan until the obstacle is taken out. A screenshot of every step goes to `screenshots/`.

mod common;

use common::flow::*;

use std::time::{Duration, Instant};

use autocbct::app::ConsoleApp;
use autocbct::app::carm_panel::MoveStatus;
use autocbct::app::source::SourceSpec;
use autocbct::app::workflow::StepState;
use autocbct::app::{ConsoleOptions, files::ScriptedPicker};
use egui_kittest::Harness;
use egui_kittest::kittest::{NodeT as _, Queryable};

/// Ticks `confirmation`, checks that Start scan is then enabled, starts the scan, and returns
/// the status log's messages.
fn confirm_and_start_the_scan(
    h: &mut Harness<'static, ConsoleApp>,
    confirmation: &str,
) -> Vec<String> {
    // A source held for a screenshot plays again: the scan needs the cameras.
    h.state_mut().live().unwrap().play();
    h.get_by_label(confirmation).click();
    h.run_steps(2);
    assert!(start_scan_enabled(h), "confirmed, Start scan is enabled");
    h.get_by_label("Start scan").click();
    h.run_steps(2);
    messages(h.state_mut())
}

/// The console on the default scenario (lab-radial, its own seed), the pipeline inline.
fn lab_radial_console() -> Harness<'static, ConsoleApp> {
    console_on("lab-radial")
}

/// The console on lab-radial with the patient sliding `by_m` (across, along the table) from
/// `at_s` over 1 s; the scenario file goes to `dir`.
fn lab_radial_with_a_slide(
    dir: &tempfile::TempDir,
    at_s: f64,
    by_m: [f64; 2],
) -> Harness<'static, ConsoleApp> {
    lab_radial_with_a_slide_over(dir, at_s, 1.0, by_m)
}

/// The same, the slide taking `over_s`.
fn lab_radial_with_a_slide_over(
    dir: &tempfile::TempDir,
    at_s: f64,
    over_s: f64,
    by_m: [f64; 2],
) -> Harness<'static, ConsoleApp> {
    let mut scenario = autocbct::sim::Scenario::by_name_or_path("lab-radial").unwrap();
    scenario.patient.shift = Some(autocbct::sim::scenario::PatientShift { at_s, over_s, by_m });
    let path = dir.path().join("lab-radial-slide.toml");
    std::fs::write(&path, toml::to_string(&scenario).unwrap()).unwrap();
    console_on(&path.display().to_string())
}

#[test]
fn from_the_default_scenario_to_ready_to_scan_and_a_collision_that_holds_the_scan() {
    if !common::gpu_available("workflow") || !ort_available() {
        return;
    }
    let tolerant = live_console_tolerance();
    // The cluttered room's cloud (about 62 000 points, staff and equipment) changes in some
    // 150 000 pixels from one frame to the next, and which frame is on screen depends on how
    // long the background test run took (frame 14 or 15 here).
    let cluttered = egui_kittest::SnapshotOptions::new().max_failed_pixels(250_000);
    let mut results = egui_kittest::SnapshotResults::new();
    let mut h = lab_radial_console();
    // 1. The default scenario loads and the patient model appears.
    let t0 = Instant::now();
    wait_for_the_patient_model(&mut h, "the patient model");
    let patient_s = t0.elapsed().as_secs_f64();
    h.state_mut().frame_equipment();
    h.run_steps(2);
    h.snapshot_options("flow-1-patient-model", &tolerant);
    results.extend_harness(&mut h);

    // 2. "Right radial artery" on the body map.
    h.get_by_label("Right radial artery").click();
    h.run_steps(2);
    {
        let app = h.state_mut();
        let c = app.carm_panel().unwrap();
        let t = c.target().expect("a target");
        assert!(t.label.starts_with("Right radial artery"), "{}", t.label);
        assert_eq!(c.protocol, "wrist-dsa");
        // Simulated time runs 10 times faster than the wall clock in this test.
        c.sim_speed = 10.0;
    }
    h.snapshot_options("flow-2-target-picked", &tolerant);
    results.extend_harness(&mut h);

    // 3. "Move to target"; 4. the C-arm arrives.
    press_move_to_target(&mut h);
    step_until(&mut h, "the arrival", Duration::from_secs(120), arrived);
    let moved_s = h.state_mut().carm_panel().unwrap().moved_s;
    h.run_steps(1);
    h.snapshot_options("flow-3-arrived", &tolerant);
    results.extend_harness(&mut h);

    // 5. The virtual test run runs on arrival.
    step_until(
        &mut h,
        "the virtual test run",
        Duration::from_secs(180),
        |app| app.vtr_panel().outcome.is_some() && !app.vtr_panel().running(),
    );
    let (vtr_ms, clear) = {
        let v = h.state_mut().vtr_panel();
        (v.outcome.as_ref().unwrap().compute_ms, v.clear())
    };
    assert!(
        clear,
        "the default scenario's test run is clear: {:?}",
        h.state_mut().workflow_states()
    );
    h.run_steps(2);
    assert!(
        start_scan_enabled(&h),
        "Start scan is enabled after a clear run"
    );
    assert_eq!(h.state_mut().workflow_states().0[4], StepState::Done);
    hold_frame(&mut h, 40);
    h.run_steps(2);
    h.snapshot_options("flow-4-test-run-clear", &tolerant);
    results.extend_harness(&mut h);
    h.get_by_label("Start scan").click();
    h.run_steps(2);
    let its = h.state_mut().interactions();
    // Simulated time to "Ready to scan": the first patient model (wall clock), the motion
    // (simulated) and the test run (wall clock of its computation).
    let art = patient_s + moved_s + vtr_ms / 1000.0;
    eprintln!(
        "ArT {art:.1} s (patient model {patient_s:.1} s, motion {moved_s:.1} s simulated, test run {vtr_ms:.0} ms); ITs {its} (pick, move, start scan)"
    );
    assert!(art < 25.0, "ArT {art:.1} s");
    assert!(its <= 3, "{its} interactions");
    assert!(
        status_says(h.state_mut(), "Scan wrist-dsa started"),
        "the scan was sent"
    );
    h.snapshot_options("flow-5-scan-started", &tolerant);
    results.extend_harness(&mut h);
    // The source is not changed under a running scan (the console refuses): its end first.
    step_until(
        &mut h,
        "the end of the scan",
        Duration::from_secs(120),
        |app| !app.carm_panel().unwrap().is_moving(),
    );

    // 6. The cluttered room: a collision is listed and "Start scan" is held.
    // Seed 6 places the patient so that the head protocol's sweep meets only the IV pole (the
    // scenario's own seed puts the C-arm within the margin of the patient's arm on the way in,
    // and the move is refused: see the note in the README).
    h.state_mut().open_source(
        SourceSpec::Sim {
            scenario: "cluttered".into(),
            seed: 6,
        },
        true,
    );
    wait_for_the_patient_model(&mut h, "the cluttered patient model");
    h.get_by_label("Head top").click();
    h.run_steps(1);
    h.state_mut().carm_panel().unwrap().sim_speed = 10.0;
    press_move_to_target(&mut h);
    step_until(
        &mut h,
        "the arrival in the cluttered room",
        Duration::from_secs(120),
        arrived,
    );
    step_until(
        &mut h,
        "the cluttered test run",
        Duration::from_secs(180),
        |app| app.vtr_panel().outcome.is_some() && !app.vtr_panel().running(),
    );
    assert!(
        h.state_mut().vtr_panel().collision_stands(),
        "the IV pole is in the sweep"
    );
    h.run_steps(2);
    assert!(
        !start_scan_enabled(&h),
        "Start scan is held while a collision stands"
    );
    let red = h
        .state_mut()
        .scene()
        .get(autocbct::app::vtr_panel::COLLISION_LAYER)
        .map_or(0, |l| l.geometry.element_count());
    assert!(red > 0, "the collision regions are drawn in red");
    h.state_mut().frame_equipment();
    h.run_steps(2);
    h.snapshot_options("flow-6-collision-holds-the-scan", &cluttered);
    results.extend_harness(&mut h);

    // 7. The IV pole is taken out (a scenario control); 8. the test runs again, clear.
    h.get_by_label("IV pole").click();
    let runs = h.state_mut().vtr_panel().runs;
    step_until(
        &mut h,
        "the second test run",
        Duration::from_secs(180),
        |app| app.vtr_panel().runs > runs && !app.vtr_panel().running(),
    );
    assert!(
        h.state_mut().vtr_panel().clear(),
        "clear without the IV pole: {:?}",
        h.state_mut().workflow_states()
    );
    h.run_steps(2);
    assert!(start_scan_enabled(&h), "Start scan is enabled again");
    h.snapshot_options("flow-7-obstacle-removed-clear", &cluttered);
    results.extend_harness(&mut h);
    results.unwrap();
}

#[test]
fn a_test_run_without_a_moved_camera_says_so_and_the_scan_waits_for_a_confirmation() {
    use autocbct::calib::watch::Verdict;
    if !common::gpu_available("workflow-camera-left-out") || !ort_available() {
        return;
    }
    let tolerant = live_console_tolerance();
    let mut h = lab_radial_console();
    wait_for_the_patient_model(&mut h, "the patient model");
    // cam1 is knocked, and caught.
    h.get_by_label("Knock cam1").click();
    step_until(&mut h, "the knock caught", Duration::from_secs(60), |app| {
        app.live()
            .and_then(|l| l.latest().cloned())
            .is_some_and(|s| {
                s.camera_checks
                    .iter()
                    .any(|c| c.camera == "cam1" && c.verdict == Verdict::Moved)
            })
    });
    move_to_the_radial_artery(&mut h);
    {
        let v = h.state_mut().vtr_panel();
        let o = v.outcome.as_ref().unwrap();
        assert_eq!(o.cameras_left_out, ["cam1"]);
        assert!(v.clear(), "the room is clear from the two other cameras");
    }
    h.run_steps(2);
    assert!(
        h.query_by_label_contains("Checked without cam1").is_some(),
        "the test-run panel says which camera it lacked"
    );
    assert!(
        !start_scan_enabled(&h),
        "a clear run without a camera does not enable Start scan by itself"
    );
    h.state_mut().frame_equipment();
    // The room cloud's sensor noise changes some 150 000 pixels from one frameset to the next:
    // the cloud is hidden and the source held on one frame, so the snapshot compares the
    // panels, the tiles and the models.
    h.state_mut()
        .set_layer_visible(autocbct::app::live::CLOUD_LAYER, false);
    hold_frame(&mut h, 40);
    h.run_steps(2);
    h.snapshot_options("vtr-camera-left-out", &tolerant);
    let messages = confirm_and_start_the_scan(
        &mut h,
        "I have checked what the left-out camera sees: the scan may start",
    );
    assert!(
        messages
            .iter()
            .any(|m| m.contains("CONFIRMED") && m.contains("cam1")),
        "the confirmation is logged: {messages:?}"
    );
    assert!(
        messages
            .iter()
            .any(|m| m.contains("Scan wrist-dsa started")),
        "the scan was sent: {messages:?}"
    );
}

/// A clear test run made while the triangulation doubted a camera (its tile warned, the marker
/// watch had not caught it): the panel names the camera and why, and Start scan waits for the
/// operator's confirmation. A real run on the lab-radial room cloud.
#[test]
fn a_clear_run_with_a_camera_in_doubt_waits_for_a_confirmation() {
    use autocbct::app::vtr_panel::VtrPanel;
    use autocbct::cloud::fuse::{FuseOptions, fuse};
    let scenario = autocbct::sim::Scenario::by_name_or_path("lab-radial").unwrap();
    let seed = scenario.seed;
    let sim = autocbct::sim::SimulatedSuite::new(scenario, seed).unwrap();
    let (fs, _) = sim.frame(0, &sim.initial_state);
    let pairs: Vec<_> = fs.views.iter().zip(&sim.cameras).collect();
    let cloud = fuse(&pairs, &FuseOptions::for_collision_checks());
    let protocol = autocbct::carm::protocol::Protocol::by_name(
        &autocbct::carm::protocol::builtin_dir(),
        "wrist-dsa",
    )
    .unwrap();
    let mut panel = VtrPanel::default();
    panel.start(
        std::sync::Arc::new(cloud),
        sim.suite.clone(),
        sim.initial_state.clone(),
        protocol,
        Vec::new(),
        vec![("cam2".to_owned(), 0.93)],
    );
    let mut scene = autocbct::render3d::Scene::new();
    let t0 = Instant::now();
    while !panel.poll(&mut scene) {
        assert!(t0.elapsed() < Duration::from_secs(120), "the run finishes");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        panel.clear(),
        "{:?}",
        panel.outcome.as_ref().map(|o| &o.result.verdict)
    );
    assert!(
        panel.partial(),
        "a camera in doubt makes the clear run partial"
    );
    // No rendering: the panel's widgets are read through accesskit.
    let mut h = Harness::builder()
        .with_size(egui::vec2(360.0, 320.0))
        .build_ui_state(
            |ui, panel: &mut VtrPanel| {
                panel.ui(ui, true);
            },
            panel,
        );
    h.run_steps(2);
    assert!(
        h.query_by_label_contains("Checked with cam2 (left out of 93 % of its joints)")
            .is_some(),
        "the panel names the camera in doubt"
    );
    let enabled =
        |h: &Harness<'_, VtrPanel>| !h.get_by_label("Start scan").accesskit_node().is_disabled();
    assert!(!enabled(&h), "Start scan waits for the confirmation");
    h.get_by_label("I have checked the camera in doubt: the scan may start")
        .click();
    h.run_steps(2);
    assert!(enabled(&h), "confirmed, Start scan is enabled");
}

/// A room without calibration markers and cam1 knocked by 5°: nothing checks its calibration
/// but the triangulation, which keeps leaving it out. Its tile warns, the test run names it, and
/// the scan waits for the operator's confirmation, which is logged.
#[test]
fn in_a_room_without_markers_a_knocked_camera_is_doubted_and_the_scan_waits() {
    use autocbct::app::camera_use::doubted;
    if !common::gpu_available("workflow-no-markers") || !ort_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let base =
        std::fs::read_to_string(autocbct::doctor::assets_dir().join("scenarios/lab-radial.toml"))
            .unwrap();
    let path = dir.path().join("lab-radial-no-markers.toml");
    std::fs::write(&path, format!("markers = false\n{base}")).unwrap();
    let scenario = path.to_string_lossy().into_owned();
    let seed = autocbct::sim::Scenario::by_name_or_path(&scenario)
        .unwrap()
        .seed;
    let options = ConsoleOptions {
        source: Some(SourceSpec::Sim { scenario, seed }),
        inline_pipeline: true,
        ..Default::default()
    };
    let mut h = common::console_harness([1400.0, 900.0], options, ScriptedPicker::default());
    wait_for_the_patient_model(&mut h, "the patient model");
    // At the target first: with cam1 misplaced, its points would block the move itself.
    move_to_the_radial_artery(&mut h);
    assert!(
        h.state_mut()
            .vtr_panel()
            .outcome
            .as_ref()
            .unwrap()
            .cameras_doubted
            .is_empty(),
        "before the knock no camera is in doubt"
    );
    h.state_mut().live().unwrap().nudge_camera(1, 5.0);
    let in_doubt = |app: &mut ConsoleApp| -> Vec<String> {
        app.live()
            .and_then(|l| l.latest().cloned())
            .and_then(|s| s.patient.clone())
            .map(|p| doubted(&p.camera_use).into_iter().map(|(n, _)| n).collect())
            .unwrap_or_default()
    };
    step_until(&mut h, "cam1 in doubt", Duration::from_secs(120), |app| {
        !in_doubt(app).is_empty()
    });
    assert_eq!(in_doubt(h.state_mut()), ["cam1"]);
    let runs = h.state_mut().vtr_panel().runs;
    h.get_by_label("Run test again").click();
    step_until(
        &mut h,
        "the virtual test run after the knock",
        Duration::from_secs(180),
        |app| app.vtr_panel().runs > runs && !app.vtr_panel().running(),
    );
    let clear = {
        let v = h.state_mut().vtr_panel();
        let o = v.outcome.as_ref().unwrap();
        assert!(
            o.cameras_left_out.is_empty(),
            "no marker watch, nothing left out"
        );
        let names: Vec<&str> = o.cameras_doubted.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["cam1"]);
        v.clear()
    };
    h.run_steps(2);
    assert!(
        h.query_by_label_contains("Checked with cam1").is_some(),
        "the test-run panel names the camera in doubt"
    );
    assert!(!start_scan_enabled(&h), "Start scan waits");
    println!("the run with cam1 knocked by 5° is clear: {clear}");
    if clear {
        let messages = confirm_and_start_the_scan(
            &mut h,
            "I have checked the camera in doubt: the scan may start",
        );
        assert!(
            messages
                .iter()
                .any(|m| m.contains("CONFIRMED") && m.contains("cam1 in doubt")),
            "the confirmation is logged: {messages:?}"
        );
    }
}

/// The isocenter's X–Y distance from the right radial artery's truth in the newest snapshot
/// made at the C-arm's and table's current pose, cm.
fn isocenter_off_the_radial_artery_cm(app: &mut ConsoleApp) -> Option<f64> {
    let truth = app.live()?.in_sync()?.truth.clone()?;
    let t = truth.rois.get("radial_artery_right")?;
    let iso = app.carm_panel()?.isocenter()?;
    Some(100.0 * (iso.x - t[0]).hypot(iso.y - t[1]))
}

/// Presses "Move to target", waits for the arrival and a frameset made there, and checks that
/// the isocenter is within 3 cm of the right radial artery's truth (X–Y).
fn move_and_arrive_on_the_radial_artery(h: &mut Harness<'static, ConsoleApp>) {
    // A source held for a screenshot plays again: the move needs the cameras.
    h.state_mut().live().unwrap().play();
    press_move_to_target(h);
    step_until(h, "the arrival", Duration::from_secs(120), arrived);
    step_until(
        h,
        "a frameset at the arrival",
        Duration::from_secs(60),
        |app| isocenter_off_the_radial_artery_cm(app).is_some(),
    );
    let off = isocenter_off_the_radial_artery_cm(h.state_mut()).unwrap();
    eprintln!("arrived {off:.2} cm from the radial artery");
    assert!(
        off < 3.0,
        "the isocenter is {off:.2} cm off the radial artery"
    );
}

/// Moves one table joint by `by_m` by hand (service use) and waits until it is still.
fn move_the_table_by_hand(h: &mut Harness<'static, ConsoleApp>, joint: &str, by_m: f64) {
    {
        let c = h.state_mut().carm_panel().unwrap();
        let v = c.suite().get(&c.state(), joint).unwrap();
        c.command_joints(vec![(joint.into(), v + by_m)])
            .expect("the table move is sent");
    }
    h.run_steps(1);
    step_until(h, "the table to stop", Duration::from_secs(60), |app| {
        !app.carm_panel().unwrap().is_moving()
    });
}

/// The move is checked before it is sent, but the room can change while it runs. On the
/// cluttered room (seed 1000) the IV pole is taken out, and the move to the right radial artery
/// is clear and sent; then the pole is wheeled back in. The truth has the C-arm's route meet the
/// pole 39 % of the way along. The console's watch sees it on the way ahead and stops the
/// C-arm, says why, and shows where; the truth of the way the C-arm travelled has it clear of
/// the pole.
/// A collision hook that holds every check until the test opens its gate, then lets it pass.
#[derive(Default)]
struct GatedHook {
    open: std::sync::Mutex<bool>,
    opened: std::sync::Condvar,
}

impl GatedHook {
    fn open(&self) {
        *self.open.lock().unwrap() = true;
        self.opened.notify_all();
    }
}

impl autocbct::carm::driver::CollisionHook for GatedHook {
    fn check_path(&self, _from: &[f64], _to: &[f64]) -> Result<(), String> {
        let open = self.open.lock().unwrap();
        let (open, _) = self
            .opened
            .wait_timeout_while(open, Duration::from_secs(120), |o| !*o)
            .unwrap();
        if *open {
            Ok(())
        } else {
            Err("the test never opened the gate".into())
        }
    }
}

/// Presses Stop while a route check is held at `gate`, then lets the check pass: the move was
/// dropped before it was sent, nothing is checked or moves any more, and the C-arm and the
/// table stand at `start`.
fn stop_then_let_the_check_pass(
    h: &mut egui_kittest::Harness<'static, ConsoleApp>,
    gate: &GatedHook,
    start: &autocbct::carm::SuiteState,
) {
    h.get_by_label("Stop").click();
    h.run_steps(1);
    gate.open();
    h.run_steps(5);
    std::thread::sleep(Duration::from_millis(200));
    h.run_steps(5);
    let c = h.state_mut().carm_panel().unwrap();
    assert!(
        matches!(&c.status, MoveStatus::Stopped(why) if why.contains("before the move was sent")),
        "{:?}",
        c.status
    );
    assert!(!c.is_checking() && !c.is_moving());
    assert_eq!(
        &c.state(),
        start,
        "the C-arm and the table stayed where they were"
    );
}

/// A collision hook that refuses the first path it is given (the planned way), with where it
/// would meet the room, and holds every later one (the other ways) at its gate.
#[derive(Default)]
struct RefusesThePlannedWay {
    checks: std::sync::atomic::AtomicUsize,
    gate: GatedHook,
}

impl RefusesThePlannedWay {
    /// One check: the first refused, the later ones held at the gate.
    fn check(&self, waypoints: &[Vec<f64>]) -> Result<(), autocbct::carm::driver::Refusal> {
        use autocbct::carm::driver::CollisionHook as _;
        let k = self
            .checks
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        if k == 0 {
            return Err(common::hooks::refusal("An object is in the way"));
        }
        let (from, to) = (&waypoints[0], &waypoints[waypoints.len() - 1]);
        self.gate
            .check_path(from, to)
            .map_err(autocbct::carm::driver::Refusal::because)
    }
}

/// Holds the source on its newest frameset and takes the live console's snapshot `name`.
fn snapshot_held(
    h: &mut Harness<'static, ConsoleApp>,
    results: &mut egui_kittest::SnapshotResults,
    name: &str,
) {
    let index = h
        .state_mut()
        .live()
        .and_then(|l| l.latest())
        .map(|s| s.frameset.index)
        .expect("a frameset shown");
    hold_frame(h, index);
    h.run_steps(2);
    h.snapshot_options(name, &live_console_tolerance());
    results.extend_harness(h);
}

/// "Move to target" checks the route on a background thread: meanwhile the console keeps
/// drawing the cameras and says the route is being checked, nothing moves, and Stop drops the
/// move before it is sent. When the room refuses the planned way, it says how far its search
/// for another way has come, and Stop drops that too, even if the way then clears. Pressed
/// again, the move goes once the check passes.
#[test]
fn while_the_route_is_checked_the_console_runs_on_and_stop_drops_the_move() {
    if !common::gpu_available("workflow") || !ort_available() {
        return;
    }
    let mut results = egui_kittest::SnapshotResults::new();
    let mut h = lab_radial_console();
    wait_for_the_patient_model(&mut h, "the patient model");
    h.get_by_label("Right radial artery").click();
    h.run_steps(1);
    let gate = std::sync::Arc::new(GatedHook::default());
    let start = {
        let c = h.state_mut().carm_panel().unwrap();
        c.sim_speed = 10.0;
        c.set_collision_hook(Some(gate.clone()));
        c.state()
    };
    let frameset = |app: &mut ConsoleApp| {
        app.live()
            .and_then(|l| l.latest())
            .map(|s| s.frameset.index)
    };
    let before = frameset(h.state_mut());

    h.get_by_label("Move to target").click();
    step_until(
        &mut h,
        "a new frameset while the route is checked",
        Duration::from_secs(60),
        |app| frameset(app) != before,
    );
    h.run_steps(2);
    let app = h.state_mut();
    assert_eq!(app.carm_panel().unwrap().status, MoveStatus::Checking);
    assert!(
        !app.carm_panel().unwrap().is_moving(),
        "nothing is sent while the route is checked"
    );
    let (states, details) = app.workflow_states();
    assert_eq!(states[2], StepState::Busy);
    assert!(details[2].contains("checking the route"), "{}", details[2]);
    h.get_by_label("Checking the route against the room; nothing moves yet");
    assert!(
        h.get_by_label("Move to target")
            .accesskit_node()
            .is_disabled(),
        "one check at a time"
    );
    snapshot_held(&mut h, &mut results, "flow-checking-route");

    // Stop while the route is checked: the move is dropped, and is not sent when the check
    // passes.
    stop_then_let_the_check_pass(&mut h, &gate, &start);

    // The room refuses the planned way: the console checks the other ways one by one and says
    // how far it has come; nothing moves meanwhile.
    let refusing = std::sync::Arc::new(RefusesThePlannedWay::default());
    let hook = refusing.clone();
    h.state_mut()
        .carm_panel()
        .unwrap()
        .set_collision_hook(Some(common::hooks::located(move |w| hook.check(w))));
    h.state_mut().live().unwrap().play();
    h.get_by_label("Move to target").click();
    step_until(
        &mut h,
        "the search for another way",
        Duration::from_secs(60),
        |app| app.carm_panel().unwrap().other_ways_checked().is_some(),
    );
    let (k, n) = h
        .state_mut()
        .carm_panel()
        .unwrap()
        .other_ways_checked()
        .unwrap();
    eprintln!("checking other way {k} of {n}");
    assert_eq!(k, 1, "the first other way is being checked");
    let index = frameset(h.state_mut()).unwrap();
    hold_frame(&mut h, index);
    h.run_steps(2);
    h.get_by_label(&format!(
        "The planned way would meet the room: checking another way to the target (1 of {n}); nothing moves yet"
    ));
    assert!(!h.state_mut().carm_panel().unwrap().is_moving());
    let (states, details) = h.state_mut().workflow_states();
    assert_eq!(states[2], StepState::Busy);
    assert!(
        details[2].contains(&format!("checking another way (1 of {n})")),
        "{}",
        details[2]
    );
    h.snapshot_options("flow-checking-other-way", &live_console_tolerance());
    results.extend_harness(&mut h);
    // Stop, then the way being checked clears: the search was dropped, so it is not sent.
    stop_then_let_the_check_pass(&mut h, &refusing.gate, &start);
    let c = h.state_mut().carm_panel().unwrap();
    assert_eq!(
        refusing.checks.load(std::sync::atomic::Ordering::SeqCst),
        2,
        "the planned way and the one other way Stop came during"
    );

    // The room refuses every way, and each check takes longer than the search's budget: after
    // the first other way the search stops, nothing moves, and the refusal says how many ways
    // it left unchecked.
    c.set_other_ways_budget(Duration::from_millis(100));
    c.set_collision_hook(Some(common::hooks::located(|_| {
        std::thread::sleep(Duration::from_millis(150));
        Err(common::hooks::refusal("An object is in the way"))
    })));
    h.state_mut().live().unwrap().play();
    press_move_to_target(&mut h);
    wait_for_the_route_check(&mut h);
    let c = h.state_mut().carm_panel().unwrap();
    assert!(!c.is_moving());
    let MoveStatus::Refused(why) = c.status.clone() else {
        panic!("{:?}", c.status);
    };
    assert!(
        why.contains("1 of the ")
            && why.contains("was checked and none is clear")
            && why.ends_with("since the search stops after 0.1 s."),
        "{why}"
    );
    snapshot_held(&mut h, &mut results, "flow-search-stopped");
    let c = h.state_mut().carm_panel().unwrap();
    c.set_other_ways_budget(autocbct::app::carm_panel::OTHER_WAYS_BUDGET);
    c.set_collision_hook(Some(gate.clone()));

    // Pressed again, with the source playing (held this long, it holds the move), the (now
    // open) check passes and the move is sent.
    h.state_mut().live().unwrap().play();
    press_move_to_target(&mut h);
    wait_for_the_route_check(&mut h);
    let status = h.state_mut().carm_panel().unwrap().status.clone();
    assert!(matches!(status, MoveStatus::Moving { .. }), "{status:?}");
    step_until(&mut h, "the arrival", Duration::from_secs(120), arrived);
}

/// The target is a point on the patient, not in the room. Picked before someone moves the
/// table by hand, it moves with the table, and the C-arm goes to where the patient now is.
/// Moved by hand after the arrival, the table takes the patient off the isocenter: the console
/// says so, holds the scan, and one more "Move to target" puts it right.
#[test]
fn the_target_stays_on_the_patient_when_the_table_is_moved_by_hand() {
    if !common::gpu_available("workflow") || !ort_available() {
        return;
    }
    let tolerant = live_console_tolerance();
    let mut results = egui_kittest::SnapshotResults::new();
    let mut h = lab_radial_console();
    wait_for_the_patient_model(&mut h, "the patient model");
    h.get_by_label("Right radial artery").click();
    h.run_steps(1);
    h.state_mut().carm_panel().unwrap().sim_speed = 10.0;
    let picked = h.state_mut().carm_panel().unwrap().target_room().unwrap();

    // 1. Before the move: the table goes 6 cm across, and the target with it.
    move_the_table_by_hand(&mut h, "table_lateral", 0.06);
    let moved = h.state_mut().carm_panel().unwrap().target_room().unwrap() - picked;
    eprintln!("the target moved {moved:?} m with the table");
    assert!(
        (moved.x - 0.06).abs() < 0.01 && moved.y.abs() < 0.01,
        "the target moved {moved:?} with the table's 6 cm"
    );
    h.run_steps(5);
    move_and_arrive_on_the_radial_artery(&mut h);

    // 2. After the arrival: the table goes 5 cm along by hand.
    move_the_table_by_hand(&mut h, "table_longitudinal", 0.05);
    step_until(&mut h, "off target", Duration::from_secs(120), |app| {
        matches!(app.carm_panel().unwrap().status, MoveStatus::OffTarget(_))
    });
    h.run_steps(2);
    let states = h.state_mut().workflow_states();
    assert!(
        matches!(&states.0[2], StepState::Blocked(why) if why.contains("Move to target again")),
        "{states:?}"
    );
    assert!(!start_scan_enabled(&h), "the scan is held off target");
    assert!(
        status_says(
            h.state_mut(),
            "Off the right radial artery after the arrival: the isocenter is"
        ),
        "the status log says so"
    );
    h.snapshot_options("flow-off-target", &tolerant);
    results.extend_harness(&mut h);

    // 3. "Move to target" again: on the patient where the table put them.
    move_and_arrive_on_the_radial_artery(&mut h);
    results.unwrap();
}

/// A patient who shifts on the table after the target was picked, before the move: the target
/// follows the patient model, and the C-arm goes to where the radial artery now is, not to
/// where it was picked.
#[test]
fn the_target_follows_a_patient_who_shifts_before_the_move() {
    if !common::gpu_available("workflow") || !ort_available() {
        return;
    }
    // lab-radial, with the patient sliding 6 cm toward the head end from 1.2 s (frame 12) to
    // 2.2 s.
    let dir = tempfile::tempdir().unwrap();
    let mut h = lab_radial_with_a_slide(&dir, 1.2, [0.0, 0.06]);
    wait_for_the_patient_model(&mut h, "the patient model");
    let frame = |app: &mut ConsoleApp| {
        app.live()
            .and_then(|l| l.latest().map(|s| s.frameset.index))
    };
    let picked_at = frame(h.state_mut()).unwrap();
    assert!(
        picked_at < 12,
        "picked at frame {picked_at}, before the shift"
    );
    h.get_by_label("Right radial artery").click();
    h.run_steps(1);
    h.state_mut().carm_panel().unwrap().sim_speed = 10.0;
    let picked = h.state_mut().carm_panel().unwrap().target_room().unwrap();
    step_until(
        &mut h,
        "the target to follow the patient",
        Duration::from_secs(180),
        |app| status_says(app, "cm on the table: the target follows"),
    );
    let followed_at = frame(h.state_mut()).unwrap();
    // Let the consolidation settle on the new place before the move is sent.
    let settle = followed_at.max(25) + 5;
    step_until(
        &mut h,
        "a few more framesets",
        Duration::from_secs(120),
        |app| frame(app).is_some_and(|f| f >= settle),
    );
    let moved = h.state_mut().carm_panel().unwrap().target_room().unwrap() - picked;
    eprintln!(
        "picked at frame {picked_at}, followed at {followed_at}: the target moved {moved:?} m"
    );
    assert!(
        moved.x.abs() < 0.02 && (moved.y - 0.06).abs() < 0.02,
        "the target moved {moved:?} with the patient's 6 cm"
    );
    move_and_arrive_on_the_radial_artery(&mut h);
}

/// A patient who slides on the table after the arrival, with the C-arm over the radial artery:
/// the console compares the patient model with itself since the arrival, sees the body move,
/// moves the target with it, holds the scan, and one more "Move to target" goes to where the
/// radial artery now is. Until the slide, the still patient raises nothing; after it, the
/// console says the wrist the C-arm stood over is held where it was.
#[test]
fn a_patient_who_slides_after_the_arrival_takes_the_c_arm_off_target() {
    if !common::gpu_available("workflow") || !ort_available() {
        return;
    }
    // lab-radial, with the patient sliding 5 cm toward the head end from 6 s (frame 60).
    let shift_at_frame = 60;
    let dir = tempfile::tempdir().unwrap();
    let mut h = lab_radial_with_a_slide(&dir, shift_at_frame as f64 / 10.0, [0.0, 0.05]);
    let tolerant = live_console_tolerance();
    let mut results = egui_kittest::SnapshotResults::new();
    wait_for_the_patient_model(&mut h, "the patient model");
    h.get_by_label("Right radial artery").click();
    h.run_steps(1);
    h.state_mut().carm_panel().unwrap().sim_speed = 10.0;
    move_and_arrive_on_the_radial_artery(&mut h);
    let frame = frameset_index;
    let arrived_at = frame(h.state_mut());
    eprintln!("arrived at frame {arrived_at}");
    assert!(
        arrived_at + 20 < shift_at_frame,
        "arrived at frame {arrived_at}, too late to watch a still patient before the slide"
    );

    // 1. Still: the watch takes its baseline and raises nothing up to the slide.
    step_until(
        &mut h,
        "the frameset before the slide",
        Duration::from_secs(300),
        |app| {
            assert!(
                arrived(app),
                "{:?} before the slide",
                app.carm_panel().unwrap().status
            );
            frame(app) >= shift_at_frame
        },
    );
    let still_m = h.state_mut().patient_watch().largest_m();
    eprintln!(
        "still: the median joint moved at most {:.2} cm",
        still_m * 100.0
    );
    // Between the target's placement (the C-arm away) and the baseline (the C-arm over the
    // wrist), the still patient's model moves by itself less than what counts as a move.
    let since = h
        .state_mut()
        .patient_watch()
        .since_placed_m()
        .expect("compared with the placement");
    eprintln!(
        "still: from the placement to the baseline the median joint moved {:.2} cm",
        since * 100.0
    );
    assert!(
        since < autocbct::app::patient_watch::MOVED_SINCE_PLACED_M
            && !h.state_mut().patient_watch().from_placement(),
        "the still patient's model moved {since} m under the C-arm"
    );
    assert!(
        h.state_mut().patient_watch().watching(),
        "a baseline was taken"
    );
    assert!(still_m < 0.015, "still, the median joint moved {still_m} m");
    h.run_steps(1);
    assert!(
        h.query_by_label("Watching the patient for movement")
            .is_some(),
        "the C-arm panel says the patient is watched"
    );

    // 2. The slide: off target, the target moved with the patient, the scan held.
    let target_before = h.state_mut().carm_panel().unwrap().target_room().unwrap();
    step_until(&mut h, "off target", Duration::from_secs(300), |app| {
        matches!(app.carm_panel().unwrap().status, MoveStatus::OffTarget(_))
    });
    let caught_at = frame(h.state_mut());
    let moved = h.state_mut().carm_panel().unwrap().target_room().unwrap() - target_before;
    eprintln!("caught at frame {caught_at}; the target moved {moved:?} m");
    assert!(
        caught_at <= shift_at_frame + 10,
        "caught at frame {caught_at}, the slide over by frame {}",
        shift_at_frame + 10
    );
    // The target follows the patient while they settle.
    let settled = caught_at + autocbct::app::patient_watch::SETTLE_FRAMESETS as u64 + 1;
    step_until(&mut h, "the settling", Duration::from_secs(120), |app| {
        frame(app) >= settled
    });
    let moved = h.state_mut().carm_panel().unwrap().target_room().unwrap() - target_before;
    eprintln!("settled at frame {settled}; the target moved {moved:?} m");
    assert!(
        moved.x.abs() < 0.015 && (moved.y - 0.05).abs() < 0.02,
        "the target moved {moved:?} with the patient's 5 cm"
    );
    // Held on one frame, the screenshot's tiles do not depend on the machine's speed.
    hold_frame(&mut h, settled);
    h.run_steps(2);
    let states = h.state_mut().workflow_states();
    assert!(
        matches!(&states.0[2], StepState::Blocked(why) if why.contains("the patient moved")),
        "{states:?}"
    );
    assert!(!start_scan_enabled(&h), "the scan is held");
    assert!(
        h.query_by_label("Watching the patient for movement")
            .is_none(),
        "off target, the panel no longer says it watches"
    );
    h.snapshot_options("flow-patient-moved", &tolerant);
    results.extend_harness(&mut h);

    // Said once, not on every frameset of the settling.
    let said = |app: &mut ConsoleApp, text: &str| {
        app.status()
            .messages()
            .iter()
            .filter(|m| m.text.contains(text))
            .count()
    };
    assert_eq!(
        said(
            h.state_mut(),
            "Off the right radial artery after the arrival: the patient moved"
        ),
        1,
        "{:?}",
        h.state_mut().status().messages()
    );

    // 3. "Move to target" again: over the radial artery where the patient now lies.
    move_and_arrive_on_the_radial_artery(&mut h);
    // With the C-arm over the wrist through the slide, the cameras see the wrist where the
    // patient now lies, too unsurely for the consolidation to move it: the console says so
    // (the radial artery, placed on the forearm found in depth, is not widened by it).
    step_until(&mut h, "the contest", Duration::from_secs(300), |app| {
        status_says(app, "holds a joint where it was") || frame(app) > shift_at_frame + 80
    });
    let contest = h
        .state_mut()
        .status()
        .messages()
        .iter()
        .find(|m| m.text.contains("holds a joint where it was"))
        .map(|m| m.text.clone());
    eprintln!("{contest:?} at frame {}", frame(h.state_mut()));
    assert!(
        contest.is_some_and(|t| t.contains("the right wrist")),
        "the wrist the C-arm stood over, held where it was: {:?}",
        h.state_mut().status().messages()
    );
    // The Messages window shows it among the session's messages, newest first.
    let now = frame(h.state_mut());
    hold_frame(&mut h, now);
    h.get_by_label_contains("Messages (").click();
    h.run_steps(2);
    h.snapshot_options("messages-contested-wrist", &tolerant);
    results.extend_harness(&mut h);
    results.unwrap();
}

/// A patient who slides 6 cm while the C-arm is on its way to the radial artery: the target
/// stays where it was on the table once the move is sent, so the arrival is compared with the
/// joints when the target was placed, and the arrival turns "off target" with the target
/// moved with the patient; one more "Move to target" goes to where the radial artery now is.
/// (A slide that comes while the way is still being checked drops the check instead: either
/// way the C-arm does not stay "arrived" where the patient was.)
#[test]
fn a_patient_who_slides_while_the_c_arm_moves_is_caught_at_the_arrival() {
    if !common::gpu_available("workflow") || !ort_available() {
        return;
    }
    let frame = frameset_index;
    // The slide (over 1 s, 10 framesets) starts 0.6 s after the model is first there, with
    // the C-arm at a quarter of its speed, so that it falls within the move.
    let slide_at_frame = 12;
    let dir = tempfile::tempdir().unwrap();
    let mut h = lab_radial_with_a_slide(&dir, slide_at_frame as f64 / 10.0, [0.0, 0.06]);
    wait_for_the_patient_model(&mut h, "the patient model");
    h.get_by_label("Right radial artery").click();
    h.run_steps(1);
    h.state_mut().carm_panel().unwrap().sim_speed = 0.25;
    let pressed_at = frame(h.state_mut());
    press_move_to_target(&mut h);
    wait_for_the_route_check(&mut h);
    let sent_at = frame(h.state_mut());
    step_until(&mut h, "the arrival", Duration::from_secs(300), |app| {
        !matches!(app.carm_panel().unwrap().status, MoveStatus::Moving { .. })
    });
    let arrived_at = frame(h.state_mut());
    eprintln!(
        "pressed at frame {pressed_at}, sent at {sent_at}, the slide at {slide_at_frame}, arrived at {arrived_at}"
    );
    assert!(
        sent_at <= slide_at_frame && arrived_at >= slide_at_frame + 10,
        "the slide did not fall within the move"
    );
    assert!(
        arrived(h.state_mut()),
        "{:?}",
        h.state_mut().carm_panel().unwrap().status
    );
    step_until(&mut h, "off target", Duration::from_secs(300), |app| {
        matches!(app.carm_panel().unwrap().status, MoveStatus::OffTarget(_))
            || frame(app) > arrived_at + 25
    });
    let status = h.state_mut().carm_panel().unwrap().status.clone();
    eprintln!("at frame {}: {status:?}", frame(h.state_mut()));
    let MoveStatus::OffTarget(why) = &status else {
        panic!("arrived where the patient was: {status:?}");
    };
    assert!(why.contains("since the target was placed"), "{why}");
    // One more "Move to target": over the radial artery where it now is, and there it stays
    // (the arrival is compared with the target placed anew, not with where the patient lay).
    h.state_mut().carm_panel().unwrap().sim_speed = 10.0;
    move_and_arrive_on_the_radial_artery(&mut h);
    let again_at = frame(h.state_mut());
    step_until(
        &mut h,
        "a while in position",
        Duration::from_secs(300),
        |app| {
            assert!(
                arrived(app),
                "{:?} after the second arrival",
                app.carm_panel().unwrap().status
            );
            frame(app) > again_at + 15
        },
    );
}

/// A patient who slides 8 cm while the way to the radial artery is being checked: the check,
/// made for the target where it was, is dropped and the move not sent ("the patient model moved
/// the right radial artery ... while its way was checked"), nothing moves, the target follows;
/// the next "Move to target" goes to where the radial artery now is. The check is held at a
/// gate until the slide has been seen, so that the test does not depend on how fast the
/// machine checks.
#[test]
fn a_patient_who_slides_while_the_way_is_checked_drops_the_check() {
    if !common::gpu_available("workflow") || !ort_available() {
        return;
    }
    let frame = frameset_index;
    let slide_at_frame = 16;
    let dir = tempfile::tempdir().unwrap();
    let mut h = lab_radial_with_a_slide_over(&dir, slide_at_frame as f64 / 10.0, 0.5, [0.0, 0.08]);
    wait_for_the_patient_model(&mut h, "the patient model");
    h.get_by_label("Right radial artery").click();
    h.run_steps(1);
    let gate = std::sync::Arc::new(GatedHook::default());
    let start = {
        let c = h.state_mut().carm_panel().unwrap();
        c.set_collision_hook(Some(gate.clone()));
        c.state()
    };
    let pressed_at = frame(h.state_mut());
    assert!(
        pressed_at < slide_at_frame,
        "the slide began before the press"
    );
    h.get_by_label("Move to target").click();
    h.step();
    assert!(h.state_mut().carm_panel().unwrap().is_checking());
    step_until(
        &mut h,
        "the check dropped",
        Duration::from_secs(300),
        |app| !app.carm_panel().unwrap().is_checking() || frame(app) > slide_at_frame + 30,
    );
    let dropped_at = frame(h.state_mut());
    gate.open();
    let status = h.state_mut().carm_panel().unwrap().status.clone();
    eprintln!(
        "pressed at frame {pressed_at}, the slide at {slide_at_frame}, the check dropped at {dropped_at}: {status:?}"
    );
    let MoveStatus::Refused(why) = &status else {
        panic!("the check made for where the patient was went on: {status:?}");
    };
    assert!(
        why.contains("right radial artery") && why.contains("while its way was checked"),
        "{why}"
    );
    assert!(status_says(
        h.state_mut(),
        "The move to the right radial artery was refused: the patient model moved"
    ));
    h.run_steps(5);
    let c = h.state_mut().carm_panel().unwrap();
    assert!(
        !c.is_moving() && !c.is_checking(),
        "nothing was sent to the C-arm"
    );
    assert_eq!(
        c.state(),
        start,
        "the C-arm and the table stand where they stood"
    );
    // Once the patient lies still again: one more "Move to target" (the gate open, every way
    // passes), over where they now lie.
    step_until(
        &mut h,
        "the patient still",
        Duration::from_secs(300),
        |app| frame(app) > slide_at_frame + 12,
    );
    h.state_mut().carm_panel().unwrap().sim_speed = 10.0;
    move_and_arrive_on_the_radial_artery(&mut h);
}

/// On the head scenario, the C-arm goes to the head top: the move carries the table 36 cm
/// along and 11 cm across, and its path is checked against the room with the table's part of it
/// moved along. (A strip of the table and the patient left behind where the C-arm had stood
/// once refused every such move.) The test run at the arrival then finds what the truth of the
/// sweep says (at the default table height, the detector reaches the table top 7.6 s into the
/// head protocol).
#[test]
fn on_the_head_scenario_the_c_arm_goes_to_the_head_top() {
    if !common::gpu_available("workflow") || !ort_available() {
        return;
    }
    let mut h = console_on("lab-head");
    wait_for_the_patient_model(&mut h, "the patient model");
    h.get_by_label("Head top").click();
    h.run_steps(1);
    h.state_mut().carm_panel().unwrap().sim_speed = 10.0;
    press_move_to_target(&mut h);
    wait_for_the_route_check(&mut h);
    let status = h.state_mut().carm_panel().unwrap().status.clone();
    assert!(
        matches!(status, MoveStatus::Moving { .. }),
        "the move is sent: {status:?}"
    );
    step_until(&mut h, "the arrival", Duration::from_secs(120), arrived);
    step_until(
        &mut h,
        "a frameset at the arrival",
        Duration::from_secs(60),
        |app| app.live().and_then(|l| l.in_sync()).is_some(),
    );
    let app = h.state_mut();
    let truth = app
        .live()
        .unwrap()
        .in_sync()
        .unwrap()
        .truth
        .clone()
        .unwrap();
    let t = truth.rois["head_top"];
    let iso = app.carm_panel().unwrap().isocenter().unwrap();
    let off_cm = 100.0 * (iso.x - t[0]).hypot(iso.y - t[1]);
    eprintln!("arrived {off_cm:.2} cm from the head top");
    assert!(
        off_cm < 4.0,
        "the isocenter is {off_cm:.2} cm off the head top"
    );
    // The arrival's test run against the truth of the sweep from there.
    step_until(
        &mut h,
        "the virtual test run",
        Duration::from_secs(180),
        |app| app.vtr_panel().outcome.is_some() && !app.vtr_panel().running(),
    );
    let app = h.state_mut();
    let start = app.carm_panel().unwrap().state();
    let s = autocbct::sim::Scenario::by_name_or_path("lab-head").unwrap();
    let seed = s.seed;
    let sim = autocbct::sim::SimulatedSuite::new(s, seed).unwrap();
    // The truth of the protocol the console's test run swept, the panel's.
    let protocol = app.carm_panel().unwrap().protocol().unwrap().clone();
    let truth = autocbct::sim::truth::collisions(&sim, &start, &protocol, 0.02);
    let truly_hit: Vec<_> = truth.obstacles.iter().filter(|o| o.hit).collect();
    let clear = app.vtr_panel().clear();
    eprintln!(
        "test run clear: {clear}; truth: {:?}",
        truly_hit
            .iter()
            .map(|o| (&o.name, o.first_hit_s, &o.links))
            .collect::<Vec<_>>()
    );
    assert_eq!(
        clear,
        truly_hit.is_empty(),
        "the test run says clear = {clear}, the truth hits {truly_hit:?}"
    );
    h.run_steps(2);
    assert_eq!(
        start_scan_enabled(&h),
        clear,
        "the scan waits for a clear run"
    );
    assert!(!clear, "the truth has the sweep meet the table top here");
    show_the_first_region(&mut h, &sim);
}

/// Clicks **Show region N** on the first region listed: the sweep stops where the C-arm first
/// meets it (the truth has the C-arm there near what it meets), a ghost of the C-arm stands
/// there, and the view frames the region.
fn show_the_first_region(
    h: &mut Harness<'static, ConsoleApp>,
    sim: &autocbct::sim::SimulatedSuite,
) {
    let region = h
        .state_mut()
        .vtr_panel()
        .outcome
        .as_ref()
        .and_then(|o| o.result.regions.iter().find(|g| g.confirmed).cloned())
        .expect("a collision region listed");
    // The list is below the body map: the panel scrolls to it, as the operator would.
    // Numbered from 1 on the screen.
    let label = format!("Show region {}", region.id + 1);
    h.get_by_label(&label).scroll_to_me();
    h.run_steps(2);
    h.get_by_label(&label).click();
    h.run_steps(2);
    let app = h.state_mut();
    assert_eq!(app.vtr_panel().shown, Some(region.id));
    assert!(!app.vtr_panel().playing, "the sweep stands at the contact");
    assert_eq!(app.vtr_panel().t_s, region.time_range_s[0]);
    let shown = app
        .carm_panel()
        .unwrap()
        .preview
        .clone()
        .expect("the C-arm is drawn at the first contact");
    // The pose shown is the sweep's at the region's first contact: the propeller at the
    // region's first angle (the animation once showed the spin's end the whole way).
    let propeller_deg = sim.suite.get(&shown, "propeller").unwrap().to_degrees();
    let first_deg = region.angle_range_deg.unwrap()[0];
    assert!(
        (propeller_deg - first_deg).abs() < 0.5,
        "the C-arm is shown at propeller {propeller_deg:.1}°, the region is first met at {first_deg:.1}°"
    );
    // The truth there: the C-arm near something (the check's margin is 2.5 cm of the cloud's
    // points, which lie off the true surfaces by the depth noise), and the truth's own first
    // contact (2 cm) with it less than a second later, not before.
    let near = autocbct::sim::truth::collisions_along(sim, &[(0.0, shown)], 0.10);
    let met: Vec<_> = near
        .obstacles
        .iter()
        .filter(|o| o.hit)
        .map(|o| (o.name.clone(), o.min_distance_m))
        .collect();
    let start = app.carm_panel().unwrap().state();
    let protocol = app.carm_panel().unwrap().protocol().unwrap().clone();
    let sweep = autocbct::sim::truth::collisions(sim, &start, &protocol, 0.02);
    let first_true_s = sweep
        .obstacles
        .iter()
        .filter(|o| met.iter().any(|(n, _)| *n == o.name))
        .filter_map(|o| o.first_hit_s)
        .fold(f64::INFINITY, f64::min);
    eprintln!(
        "region {} shown at {:.2} s, propeller {propeller_deg:.1}° ({:?}); the truth there: {met:?}; its first contact at {first_true_s:.2} s",
        region.id, region.time_range_s[0], region.links
    );
    assert!(
        !met.is_empty(),
        "the truth has the C-arm shown at {:.2} s more than 10 cm from everything",
        region.time_range_s[0]
    );
    let lead_s = first_true_s - region.time_range_s[0];
    assert!(
        (0.0..1.0).contains(&lead_s),
        "the truth's first contact is {lead_s:.2} s after the one shown"
    );
    // The C-arm itself stays drawn where it stands; the pose shown is a ghost of it.
    use autocbct::app::suite_view::{CARM_PREFIX, GHOST_PREFIX};
    let scene = app.scene();
    let moved: Vec<_> = scene
        .layers()
        .filter(|(n, _)| n.starts_with(CARM_PREFIX))
        .filter_map(|(n, real)| {
            let ghost = scene.get(&format!("{GHOST_PREFIX}{n}"))?;
            Some(real.room_from_layer != ghost.room_from_layer)
        })
        .collect();
    assert!(
        !moved.is_empty() && moved.iter().any(|m| *m),
        "the C-arm's links and their ghost at the contact: {moved:?}"
    );
    let target = app.view_camera().target;
    let middle = 0.5 * (glam::Vec3::from(region.min_m) + glam::Vec3::from(region.max_m));
    assert!(
        (target - middle).length() < 1e-4,
        "the view is framed on the region: target {target}, the region's middle {middle}"
    );
    let labels = app.vtr_panel().region_labels();
    assert!(
        labels
            .iter()
            .any(|l| l.text == format!("Region {}", region.id + 1)),
        "the region's plate is drawn"
    );
    h.snapshot_options("vtr-region-shown", &live_console_tolerance());
    // The first contact's line shows the region met first, the only one here.
    h.get_by_label("Play").click();
    h.run_steps(2);
    assert_eq!(
        h.state_mut().vtr_panel().shown,
        None,
        "playing, nothing is shown"
    );
    h.get_by_label(&format!("(region {})", region.id + 1))
        .click();
    h.run_steps(2);
    let app = h.state_mut();
    assert_eq!(app.vtr_panel().shown, Some(region.id));
    assert_eq!(app.vtr_panel().t_s, region.time_range_s[0]);
    // A click on the timeline shows the sweep there: at its middle, half-way through, as a
    // ghost.
    // The panel scrolls to it (an animation of a few frames), as the operator would.
    h.get_by_label("Sweep timeline").scroll_to_me();
    h.run_steps(30);
    h.get_by_label("Sweep timeline").click();
    h.run_steps(2);
    let app = h.state_mut();
    let end_s = app.vtr_panel().outcome.as_ref().unwrap().physical_s;
    assert_eq!(app.vtr_panel().shown, None, "the region is no longer shown");
    assert!(!app.vtr_panel().playing);
    assert!(
        (app.vtr_panel().t_s - 0.5 * end_s).abs() < 0.02 * end_s,
        "the timeline's middle is the sweep's: {:.2} s of {end_s:.2}",
        app.vtr_panel().t_s
    );
    assert!(
        app.carm_panel().unwrap().preview.is_some(),
        "the C-arm is drawn where the sweep is then"
    );
}

/// Picks `roi` on `scenario`, presses "Move to target", and checks the collision hook's verdict
/// on the move against the truth of its route (`sim::truth::collisions_along` over the states
/// the controller passes on each leg, the table and the patient carried along). Returns the
/// status and the route's order of motion.
fn the_move_check_agrees_with_the_truth(
    scenario: &str,
    seed: u64,
    roi: &str,
    snapshot: Option<(&str, &mut egui_kittest::SnapshotResults)>,
) -> (MoveStatus, autocbct::vtr::approach::Order, Option<String>) {
    let mut h = console_on_seed(scenario, seed);
    wait_for_the_patient_model(&mut h, "the patient model");
    h.get_by_label(roi).click();
    h.run_steps(1);
    let panel = h.state_mut().carm_panel().unwrap();
    assert!(
        matches!(panel.current_plan(), Some(Ok(_))),
        "{scenario}: no plan to {roi}: {:?}",
        panel.current_plan()
    );
    panel.sim_speed = 10.0;
    // The test judges the ways, not this machine's speed: every other way is checked.
    panel.set_other_ways_budget(Duration::from_secs(60));
    let pressed = Instant::now();
    press_move_to_target(&mut h);
    // Two frames after the check: the workflow bar, drawn before the panel took the verdict,
    // shows it on the next.
    wait_for_the_route_check(&mut h);
    eprintln!(
        "{scenario} {seed} {roi}: the route check took {:.1} s",
        pressed.elapsed().as_secs_f64()
    );
    h.run_steps(1);
    if let Some((name, results)) = snapshot {
        h.snapshot_options(name, &live_console_tolerance());
        results.extend_harness(&mut h);
    }
    let panel = h.state_mut().carm_panel().unwrap();
    let status = panel.status.clone();
    let another = panel.went_another_way().map(str::to_owned);
    let (order, route) = panel.last_route.clone().expect("a route was tried");
    let s = autocbct::sim::Scenario::by_name_or_path(scenario).unwrap();
    let sim = autocbct::sim::SimulatedSuite::new(s, seed).unwrap();
    let mut truly_hit = Vec::new();
    for (leg, w) in route.windows(2).enumerate() {
        let path = autocbct::sim::truth::path_states(&w[0], &w[1]);
        let truth = autocbct::sim::truth::collisions_along(&sim, &path, 0.02);
        truly_hit.extend(
            truth
                .obstacles
                .iter()
                .filter(|o| o.hit)
                .map(|o| (o.name.clone(), leg, o.first_hit_s, o.links.clone())),
        );
    }
    eprintln!(
        "{scenario}, {roi}: {status:?}, {}; the route's truth hits {truly_hit:?}",
        order.describe()
    );
    match &status {
        MoveStatus::Moving { .. } | MoveStatus::Arrived => assert!(
            truly_hit.is_empty(),
            "{scenario}: the move to {roi} was sent, but its path hits {truly_hit:?}"
        ),
        MoveStatus::Refused(why) => {
            assert!(
                why.starts_with("Not sent: the way would meet the room. "),
                "{scenario}: {why}"
            );
            assert!(
                !truly_hit.is_empty(),
                "{scenario}: the move to {roi} was refused ({why}), but its path is clear"
            );
            where_the_refusal_says_it_meets(h.state_mut(), &sim, &route, &truly_hit);
        }
        other => panic!("{scenario}: the move to {roi} ended as {other:?}"),
    }
    (status, order, another)
}

/// A refusal shows where: the cells met are drawn red and the C-arm and the table as a ghost
/// at the first contact, which is checked against the truth's first contact on the route
/// (`truly_hit`: obstacle, leg, fraction of the leg, links).
fn where_the_refusal_says_it_meets(
    app: &mut ConsoleApp,
    sim: &autocbct::sim::SimulatedSuite,
    route: &[autocbct::carm::SuiteState],
    truly_hit: &[(String, usize, Option<f64>, Vec<String>)],
) {
    use autocbct::app::carm_panel::MOVE_COLLISION_LAYER;
    use autocbct::app::suite_view::GHOST_PREFIX;
    let refusal = app
        .carm_panel()
        .unwrap()
        .refused_at()
        .cloned()
        .expect("the refusal says where");
    assert!(app.scene().get(MOVE_COLLISION_LAYER).is_some(), "drawn red");
    assert!(
        app.scene()
            .layers()
            .any(|(n, _)| n.starts_with(GHOST_PREFIX)),
        "the ghost is drawn"
    );
    let contact = sim
        .suite
        .unflatten(refusal.contact.as_deref().expect("the contact's joints"));
    let (leg, f) = truly_hit
        .iter()
        .filter_map(|(_, leg, f, _)| Some((*leg, (*f)?)))
        .min_by(|a, b| a.partial_cmp(b).unwrap())
        .expect("the truth's first contact");
    let truth = autocbct::vtr::trajectory::interpolate(&route[leg], &route[leg + 1], f);
    let iso = |s: &autocbct::carm::SuiteState| {
        sim.suite
            .beam(&sim.suite.pose(s))
            .map(|b| b.isocenter)
            .unwrap()
    };
    let apart_m = (iso(&contact) - iso(&truth)).norm();
    eprintln!(
        "the refusal's contact: isocenter {:.1} cm from the truth's first contact (leg {leg}, {f:.2} of it), {} cells",
        apart_m * 100.0,
        refusal.cells_m.len()
    );
    // Measured: 0.1 cm on draped's head top (the drape met 0.19 of the way).
    assert!(
        apart_m < 0.05,
        "the ghost stands {:.1} cm from the truth's first contact",
        apart_m * 100.0
    );
}

/// The move's collision check against the truth of the path, both ways. With the C-arm at
/// home, on staff-walkthrough the move to the chest is clear and is sent (it was refused while
/// the C's detector rail reached through the patient's head); on draped, the move to the head
/// top would sweep the C through the drape hanging at the table's side, and is refused, the
/// drape named as what is in the way; and
/// on staff-walkthrough seed 1001, from the table's head end the move to the right femoral
/// artery carried the table about 20 cm toward the stand until the C-arc met the table top (at
/// the planned pose itself: the C reaches only so far along the table from there), and was
/// refused; the C now comes in turned and moves before the table, and the move is clear and
/// sent.
#[test]
fn the_collision_check_of_a_move_agrees_with_the_truth_of_its_path() {
    if !common::gpu_available("workflow") || !ort_available() {
        return;
    }
    let staff = autocbct::sim::Scenario::by_name_or_path("staff-walkthrough")
        .unwrap()
        .seed;
    let mut results = egui_kittest::SnapshotResults::new();
    let (sent, _, _) =
        the_move_check_agrees_with_the_truth("staff-walkthrough", staff, "Chest", None);
    assert!(
        matches!(sent, MoveStatus::Moving { .. } | MoveStatus::Arrived),
        "{sent:?}"
    );
    let draped = autocbct::sim::Scenario::by_name_or_path("draped")
        .unwrap()
        .seed;
    // The refusal says what is in the way and what to do: `screenshots/flow-refused-drape.png`.
    let (refused, _, _) = the_move_check_agrees_with_the_truth(
        "draped",
        draped,
        "Head top",
        Some(("flow-refused-drape", &mut results)),
    );
    assert!(
        matches!(&refused, MoveStatus::Refused(why) if why.contains("hangs from the table's side")),
        "{refused:?}"
    );
    // The panel says how the C comes in and in what order: `screenshots/flow-turned-approach.png`.
    let (turned, order, _) = the_move_check_agrees_with_the_truth(
        "staff-walkthrough",
        1001,
        "Right femoral artery",
        Some(("flow-turned-approach", &mut results)),
    );
    assert!(
        matches!(turned, MoveStatus::Moving { .. } | MoveStatus::Arrived),
        "{turned:?}"
    );
    assert_eq!(order, autocbct::vtr::approach::Order::CArmFirst);
    results.unwrap();
}

/// When the room as the cameras see it refuses the planned way, the console checks the other
/// ways to the target and sends the first the check clears, and says which
/// (`screenshots/flow-other-way.png`): on draped seed 1004 the planned way to the right femoral
/// artery sweeps the C through the drape at the table's side.
#[test]
fn when_the_planned_way_is_refused_the_console_goes_another_way_it_clears() {
    if !common::gpu_available("workflow") || !ort_available() {
        return;
    }
    let mut results = egui_kittest::SnapshotResults::new();
    let (status, order, another) = the_move_check_agrees_with_the_truth(
        "draped",
        1004,
        "Right femoral artery",
        Some(("flow-other-way", &mut results)),
    );
    eprintln!("{status:?} {order:?}, the planned way: {another:?}");
    assert!(
        matches!(status, MoveStatus::Moving { .. } | MoveStatus::Arrived),
        "{status:?}"
    );
    assert!(another.is_some(), "the move went the planned way");
    results.unwrap();
}
