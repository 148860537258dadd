//! The clinical workflow across the panels: the live patient model's targets feed the body
//! map, a picked region becomes the C-arm's target, arrival starts the virtual test run, a
//! changed room runs it again, and "Start scan" goes through the interlocks. The collision hook
//! on the driver checks every move and scan run against the dense room cloud the C-arm was last
//! seen in.

use std::sync::Arc;

use super::ConsoleApp;
use super::body_map::protocol_for;
use super::carm_panel::{MoveStatus, ScanProgress};
use super::status::Severity;
use super::vtr_panel::VtrAction;
use crate::body::RoiId;
use crate::carm::system::SuiteState;
use crate::cloud::PointCloud;
use crate::vtr::hook::VtrHook;
use crate::vtr::{Verdict, VtrConfig};

/// The layer of the picked target's marker.
pub const TARGET_LAYER: &str = "33-picked-target";

/// The workflow's own state.
#[derive(Default)]
pub struct Flow {
    /// The picker.
    pub body_map: super::body_map::BodyMap,
    /// The test run.
    pub vtr: super::vtr_panel::VtrPanel,
    pub(super) vtr_pending: bool,
    was_arrived: bool,
    last_move: Option<u64>,
    equipment_seen: Vec<bool>,
    recalibrations_seen: u64,
    pub(super) following: super::target_follow::Following,
    /// The watch over the way ahead while the C-arm moves.
    pub watch: super::move_watch::MoveWatch,
    /// What the operator was told of joints the cameras keep seeing elsewhere.
    pub(super) contests: super::contest_notice::ContestNotice,
    /// What the messages last said of the patient position.
    pub(super) position_seen: super::patient_position::PositionSeen,
    /// Operator actions that advanced the workflow (pick, move, start scan, overrides).
    pub interactions: usize,
    /// How long the camera source has been paused, real seconds summed over the console's
    /// frames (0 while it runs).
    pub(super) paused_s: f64,
    /// The newest frameset the console has seen, and for how long it has been the newest (real
    /// seconds summed over the console's frames, as the move watch counts its silence).
    newest_frameset: Option<u64>,
    pub(super) newest_for_s: f64,
    /// The scan run was sent.
    pub scan_sent: bool,
    /// The scan run whose end the status bar has said.
    scan_done_said: Option<u64>,
    /// The motions said in the messages.
    motion_log: super::motion_log::MotionLog,
    /// The motion the move watch stopped, while the controller still reports it running (a
    /// scan run slowing down), and the seconds since the stop was last sent: it is not watched
    /// and said again on every frame, the stop is sent again once a second.
    pub(super) watch_stopped: Option<(u64, f64)>,
    /// The collision regions the operator accepted when overriding the test run (room-frame
    /// boxes, metres): the move watch does not stop that scan run for what meets them.
    pub(super) accepted_m: Arc<Vec<super::move_watch::Box3>>,
}

/// True when two poses agree to within 10 µm / 10 µrad per joint.
fn same_pose(a: &SuiteState, b: &SuiteState) -> bool {
    let close = |x: &[f64], y: &[f64]| {
        x.len() == y.len() && x.iter().zip(y).all(|(p, q)| (p - q).abs() < 1e-5)
    };
    close(&a.carm, &b.carm) && close(&a.table, &b.table)
}

impl ConsoleApp {
    /// Installs the collision hook on the C-arm driver, and the time the route check may spend
    /// on other ways (called when a C-arm panel is set up).
    pub(super) fn install_collision_hook(&mut self) {
        if let Some(c) = &mut self.carm {
            c.set_other_ways_budget(self.other_ways_budget);
            let (hook, slot) = VtrHook::new(c.suite_arc(), VtrConfig::default());
            c.set_collision_hook(Some(Arc::new(hook)));
            self.hook_cloud = Some(slot);
        }
    }

