//! The C-arm panel: the system and its connection, the joint state, the protocol, reachability
//! of the target, and the one "Move to target" button with its progress and an always-available
//! Stop.
//!
//! The built-in simulator is stepped from the UI's clock (so scripted UI tests are
//! deterministic); a TCP controller runs on its own and is only read here. Connecting runs on a
//! named background thread so the UI never waits on the network.
//!
//! The panel's drawing is in `ui.rs`, the controller link in `link.rs`; the state, the planning
//! and the sending here.

use std::sync::Arc;
use std::sync::mpsc::Receiver;

use nalgebra::Point3;

use crate::carm::driver::client::TcpLink;
use crate::carm::driver::sim::{SimClock, SimDriver};
use crate::carm::driver::{CArmDriver, DriverError, Interlocked, JointLimit, MoveRequest, Refusal};
use crate::carm::plan::{Plan, PlanError, PlanOptions};
use crate::carm::protocol::{self, Protocol};
use crate::carm::{BuiltinCArm, Suite, SuiteState};
use crate::render3d::Scene;
use crate::vtr::approach::{self, Order};
use crate::vtr::clearance::TableClearance;

use super::suite_view::SuiteView;

mod link;
mod refusal;
mod room;
mod route_check;
mod ui;

/// Seconds a move the controller accepted may go unreported before the panel calls it stopped.
pub const UNSEEN_MOVE_S: f64 = 2.0;

pub use route_check::OTHER_WAYS_BUDGET;
use route_check::RouteCheck;

/// The layer of the cells a refused move would meet.
pub const MOVE_COLLISION_LAYER: &str = "34-move-collision";

/// What the ± figure beside a target means, for its hover text.
const TARGET_RADIUS_HINT: &str = "± is the 95 % radius of the fitted body's uncertainty at the target. The evaluation report (autocbct eval) checks it against the truth on the simulated suites: it bounds the error in most runs, but it is wider than the typical error, and a larger radius says little about which placement is the worse one. Read it as a bound.";

/// The operator's target, from the body map.
#[derive(Clone, Debug, PartialEq)]
pub struct Target {
    /// What it is ("Right radial artery").
    pub label: String,
    /// Where, in the room frame, with the table where it was when the target was located.
    pub position: Point3<f64>,
    /// The same point on the table top (the patient-surface frame), when the table model has
    /// one: the target is a point on the patient, and moves with the table.
    pub on_table: Option<Point3<f64>>,
    /// The protocol it goes with.
    pub protocol: String,
}

/// Where the motion stands.
#[derive(Clone, Debug, PartialEq)]
pub enum MoveStatus {
    /// Nothing asked yet.
    Idle,
    /// "Move to target" was pressed: the route is being checked against the room; nothing is
    /// sent yet.
    Checking,
    /// Moving to the target; the id of the motion and its start distance.
    Moving {
        /// The motion.
        id: u64,
        /// Isocenter-to-target distance when it started, metres.
        start_distance_m: f64,
    },
    /// Arrived: the isocenter is on the target.
    Arrived,
    /// Stopped before arrival.
    Stopped(String),
    /// Refused.
    Refused(String),
    /// Arrived, then the table or the C-arm was moved by hand and the isocenter is off the
    /// target (why, in the operator's words).
    OffTarget(String),
}

/// How a scan run sent stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScanProgress {
    /// The C-arm runs it.
    Running,
    /// It ended at its last waypoint.
    Done,
    /// It stopped before its end (Stop, the move watch, a fault).
    StoppedEarly,
}

impl ScanProgress {
    /// In the workflow strip's words.
    pub fn words(self) -> &'static str {
        match self {
            Self::Running => "scan running",
            Self::Done => "scan done",
            Self::StoppedEarly => "the scan stopped before its end",
        }
    }
}

