//! The console's workflow, scripted by its labels: the helpers the workflow and move-watch UI
//! tests share (stepping until a state holds, pressing "Move to target" and waiting for its
//! route check, the console on a simulated scenario).

use std::time::{Duration, Instant};

use autocbct::app::ConsoleApp;
use autocbct::app::carm_panel::MoveStatus;
use autocbct::app::source::SourceSpec;
use autocbct::app::workflow::StepState;
use autocbct::app::{ConsoleOptions, files::ScriptedPicker};
use egui_kittest::Harness;
use egui_kittest::kittest::{NodeT as _, Queryable};

/// How many pixels a screenshot of the live console may differ in from its record. The inline
/// pipeline runs as many framesets as the machine manages before the picture is taken, so the
/// sensor noise, the cloud, the frame number and the timings on screen differ between runs and
/// machines: the screenshots are a record, the assertions are the test. CI measured 20 956
/// differing pixels on `flow-off-target` (of 1 260 000) where this machine had passed under
/// 20 000; a changed layout still differs in far more pixels than this.
pub fn live_console_tolerance() -> egui_kittest::SnapshotOptions {
    egui_kittest::SnapshotOptions::new().max_failed_pixels(40_000)
}

pub fn ort_available() -> bool {
    if std::env::var_os("AUTOCBCT_REQUIRE_ORT").is_some() || autocbct::ml::runtime::locate().is_ok()
    {
        return true;
    }
    eprintln!(
        "SKIPPED: ONNX Runtime is not available here (set AUTOCBCT_REQUIRE_ORT to fail instead)"
    );
    false
}

/// Steps the UI until `done` holds, sleeping between frames so background work (the test run)
/// can finish; panics after `timeout`.
pub fn step_until(
    h: &mut Harness<'static, ConsoleApp>,
    what: &str,
    timeout: Duration,
    done: impl Fn(&mut ConsoleApp) -> bool,
) {
    let start = Instant::now();
    loop {
        h.step();
        if done(h.state_mut()) {
            return;
        }
        assert!(
            start.elapsed() < timeout,
            "timed out waiting for {what}; status: {:?}",
            h.state_mut().workflow_states()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Picks the right radial artery, moves the C-arm there (at 10× the simulated speed) and waits
/// for the virtual test run that the arrival starts.
pub fn move_to_the_radial_artery(h: &mut Harness<'static, ConsoleApp>) {
    h.get_by_label("Right radial artery").click();
    h.run_steps(1);
    h.state_mut().carm_panel().unwrap().sim_speed = 10.0;
    press_move_to_target(h);
    step_until(h, "the arrival", Duration::from_secs(120), arrived);
    // Said in the frame that saw it.
    assert!(status_says(
        h.state_mut(),
        "arrived: the isocenter is on the right radial artery"
    ));
    step_until(h, "the virtual test run", Duration::from_secs(180), |app| {
        app.vtr_panel().outcome.is_some() && !app.vtr_panel().running()
    });
}

/// Presses "Move to target" and lets the route check it starts finish before the next frame:
/// the check runs on its own thread, and waiting for it without drawing frames keeps the frames
/// that follow (and their screenshots) the same on every machine.
pub fn press_move_to_target(h: &mut Harness<'static, ConsoleApp>) {
    h.get_by_label("Move to target").click();
    h.step();
    let start = Instant::now();
    while !h.state_mut().carm_panel().unwrap().route_check_ready() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "timed out waiting for the route check"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Steps until the route check that "Move to target" started is done (the move then sent or
/// refused), and one frame more for the workflow bar to show it.
pub fn wait_for_the_route_check(h: &mut Harness<'static, ConsoleApp>) {
    step_until(h, "the route check", Duration::from_secs(60), |app| {
        !app.carm_panel().unwrap().is_checking()
    });
    h.run_steps(1);
}

/// Steps until the workflow's first step, the patient model, is done.
pub fn wait_for_the_patient_model(h: &mut Harness<'static, ConsoleApp>, what: &str) {
    step_until(h, what, Duration::from_secs(120), |app| {
        app.workflow_states().0[0] == StepState::Done
    });
}

pub fn arrived(app: &mut ConsoleApp) -> bool {
    app.carm_panel()
        .is_some_and(|c| c.status == MoveStatus::Arrived)
}

pub fn start_scan_enabled(h: &Harness<'static, ConsoleApp>) -> bool {
    !h.get_by_label("Start scan").accesskit_node().is_disabled()
}

/// Holds the source on frame `index` and waits for it on screen. How many frames the inline
/// pipeline has run by the end of a background test run depends on the machine's speed, and
/// each frame's sensor noise changes every pixel of the camera tiles: held, the tiles are the
/// same on every machine.
pub fn hold_frame(h: &mut Harness<'static, ConsoleApp>, index: u64) {
    h.state_mut()
        .live()
        .expect("a live source")
        .hold_frame(index);
    step_until(h, "the held frame", Duration::from_secs(60), |app| {
        app.live()
            .and_then(|l| l.latest().cloned())
            .is_some_and(|s| s.frameset.index == index)
    });
}

/// Asks the console to close, as the window's close button (or File → Quit) does, and runs
/// that frame.
pub fn request_close(h: &mut Harness<'static, ConsoleApp>) {
    h.input_mut()
        .viewports
        .entry(egui::ViewportId::ROOT)
        .or_default()
        .events
        .push(egui::ViewportEvent::Close);
    h.step();
}

/// Whether the console's last frame held the window's close.
pub fn close_held(h: &Harness<'static, ConsoleApp>) -> bool {
    h.output()
        .viewport_output
        .get(&egui::ViewportId::ROOT)
        .is_some_and(|v| v.commands.contains(&egui::ViewportCommand::CancelClose))
}

/// The index of the newest frameset the console shows (0 before the first).
pub fn frameset_index(app: &mut ConsoleApp) -> u64 {
    app.live()
        .and_then(|l| l.latest().map(|s| s.frameset.index))
        .unwrap_or(0)
}

/// The texts of the status log's messages (for an assertion's failure message).
pub fn messages(app: &ConsoleApp) -> Vec<String> {
    app.status()
        .messages()
        .iter()
        .map(|m| m.text.clone())
        .collect()
}

/// Whether a message of the status log contains `text`.
pub fn status_says(app: &mut ConsoleApp, text: &str) -> bool {
    app.status()
        .messages()
        .iter()
        .any(|m| m.text.contains(text))
}

/// The console on a scenario (a built-in name or a file) with its own seed, the pipeline
/// inline.
pub fn console_on(scenario: &str) -> Harness<'static, ConsoleApp> {
    console_on_seed(scenario, own_seed(scenario))
}

/// The console on a scenario with a given seed, the pipeline inline.
pub fn console_on_seed(scenario: &str, seed: u64) -> Harness<'static, ConsoleApp> {
    super::console_harness(
        [1400.0, 900.0],
        sim_options(scenario, seed),
        ScriptedPicker::default(),
    )
}

/// The console's options for a simulated scenario with `seed`, the pipeline inline.
pub fn sim_options(scenario: &str, seed: u64) -> ConsoleOptions {
    ConsoleOptions {
        source: Some(SourceSpec::Sim {
            scenario: scenario.into(),
            seed,
        }),
        inline_pipeline: true,
        ..Default::default()
    }
}

/// A scenario's own seed (a built-in name or a file).
pub fn own_seed(scenario: &str) -> u64 {
    autocbct::sim::Scenario::by_name_or_path(scenario)
        .expect("a scenario")
        .seed
}