    /// Picks a target on the live patient; the C-arm panel plans to it.
    pub fn pick_target(&mut self, id: RoiId) -> Result<(), String> {
        let snap = self
            .live
            .as_ref()
            .and_then(|l| l.latest())
            .cloned()
            .ok_or("no patient model yet: the target cannot be located")?;
        let carm = self.carm.as_mut().ok_or("no C-arm model loaded")?;
        let (target, radius95_m) = super::target_follow::locate(&snap, carm, id)?;
        // With the C-arm at a target, the cameras see the patient partly through it, and the
        // model is less sure there (see target_follow).
        let over_the_patient =
            matches!(carm.status, MoveStatus::Arrived | MoveStatus::OffTarget(_));
        let p = target.position;
        carm.set_target(Some(target));
        self.flow.body_map.picked = Some(id);
        self.flow.following = super::target_follow::Following::picked(
            super::target_follow::joints_on_table(&snap, carm),
        );
        self.flow.interactions += 1;
        self.flow.vtr.invalidate(&mut self.scene);
        super::target_follow::show_marker(self, radius95_m);
        self.status.push(
            Severity::Info,
            format!(
                "Target: {} at ({:.3}, {:.3}, {:.3}) m, protocol {}",
                id.label(),
                p.x,
                p.y,
                p.z,
                protocol_for(id)
            ),
        );
        if over_the_patient {
            self.status.push(
                Severity::Warning,
                format!(
                    "The {} was picked with the C-arm over the patient: the cameras see the patient partly through it there, and the model placed a target 3 to 5 cm off in the tests. Check the target before the move",
                    id.label().to_lowercase()
                ),
            );
        }
        Ok(())
    }

    /// Opens a source (a simulated scenario or a recording) in place of the current one; the
    /// C-arm panel follows a simulated source's C-arm.
    ///
    /// Refused while the C-arm or the table moves: the motion's watch needs the cameras it began
    /// with, and the C-arm panel would be replaced under it.
    pub fn open_source(&mut self, spec: super::source::SourceSpec, inline: bool) {
        if self.carm.as_ref().is_some_and(|c| c.is_moving()) {
            self.status.push(
                Severity::Warning,
                "The source was not changed: the C-arm is moving, and its watch needs the \
                 cameras it began with. Change it once the C-arm is at rest",
            );
            return;
        }
        match super::live::LiveInput::open(spec, inline) {
            Ok(l) => {
                if !self.unsaved_poses.is_empty() {
                    self.status.push(
                        Severity::Warning,
                        format!(
                            "The recalibrated pose of {} was not saved: it went with the previous source",
                            self.unsaved_poses.join(", ")
                        ),
                    );
                    self.unsaved_poses.clear();
                }
                self.status
                    .push(Severity::Info, format!("Source: {}", l.label()));
                if let Some(n) = l.notice() {
                    self.status.push(Severity::Warning, n.to_owned());
                }
                self.source_error = None;
                let panel = l.carm_panel();
                if panel.is_some()
                    && let Some(linked) = self.carm.as_ref().and_then(|c| c.controller())
                {
                    self.status.push(
                        Severity::Warning,
                        format!(
                            "The link to the {linked} was closed: the new source brings its own simulated C-arm. Connect again under Controller link"
                        ),
                    );
                }
                self.live = Some(l);
                // A target belongs to the patient it was picked on.
                if let Some(c) = &mut self.carm {
                    c.set_target(None);
                }
                self.flow = Flow::default();
                self.scene.remove(TARGET_LAYER);
                self.scene.remove(super::vtr_panel::COLLISION_LAYER);
                // A new source brings a C-arm panel (and its hook), or the panel kept gets a
                // new hook: its cloud is the new source's (none until the first, and every
                // move is refused meanwhile), and a check made on the old one does not stand.
                match panel {
                    Some(p) => self.set_carm(p),
                    None => self.install_collision_hook(),
                }
            }
            Err(e) => {
                self.status.push(
                    Severity::Error,
                    format!("The source could not be opened: {e}"),
                );
                // A source that runs keeps running; without one, the failure stays on screen.
                if self.live.is_none() {
                    self.source_error = Some(e.to_string());
                }
            }
        }
    }

    /// Presses "Move to target" (counted as an operator action).
    pub fn move_to_target(&mut self) {
        if let Some(c) = &mut self.carm {
            c.move_to_target();
        }
    }