/// The panel's state.
pub struct CArmPanel {
    suite: Arc<Suite>,
    view: Option<SuiteView>,
    driver: Interlocked,
    clock: Option<SimClock>,
    /// Simulated-time factor for the built-in simulator.
    pub sim_speed: f64,
    protocols: Vec<Protocol>,
    /// The selected protocol's name.
    pub protocol: String,
    target: Option<Target>,
    /// The plan for the target, with its approach (radians about the vertical from home), its
    /// order of motion and route (from the state planned from), and whether they keep the
    /// C-arm clear of the table.
    plan: Option<Result<approach::ClearPlan, PlanError>>,
    /// The C-arm's and the table's models, for the approach and the order of motion.
    clearance: Arc<TableClearance>,
    /// The last move sent: its order of motion and its waypoints (from the state it started at).
    pub last_route: Option<(Order, Vec<SuiteState>)>,
    hold: Option<String>,
    /// What the cameras' source is, in words ("the simulated suite: ...", "the recording ..."),
    /// for the confirmation an external controller needs ([`room`]).
    room_source: Option<String>,
    /// The controller and the source for which the operator confirmed that the controller's
    /// room is clear ([`room`]).
    room_confirmed: Option<(String, String)>,
    /// The motion's status.
    pub status: MoveStatus,
    addr: String,
    token: String,
    connecting: Option<Receiver<Result<TcpLink, DriverError>>>,
    message: Option<String>,
    /// Seconds of motion since the last move started (simulated clock).
    pub moved_s: f64,
    /// A pose to show beside the live one, as a translucent ghost (the virtual test run's
    /// animation): the C-arm itself stays drawn where it stands.
    pub preview: Option<SuiteState>,
    /// The ghost shows the preview (and must go back to the refusal's, or none, after it).
    preview_drawn: bool,
    /// The scan run in progress, if one was started.
    pub scan: Option<u64>,
    /// The scan run's waypoints (the protocol's trajectory), for the move watch.
    scan_route: Vec<SuiteState>,
    /// How the scan run ended, once it did.
    scan_end: Option<(u64, ScanProgress)>,
    /// The scan run the driver was seen running, and when the last one was sent.
    scan_seen_running: Option<u64>,
    scan_sent_at: Option<std::time::Instant>,
    hook: Option<Arc<dyn crate::carm::driver::CollisionHook>>,
    /// The route being checked before it is sent.
    checking: Option<RouteCheck>,
    /// The last move sent went another way than the planned one, whose way would have met the
    /// room: the planned way, in the panel's words.
    went_another_way: Option<String>,
    /// How long "Move to target" may look for another way when the room refuses the planned one
    /// ([`route_check::OTHER_WAYS_BUDGET`] unless set).
    other_ways_budget: std::time::Duration,
    /// Where the refused (or stopped) move would have met the room, with the status it was
    /// shown for (it stands while that does), and whether the 3D view shows it yet.
    refused_at: Option<(Refusal, MoveStatus)>,
    refusal_drawn: bool,
    /// The last stop was the console's (the move watch), not the operator's.
    console_stop: bool,
    /// The move the driver was seen running, and when the last move was sent.
    move_seen_running: Option<u64>,
    move_sent_at: Option<std::time::Instant>,
    /// What the panel said for the session's messages, not yet taken.
    said: Vec<(super::status::Severity, String)>,
    /// The controller link's loss was said.
    link_lost_said: bool,
    /// The console watches the patient for movement at an arrival (set by the console each
    /// frame): the "Watching the patient for movement" line under "In position".
    pub watching_patient: bool,
}

impl CArmPanel {
    /// A panel on the built-in simulator of a suite, at home.
    pub fn new(suite: Suite) -> Self {
        let home = suite.home();
        Self::with_state(Arc::new(suite), home)
    }

    /// A panel on the built-in simulator of a suite, starting at `state`.
    pub fn with_state(suite: Arc<Suite>, state: SuiteState) -> Self {
        let limits = JointLimit::of_suite(&suite);
        let sim = SimDriver::manual(limits, suite.flatten(&state));
        let clock = Some(sim.clock());
        let clearance = Arc::new(TableClearance::new(&suite));
        let protocols: Vec<Protocol> = protocol::list(&protocol::builtin_dir())
            .into_iter()
            .filter_map(|(_, p)| Protocol::load(&p).ok())
            .collect();
        Self {
            suite,
            view: None,
            driver: Interlocked::new(Box::new(sim)),
            clock,
            sim_speed: 1.0,
            protocol: "head-cbct-200".into(),
            protocols,
            target: None,
            plan: None,
            clearance,
            last_route: None,
            hold: None,
            room_source: None,
            room_confirmed: None,
            status: MoveStatus::Idle,
            addr: "127.0.0.1:7410".into(),
            token: String::new(),
            connecting: None,
            message: None,
            moved_s: 0.0,
            preview: None,
            preview_drawn: false,
            scan: None,
            scan_route: Vec::new(),
            scan_end: None,
            scan_seen_running: None,
            scan_sent_at: None,
            hook: None,
            checking: None,
            went_another_way: None,
            other_ways_budget: route_check::OTHER_WAYS_BUDGET,
            refused_at: None,
            // Drawn on the first tick: clears what a panel before this one showed.
            refusal_drawn: false,
            console_stop: false,
            move_seen_running: None,
            move_sent_at: None,
            said: Vec::new(),
            link_lost_said: false,
            watching_patient: false,
        }
    }

    /// Loads a built-in C-arm.
    pub fn builtin(which: BuiltinCArm) -> Result<Self, crate::carm::system::SystemError> {
        Ok(Self::new(Suite::builtin(which)?))
    }

    /// The suite.
    pub fn suite(&self) -> &Suite {
        &self.suite
    }

    /// The suite, shared.
    pub fn suite_arc(&self) -> Arc<Suite> {
        self.suite.clone()
    }

    /// The joint state the driver reports.
    pub fn state(&self) -> SuiteState {
        let s = self.driver.state();
        if s.positions.len() == self.suite.joint_names().len()
            && s.positions.iter().all(|v| v.is_finite())
        {
            self.suite.unflatten(&s.positions)
        } else {
            self.suite.home()
        }
    }

    /// The selected protocol.
    pub fn protocol(&self) -> Option<&Protocol> {
        self.protocols.iter().find(|p| p.name == self.protocol)
    }

    /// Sets (or clears) the target; re-plans.
    pub fn set_target(&mut self, target: Option<Target>) {
        if let Some(t) = &target {
            self.protocol = t.protocol.clone();
        }
        self.target = target;
        self.replan();
        // A route checked for the old target is not sent.
        self.checking = None;
        if !matches!(self.status, MoveStatus::Moving { .. }) {
            self.status = MoveStatus::Idle;
        }
    }

    /// The target.
    pub fn target(&self) -> Option<&Target> {
        self.target.as_ref()
    }

    /// Where the target is in the room now: where it was located, moved with the table since.
    pub fn target_room(&self) -> Option<Point3<f64>> {
        self.target.as_ref().map(|t| self.room_now(t))
    }

    /// Where a target is in the room with the table where the driver reports it.
    pub fn room_now(&self, t: &Target) -> Point3<f64> {
        let surface = self.suite.patient_surface(&self.suite.pose(&self.state()));
        match (t.on_table, surface) {
            (Some(p), Some(room_from_table)) => room_from_table * p,
            _ => t.position,
        }
    }

    /// The isocenter where the driver reports the C-arm, in the room frame.
    pub fn isocenter(&self) -> Option<Point3<f64>> {
        Some(self.suite.beam(&self.suite.pose(&self.state()))?.isocenter)
    }

    /// Replaces the target with where the live patient model now puts it, keeping the motion's
    /// status; re-plans.
    pub fn follow_target(&mut self, target: Target) {
        self.target = Some(target);
        self.replan();
    }

    /// Moves the target on the table top by `by_m` (table-top frame, metres): the patient
    /// moved on the table. Re-plans. A target without a table-top position stays.
    pub fn shift_target_on_table(&mut self, by_m: nalgebra::Vector3<f64>) {
        if let Some(t) = &mut self.target
            && let Some(p) = &mut t.on_table
        {
            *p += by_m;
            self.replan();
        }
    }

    /// Holds "Move to target" for a reason (the patient model cannot vouch for the target), or
    /// releases it.
    pub fn set_hold(&mut self, why: Option<String>) {
        self.hold = why;
    }

    /// Why "Move to target" is held, if it is.
    pub fn hold(&self) -> Option<&str> {
        self.hold.as_deref()
    }

    /// The plan for the current target, if any.
    pub fn current_plan(&self) -> Option<Result<&Plan, &PlanError>> {
        Some(self.plan.as_ref()?.as_ref().map(|c| &c.plan))
    }