    /// The watch over the way ahead while the C-arm moves.
    pub fn move_watch(&mut self) -> &mut super::move_watch::MoveWatch {
        &mut self.flow.watch
    }

    /// Runs the test again.
    pub fn run_test_again(&mut self) {
        self.flow.vtr_pending = true;
    }

    /// The room cloud the collision check of the next move or scan run is made against: the
    /// newest one in sync with the C-arm, from the source open now (`None`: none yet, and every
    /// motion is refused).
    pub fn collision_cloud(&self) -> Option<Arc<PointCloud>> {
        self.hook_cloud.as_ref()?.read().ok()?.clone()
    }

    /// The test run panel.
    pub fn vtr_panel(&self) -> &super::vtr_panel::VtrPanel {
        &self.flow.vtr
    }

    /// Operator actions so far.
    pub fn interactions(&self) -> usize {
        self.flow.interactions
    }

    /// One UI frame of the workflow: hook cloud, arrival, re-runs, animation. `dt` is the
    /// animation's step (capped), `wall_dt` the real seconds since the last frame (for how long
    /// the source was paused or silent).
    pub(super) fn flow_tick(&mut self, dt: f64, wall_dt: f64) {
        self.flow.paused_s = match &self.live {
            Some(l) if l.is_paused() => self.flow.paused_s + wall_dt,
            _ => 0.0,
        };
        let newest = self
            .live
            .as_ref()
            .and_then(|l| l.latest())
            .map(|s| s.frameset.index);
        if newest == self.flow.newest_frameset {
            self.flow.newest_for_s += wall_dt;
        } else {
            self.flow.newest_frameset = newest;
            self.flow.newest_for_s = 0.0;
            let contested = self
                .live
                .as_ref()
                .and_then(|l| l.latest())
                .and_then(|s| s.patient.as_ref())
                .map(|p| p.contested_m.clone());
            if let Some(said) = contested.and_then(|c| self.flow.contests.observe(&c)) {
                self.status.push(said.0, said.1);
            }
            self.position_tick();
        }
        self.follow_tick();
        let Some(carm) = &mut self.carm else { return };
        let state = carm.state();
        let synced = self
            .live
            .as_ref()
            .and_then(|l| l.in_sync())
            .filter(|s| s.captured.as_ref().is_some_and(|c| same_pose(c, &state)))
            .cloned();
        if let Some(slot) = &self.hook_cloud
            && let Ok(mut w) = slot.write()
        {
            *w = synced.as_ref().map(|s| s.obstacle_cloud.clone());
        }
        self.watch_the_way(wall_dt);
        let Some(carm) = &mut self.carm else { return };
        // Once per scan run, also one that ended before a frame saw it run (a fixed view).
        if carm.scan_progress() == Some(ScanProgress::Done) && carm.scan != self.flow.scan_done_said
        {
            self.flow.scan_done_said = carm.scan;
            self.status.push(
                Severity::Info,
                format!(
                    "Scan {} done",
                    carm.protocol().map_or("", |p| p.name.as_str())
                ),
            );
        }
        // Each change of the move and a scan's early end, in the messages (the console's own
        // stops said theirs when it made them).
        let own_stop = carm.stopped_by_the_console();
        let moved = self
            .flow
            .motion_log
            .change(&carm.status, carm.target().map(|t| t.label.as_str()))
            .filter(|_| !(own_stop && matches!(carm.status, MoveStatus::Stopped(_))));
        let fault = carm.fault();
        let scan_ended = self
            .flow
            .motion_log
            .scan_end(
                carm.scan,
                carm.scan_progress(),
                carm.protocol().map_or("", |p| p.name.as_str()),
                fault.as_deref(),
            )
            .filter(|_| !own_stop);
        let link = carm.take_said();
        for (severity, text) in link.into_iter().chain(moved).chain(scan_ended) {
            self.status.push(severity, text);
        }
        if let MoveStatus::Moving { id, .. } = carm.status
            && self.flow.last_move != Some(id)
        {
            // The operator pressed "Move to target".
            self.flow.last_move = Some(id);
            self.flow.interactions += 1;
        }
        let arrived = carm.status == MoveStatus::Arrived;
        if arrived && !self.flow.was_arrived {
            self.flow.vtr_pending = true;
        }
        if !arrived && self.flow.was_arrived {
            self.flow.vtr.invalidate(&mut self.scene);
        }
        self.flow.was_arrived = arrived;
        // A camera recalibrated: the test run made without it runs again with it.
        if let Some(l) = &self.live
            && l.recalibrations != self.flow.recalibrations_seen
        {
            self.flow.recalibrations_seen = l.recalibrations;
            if arrived && self.flow.vtr.outcome.is_some() {
                self.flow.vtr.invalidate(&mut self.scene);
                self.flow.vtr_pending = true;
            }
        }
        if let Some(l) = &self.live
            && l.equipment_on != self.flow.equipment_seen
        {
            if !self.flow.equipment_seen.is_empty() && arrived {
                self.flow.vtr.invalidate(&mut self.scene);
                self.flow.vtr_pending = true;
            }
            self.flow.equipment_seen = l.equipment_on.clone();
        }
        // Not while the C-arm moves (a scan run): the run waits, and leaves the cores to the
        // move watch.
        if self.flow.vtr_pending
            && !self.flow.vtr.running()
            && !carm.is_moving()
            && let Some(snap) = &synced
            && let Some(protocol) = carm.protocol().cloned()
        {
            self.flow.vtr_pending = false;
            let left_out: Vec<String> = snap
                .camera_checks
                .iter()
                .filter(|c| c.verdict == crate::calib::watch::Verdict::Moved)
                .map(|c| c.camera.clone())
                .collect();
            let doubted = snap
                .patient
                .as_ref()
                .map(|p| super::camera_use::doubted(&p.camera_use))
                .unwrap_or_default()
                .into_iter()
                .filter(|(name, _)| !left_out.contains(name))
                .collect();
            self.flow.vtr.start(
                snap.obstacle_cloud.clone(),
                carm.suite_arc(),
                state,
                protocol,
                left_out,
                doubted,
            );
        }
        if self.flow.vtr.poll(&mut self.scene)
            && let Some(o) = &self.flow.vtr.outcome
        {
            let n = o.result.regions.iter().filter(|g| g.confirmed).count();
            match o.result.verdict {
                Verdict::Clear if !o.cameras_doubted.is_empty() => self.status.push(
                    Severity::Warning,
                    format!(
                        "Virtual test run clear, but {} disagreed with the other cameras ({:.0} ms): confirm before the scan",
                        super::camera_use::doubted_text(&o.cameras_doubted),
                        o.compute_ms
                    ),
                ),
                Verdict::Clear if !o.cameras_left_out.is_empty() => self.status.push(
                    Severity::Warning,
                    format!(
                        "Virtual test run clear without {} ({:.0} ms): confirm before the scan",
                        o.cameras_left_out.join(", "),
                        o.compute_ms
                    ),
                ),
                Verdict::Clear => self.status.push(
                    Severity::Info,
                    format!("Virtual test run clear ({:.0} ms)", o.compute_ms),
                ),
                Verdict::Collision => self.status.push(
                    Severity::Warning,
                    format!(
                        "Virtual test run: {}; Start scan is held",
                        crate::util::count(n, "collision region")
                    ),
                ),
            }
        }
        carm.preview = self.flow.vtr.animate(dt);
    }

    /// The body map and the test run panel, in the workflow panel.
    pub(super) fn flow_panels(&mut self, ui: &mut egui::Ui) {
        ui.heading("Pick region");
        let patient = self
            .live
            .as_ref()
            .and_then(|l| l.latest())
            .and_then(|s| s.patient.clone());
        let located = |id: RoiId| patient.as_ref().is_some_and(|p| p.target(id).is_some());
        // Once a test run is under way or done, its findings need the room below the map.
        let compact = self.flow.vtr.running() || self.flow.vtr.outcome.is_some();
        if let Some(id) = self.flow.body_map.ui(ui, &located, compact)
            && let Err(e) = self.pick_target(id)
        {
            self.status.push(Severity::Warning, e);
        }
        ui.separator();
        ui.heading("Virtual test run");
        let can_scan = self
            .carm
            .as_ref()
            .is_some_and(|c| c.status == MoveStatus::Arrived);
        self.flow.vtr.held = self.scan_held();
        match self.flow.vtr.ui(ui, can_scan) {
            VtrAction::None => {}
            VtrAction::RunAgain => self.run_test_again(),
            VtrAction::StartScan(overridden) => self.start_scan(overridden),
            VtrAction::Frame(min, max) => self.viewport.camera.fit(min, max),
        }
    }