    /// The plan with its approach and route, when the target is reachable.
    fn clear_plan(&self) -> Option<&approach::ClearPlan> {
        self.plan.as_ref()?.as_ref().ok()
    }

    fn replan(&mut self) {
        self.plan = match (self.target_room(), self.protocol()) {
            (Some(t), Some(p)) => Some(approach::plan_clear(
                &self.suite,
                &self.clearance,
                &self.state(),
                t,
                p,
                &PlanOptions::default(),
            )),
            _ => None,
        };
    }

    /// How the planned move comes in, for the panel: the approach when it is not from the
    /// table's head end, or that no approach keeps the C-arm clear of the table.
    pub fn approach_note(&self) -> Option<String> {
        let c = self.clear_plan()?;
        match (c.approach_yaw_rad, c.clear_of_table) {
            (_, false) => Some(
                "No approach keeps the C-arm clear of the table at this target: the collision check will refuse the move".into(),
            ),
            (yaw, true) if yaw != 0.0 => Some(format!(
                "The C comes in turned {:.0}° from the table's head end, to keep its back clear of the table",
                yaw.to_degrees().abs()
            )),
            _ => None,
        }
    }

    /// The isocenter's distance from the target now, metres (`None` without a plan to it): the
    /// target where the table has it now, since it rides the table. On a route that moves the
    /// C-arm first, the table's travel still to come counts (measured against where the plan
    /// puts the target at the end, it read "0 mm to go" while the table had 24 cm to go).
    pub fn distance_to_target(&self) -> Option<f64> {
        self.clear_plan()?;
        Some((self.isocenter()? - self.target_room()?).norm())
    }

    /// Commands joints directly (service use and scripted tests); the interlocks apply.
    pub fn command_joints(&mut self, targets: Vec<(String, f64)>) -> Result<u64, DriverError> {
        self.driver.move_to(&MoveRequest {
            targets,
            override_collision: false,
            accepted_m: Vec::new(),
        })
    }

    /// Sends a scan run (the protocol's timed trajectory) through the interlocks; with
    /// `accepted_m` the operator has confirmed a run the collision check refused, for those
    /// collision regions (room-frame boxes, metres): the interlock refuses it still if its
    /// check meets anything else.
    pub fn run_scan(
        &mut self,
        trajectory: &[(f64, SuiteState)],
        accepted_m: Option<Vec<crate::carm::driver::accepted::Box3>>,
    ) -> Result<u64, DriverError> {
        let names = self.suite.joint_names();
        let req = crate::carm::driver::TrajectoryRequest {
            times_s: trajectory.iter().map(|(t, _)| *t).collect(),
            waypoints: trajectory
                .iter()
                .map(|(_, s)| names.iter().cloned().zip(self.suite.flatten(s)).collect())
                .collect(),
            override_collision: accepted_m.is_some(),
            accepted_m: accepted_m.unwrap_or_default(),
        };
        let id = self.driver.run_trajectory(&req)?;
        // Its markers are its own: a new link's ids start again at 1, and the end of the last
        // link's scan run 1 must not stand for this one.
        self.scan_seen_running = None;
        self.scan_end = None;
        self.scan = Some(id);
        self.scan_sent_at = Some(std::time::Instant::now());
        self.scan_route = trajectory.iter().map(|(_, s)| s.clone()).collect();
        Ok(id)
    }

    /// Move `id` was sent: it is watched as running, with markers of its own (a new link's ids
    /// start again at 1: the last link's move 1, seen running, must not make this one look
    /// stopped before the controller reports it, which left it running unwatched).
    pub(super) fn begin_move(&mut self, id: u64, start_distance_m: f64) {
        self.console_stop = false;
        self.status = MoveStatus::Moving {
            id,
            start_distance_m,
        };
        self.move_seen_running = None;
        self.move_sent_at = Some(std::time::Instant::now());
        self.moved_s = 0.0;
    }

    /// How the last scan run sent stands; `None` before one was sent. Its end is kept (a later
    /// move's arrival does not make a finished scan one that stopped early).
    pub fn scan_progress(&self) -> Option<ScanProgress> {
        let id = self.scan?;
        Some(match self.scan_end {
            Some((ended, how)) if ended == id => how,
            _ => ScanProgress::Running,
        })
    }