    /// Why Start scan is held, if it is: no camera source, the source paused or silent for
    /// more than [`super::target_follow::SILENT_S`] (the run would be checked against an old
    /// room and start blind), or an external controller's room not confirmed.
    fn scan_held(&self) -> Option<String> {
        let Some(live) = &self.live else {
            return Some("no camera source: the room is not watched".into());
        };
        super::target_follow::hold_reason(self.flow.paused_s, live.silent_for_s(), true, None)
            .or_else(|| self.carm.as_ref().and_then(|c| c.unconfirmed_room()))
    }

    /// Sends the protocol's rotation to the C-arm through the interlocks.
    pub fn start_scan(&mut self, override_collision: bool) {
        if let Some(why) = self.scan_held() {
            self.status
                .push(Severity::Warning, format!("Start scan is held: {why}"));
            return;
        }
        if self.flow.vtr.running() {
            self.status.push(
                Severity::Warning,
                "Start scan is held: the virtual test run is running again, its new outcome first",
            );
            return;
        }
        let Some(o) = self.flow.vtr.outcome.clone() else {
            self.status
                .push(Severity::Warning, "Start scan: no virtual test run yet");
            return;
        };
        if o.result.verdict == Verdict::Collision && !override_collision {
            self.status.push(
                Severity::Warning,
                "Start scan is held while a collision stands",
            );
            return;
        }
        // The cameras the test run lacked or could not trust: "cam1 left out, cam2 in doubt".
        let left_out = o
            .cameras_left_out
            .iter()
            .map(|name| format!("{name} left out"))
            .chain(
                o.cameras_doubted
                    .iter()
                    .map(|(name, _)| format!("{name} in doubt")),
            )
            .collect::<Vec<_>>()
            .join(", ");
        if !left_out.is_empty() && !override_collision && !self.flow.vtr.partial_confirmed {
            self.status.push(
                Severity::Warning,
                format!("Start scan is held: the test run ran with {left_out}; confirm it first"),
            );
            return;
        }
        let Some(carm) = &mut self.carm else { return };
        self.flow.interactions += 1;
        if !left_out.is_empty() && !override_collision {
            self.status.push(
                Severity::Warning,
                format!(
                    "CONFIRMED: the operator started the scan although the virtual test run ran with {left_out}"
                ),
            );
        }
        if override_collision {
            self.status.push(
                Severity::Warning,
                format!(
                    "OVERRIDE: the operator confirmed the scan despite {} of the virtual test run; the cameras watch the run for anything else in its way",
                    crate::util::count(
                        o.result.regions.iter().filter(|g| g.confirmed).count(),
                        "collision region"
                    )
                ),
            );
        }
        // The regions the panel listed (the confirmed ones): what the operator saw and accepted,
        // piece by piece (a region's own box also covers the space between its pieces).
        self.flow.accepted_m = Arc::new(if override_collision {
            o.result
                .regions
                .iter()
                .filter(|g| g.confirmed)
                .flat_map(|g| g.piece_boxes())
                .collect()
        } else {
            Vec::new()
        });
        let accepted = override_collision.then(|| self.flow.accepted_m.to_vec());
        match carm.run_scan(&o.trajectory, accepted) {
            Ok(id) => {
                self.flow.scan_sent = true;
                self.status.push(
                    Severity::Info,
                    format!("Scan {} started (run {id})", o.protocol),
                );
            }
            Err(e) => self.status.push(
                Severity::Error,
                format!(
                    "The scan was refused: {}",
                    super::motion_log::plain_reason(&e.to_string())
                ),
            ),
        }
    }
}