    /// Notes the scan run's end once the driver reports it: at its last waypoint (done), or
    /// no longer moving after it was seen to run (stopped early). A link may report the run a
    /// moment after it was sent; until then it counts as running.
    fn note_scan_end(&mut self, s: &crate::carm::driver::CArmState) {
        let Some(id) = self.scan else { return };
        if self.scan_end.is_some_and(|(ended, _)| ended == id) {
            return;
        }
        if s.arrived == Some(id) && !(s.moving && s.move_id == Some(id)) {
            self.scan_end = Some((id, ScanProgress::Done));
        } else if s.moving && s.move_id == Some(id) {
            self.scan_seen_running = Some(id);
        } else if self.scan_seen_running == Some(id) {
            self.scan_end = Some((id, ScanProgress::StoppedEarly));
        } else if self
            .scan_sent_at
            .is_some_and(|t| t.elapsed().as_secs_f64() > UNSEEN_MOVE_S)
        {
            // Accepted but never seen running: not let run unwatched, in case it starts late.
            let stop = match self.driver.stop() {
                Ok(()) => "a stop was sent".to_owned(),
                Err(e) => format!("the stop could not be sent: {e}"),
            };
            self.said.push((
                super::status::Severity::Error,
                format!(
                    "The controller accepted scan run {id} but did not report it running within {UNSEEN_MOVE_S:.0} s: {stop}"
                ),
            ));
            self.scan_end = Some((id, ScanProgress::StoppedEarly));
        }
    }

    /// The motion the console watches while it runs, with its id: a move to the target (its
    /// route from where it started) or a scan run (its trajectory's waypoints).
    pub fn watched_motion(&self) -> Option<(u64, &[SuiteState])> {
        if let MoveStatus::Moving { id, .. } = self.status {
            return self.last_route.as_ref().map(|(_, r)| (id, r.as_slice()));
        }
        let id = self.scan?;
        let s = self.driver.state();
        (s.moving && s.move_id == Some(id)).then_some((id, self.scan_route.as_slice()))
    }

    /// Installs the collision check every move and scan run must pass.
    pub fn set_collision_hook(
        &mut self,
        hook: Option<Arc<dyn crate::carm::driver::CollisionHook>>,
    ) {
        self.driver.set_hook(hook.clone());
        self.hook = hook;
    }

    /// Stops all motion, and drops a route being checked (it is not sent).
    pub fn stop(&mut self) {
        if let Err(e) = self.try_stop() {
            let text = format!("Stop could not be sent: {e}");
            self.message = Some(text.clone());
            self.said.push((super::status::Severity::Error, text));
        }
    }

    /// Stops as [`Self::stop`] does, and returns the driver's refusal instead of showing it.
    pub fn try_stop(&mut self) -> Result<(), DriverError> {
        self.console_stop = false;
        if self.checking.take().is_some() {
            self.status = MoveStatus::Stopped("Stop pressed before the move was sent".into());
        }
        self.driver.stop()
    }

    /// Why the controller ended the last motion early, or why its link is down.
    pub fn fault(&self) -> Option<String> {
        self.driver.state().fault
    }

    /// Whether the last stop was the console's own (the move watch's), whose reason it said.
    pub fn stopped_by_the_console(&self) -> bool {
        self.console_stop
    }

    /// The driver (for the test run and the scan).
    pub fn driver_mut(&mut self) -> &mut Interlocked {
        &mut self.driver
    }

    /// Advances the built-in simulator and updates the status and the 3D view.
    pub fn tick(&mut self, dt: f64, scene: &mut Scene) {
        if let Some(c) = &self.clock {
            c.advance(dt * self.sim_speed);
        }
        self.poll_link();
        if let Some(done) = self.checking.as_mut().and_then(|c| c.poll())
            && let Some(check) = self.checking.take()
        {
            self.send_route(check, done);
        }
        let s = self.driver.state();
        self.note_scan_end(&s);
        if let MoveStatus::Moving { id, .. } = self.status {
            self.moved_s += dt
                * if self.clock.is_some() {
                    self.sim_speed
                } else {
                    1.0
                };
            // A controller over the link reports the move a moment after accepting it: it
            // has stopped only once it was seen running (or it never showed up).
            if s.moving && s.move_id == Some(id) {
                self.move_seen_running = Some(id);
            }
            let seen = self.move_seen_running == Some(id);
            let unseen_s = self.move_sent_at.map_or(0.0, |t| t.elapsed().as_secs_f64());
            if s.arrived == Some(id) && !s.moving {
                self.status = MoveStatus::Arrived;
            } else if seen && !s.moving && s.move_id.is_none() {
                self.status =
                    MoveStatus::Stopped(s.fault.clone().unwrap_or_else(|| "stopped".into()));
            } else if let Some(lost) = s.fault.as_deref().filter(|f| f.starts_with("link lost")) {
                // The controller is out of reach: the move is neither watched nor known to
                // have stopped.
                self.status =
                    MoveStatus::Stopped(format!("{lost}: where the C-arm stands is not known"));
            } else if !seen && unseen_s > UNSEEN_MOVE_S {
                // Not watched as running, so not let run: stopped in case it starts late.
                if let Err(e) = self.driver.stop() {
                    self.said.push((
                        super::status::Severity::Error,
                        format!("Stop could not be sent: {e}"),
                    ));
                }
                self.status = MoveStatus::Stopped(format!(
                    "the controller accepted move {id} but did not report it running within {UNSEEN_MOVE_S:.0} s{}",
                    s.fault
                        .as_ref()
                        .map_or_else(String::new, |f| format!(" ({f})"))
                ));
            }
        }
        let state = self.state();
        let view = self
            .view
            .get_or_insert_with(|| SuiteView::new(scene, &self.suite));
        view.update(scene, &self.suite, &state);
        if self.preview_drawn && self.preview.is_none() {
            // The animation ended: the ghost goes back to the refusal's contact, or away.
            self.preview_drawn = false;
            self.refusal_drawn = false;
        }
        self.draw_refusal(scene);
        if let (Some(view), Some(preview)) = (&self.view, &self.preview) {
            // A virtual pose is never drawn as the C-arm itself: an operator glancing at the
            // view while the sweep plays must not take it for a real motion.
            view.show_ghost(scene, &self.suite, Some(preview));
            self.preview_drawn = true;
        }
    }

    /// True while something moves (the UI keeps repainting), counting a move sent that the
    /// controller has not yet reported.
    pub fn is_moving(&self) -> bool {
        self.driver.state().moving
            || matches!(self.status, MoveStatus::Moving { id, .. } if self.move_seen_running != Some(id))
    }

    /// A one-line reachability verdict for the target.
    pub fn reachability(&self) -> Option<(bool, String)> {
        Some(match self.current_plan()? {
            Ok(p) => {
                let home = self.state();
                let moves: Vec<String> = self
                    .suite
                    .joint_names()
                    .iter()
                    .filter(|n| n.starts_with("table_"))
                    .filter_map(|n| {
                        let (a, b) = (self.suite.get(&home, n)?, self.suite.get(&p.state, n)?);
                        ((b - a).abs() > 0.005).then(|| {
                            format!(
                                "{} {:+.1} cm",
                                n.trim_start_matches("table_"),
                                (b - a) * 100.0
                            )
                        })
                    })
                    .collect();
                let table = if moves.is_empty() {
                    "the table stays".to_owned()
                } else {
                    format!("the table moves: {}", moves.join(", "))
                };
                (true, format!("Reachable; {table}"))
            }
            Err(e) => (false, explain(e)),
        })
    }
}

/// Turns a refusal into the operator's words ("table at lower limit: raise it 4 cm").
pub fn explain(e: &PlanError) -> String {
    match e {
        PlanError::Limit {
            joint,
            excess,
            direction,
            ..
        } if joint == "table_height" => {
            let verb = if *direction == "below" {
                "lower"
            } else {
                "higher"
            };
            format!(
                "Unreachable: the table would have to go {:.0} cm {verb} than it can. Move the patient or choose another target.",
                excess * 100.0
            )
        }
        PlanError::Limit {
            joint,
            amount,
            direction,
            which,
            ..
        } => {
            format!("Unreachable: {joint} would need {amount} {direction} its {which} limit")
        }
        other => other.to_string(),
    }
}
