//! The C-arm panel's controller link: connecting to an external controller over the link
//! protocol (on a named thread, so the UI never waits on the network), handing the panel's
//! driver over to it, and saying in the session's messages what the integration engineer and
//! the radiologist need afterwards: the link made or refused, and the link lost.
//!
//! Connecting is not offered while the C-arm moves: the motion runs on the driver it began on,
//! and replacing that driver mid-motion would leave it unwatched.

use std::sync::mpsc::sync_channel;
use std::time::Duration;

use super::CArmPanel;
use crate::app::status::Severity;
use crate::carm::driver::client::TcpLink;
use crate::carm::driver::{CArmDriver, Interlocked, JointLimit};

impl CArmPanel {
    /// The address and token the next **Connect** uses (as typed under Controller link).
    pub fn set_controller_link(&mut self, addr: &str, token: &str) {
        self.addr = addr.to_owned();
        self.token = token.to_owned();
    }

    /// Connects to the controller at the address set, on a named thread; the panel's driver is
    /// handed over when the link is made (see the messages). Not while the C-arm moves.
    pub fn connect(&mut self) {
        if self.is_moving() || self.connecting.is_some() {
            return;
        }
        let (tx, rx) = sync_channel(1);
        let (addr, token) = (self.addr.clone(), self.token.clone());
        let spawned = std::thread::Builder::new()
            .name("carm-connect".into())
            .spawn(move || {
                tx.send(TcpLink::connect(&addr, &token, Duration::from_secs(3)))
                    .ok();
            });
        match spawned {
            Ok(_) => self.connecting = Some(rx),
            Err(e) => self.said.push((
                Severity::Error,
                format!("The connection to the controller could not be started: {e}"),
            )),
        }
    }

    /// The external controller the panel drives, if it drives one (not the built-in simulator).
    pub fn controller(&self) -> Option<String> {
        self.clock.is_none().then(|| self.driver.describe())
    }

    /// What the panel said since the last call, for the session's messages.
    pub fn take_said(&mut self) -> Vec<(Severity, String)> {
        std::mem::take(&mut self.said)
    }

    /// Takes a finished connection attempt, and notices a link that was lost.
    pub(super) fn poll_link(&mut self) {
        if let Some(rx) = &self.connecting
            && let Ok(result) = rx.try_recv()
        {
            self.connecting = None;
            match result {
                Ok(link) => {
                    if let Some(why) = joints_differ(link.joints(), &self.suite.joint_names()) {
                        let text = format!("Connection to the {} refused: {why}", link.describe());
                        self.message = Some(text.clone());
                        self.said.push((Severity::Error, text));
                        return;
                    }
                    if self.is_moving() {
                        // A motion sent while the connection was being made runs on the
                        // driver that has it; handing over now would leave it unwatched.
                        let text = format!(
                            "Connection to the {} not taken: the C-arm was moving when it was made. Connect again once it stands",
                            link.describe()
                        );
                        self.message = Some(text.clone());
                        self.said.push((Severity::Error, text));
                        return;
                    }
                    let text = format!(
                        "Connected to {}: the C-arm and the table now move by it",
                        link.describe()
                    );
                    // A way checked for the driver before is not sent to this one.
                    if self.checking.take().is_some() {
                        self.status = super::MoveStatus::Refused(format!(
                            "Not sent: the C-arm now moves by the {}, and the way was checked before the link was made. Press Move to target again",
                            link.describe()
                        ));
                    }
                    self.message = Some(text.clone());
                    self.said.push((Severity::Info, text));
                    self.driver = Interlocked::new(Box::new(link));
                    self.driver.set_hook(self.hook.clone());
                    self.clock = None;
                    // The last driver's motions are not this one's: where it arrived or
                    // stopped says nothing of where this C-arm stands.
                    if !matches!(self.status, super::MoveStatus::Refused(_)) {
                        self.status = super::MoveStatus::Idle;
                    }
                    self.scan = None;
                    self.scan_end = None;
                    self.scan_seen_running = None;
                    self.scan_sent_at = None;
                    self.move_seen_running = None;
                    self.move_sent_at = None;
                    self.link_lost_said = false;
                    // A new link: its room is confirmed anew.
                    self.room_confirmed = None;
                }
                Err(e) => {
                    let text = format!("Connection to the controller at {} failed: {e}", self.addr);
                    self.message = Some(text.clone());
                    self.said.push((Severity::Error, text));
                }
            }
        }
        if self.clock.is_none()
            && !self.link_lost_said
            && let Some(fault) = self.driver.state().fault
            && fault.starts_with("link lost")
        {
            self.link_lost_said = true;
            self.message = Some(format!("Controller {fault}"));
            self.said.push((
                Severity::Error,
                format!(
                    "Controller {fault}; the C-arm can neither be moved nor stopped from the \
                     console (the controller stops a motion whose console is gone). Connect again \
                     under Controller link"
                ),
            ));
        }
    }

    /// The Controller link section: address, token, Connect, and the link's last word.
    pub(super) fn link_ui(&mut self, ui: &mut egui::Ui) {
        egui::CollapsingHeader::new("Controller link").show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.label("Address");
                ui.add(egui::TextEdit::singleline(&mut self.addr).desired_width(120.0));
            });
            ui.horizontal(|ui| {
                ui.label("Token");
                ui.add(
                    egui::TextEdit::singleline(&mut self.token)
                        .password(true)
                        .desired_width(120.0),
                );
            });
            let busy = self.connecting.is_some();
            let moving = self.is_moving();
            if ui
                .add_enabled(
                    !busy && !moving,
                    egui::Button::new(if busy { "Connecting…" } else { "Connect" }),
                )
                .on_disabled_hover_text(if moving {
                    "Not while the C-arm moves: the motion runs on the driver it began on"
                } else {
                    "Connecting"
                })
                .clicked()
            {
                self.connect();
            }
            if let Some(m) = &self.message {
                ui.label(m);
            }
            // Confirmed, the tick box is here, to withdraw it (unconfirmed, it stands under the
            // move's hold).
            if self.unconfirmed_room().is_none() {
                self.room_ui(ui);
            }
        });
    }
}

/// Why a controller whose joints are not the C-arm model's (`ours`, in its order) is not
/// driven: the collision check, the plan and the 3D view read the controller's positions in
/// the model's order, so a controller that names other joints, or the same in another order,
/// would have another pose checked than the one it is in.
fn joints_differ(theirs: &[JointLimit], ours: &[String]) -> Option<String> {
    let theirs: Vec<&str> = theirs.iter().map(|j| j.name.as_str()).collect();
    (theirs != ours).then(|| {
        format!(
            "its joints are {} and the C-arm model's are {}; the console drives only a controller with the model's joints, in the model's order",
            theirs.join(", "),
            ours.join(", ")
        )
    })
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::mpsc::{Receiver, sync_channel};
    use std::sync::{Arc, Mutex};

    use super::super::{MoveStatus, UNSEEN_MOVE_S};
    use super::*;
    use crate::carm::driver::{CArmState, DriverError, JointLimit, MoveRequest, TrajectoryRequest};

    /// A controller that accepts moves and never reports them running (or reports `state`).
    struct Silent {
        limits: Vec<JointLimit>,
        state: Arc<Mutex<CArmState>>,
        stopped: Arc<AtomicBool>,
    }

    impl CArmDriver for Silent {
        fn describe(&self) -> String {
            "controller at 192.0.2.1:7410".into()
        }
        fn joints(&self) -> &[JointLimit] {
            &self.limits
        }
        fn state(&self) -> CArmState {
            self.state.lock().unwrap().clone()
        }
        fn move_to(&mut self, _: &MoveRequest) -> Result<u64, DriverError> {
            Ok(1)
        }
        fn run_trajectory(&mut self, _: &TrajectoryRequest) -> Result<u64, DriverError> {
            Ok(2)
        }
        fn stop(&mut self) -> Result<(), DriverError> {
            self.stopped.store(true, Ordering::Relaxed);
            Ok(())
        }
        fn subscribe(&mut self) -> Receiver<CArmState> {
            sync_channel(1).1
        }
    }

    /// A panel driving `Silent`, with move 1 sent `ago_s` seconds ago.
    fn sent_ago(ago_s: f64, moving: bool) -> (CArmPanel, Arc<AtomicBool>) {
        let (panel, stopped, _) = sent_ago_with_state(ago_s, moving);
        (panel, stopped)
    }

    /// [`sent_ago`], with the controller's state to change.
    fn sent_ago_with_state(
        ago_s: f64,
        moving: bool,
    ) -> (CArmPanel, Arc<AtomicBool>, Arc<Mutex<CArmState>>) {
        let mut panel = CArmPanel::builtin(crate::carm::BuiltinCArm::Floor).unwrap();
        let home = panel.suite().flatten(&panel.suite().home());
        let limits = panel.driver.joints().to_vec();
        let stopped = Arc::new(AtomicBool::new(false));
        let state = CArmState {
            seq: 1,
            positions: home,
            moving,
            move_id: moving.then_some(1),
            ..Default::default()
        };
        let state = Arc::new(Mutex::new(state));
        panel.driver = Interlocked::new(Box::new(Silent {
            limits,
            state: state.clone(),
            stopped: stopped.clone(),
        }));
        panel.clock = None;
        panel.status = MoveStatus::Moving {
            id: 1,
            start_distance_m: 0.3,
        };
        panel.move_sent_at =
            std::time::Instant::now().checked_sub(std::time::Duration::from_secs_f64(ago_s));
        (panel, stopped, state)
    }

    #[test]
    fn a_move_whose_id_an_earlier_move_had_is_watched_until_it_runs() {
        let mut scene = crate::render3d::Scene::new();
        let (mut panel, stopped, state) = sent_ago_with_state(0.1, false);
        // Move 1 of the last link was seen running; this link's first move is 1 again, and
        // the controller has not reported it yet.
        panel.move_seen_running = Some(1);
        panel.begin_move(1, 0.3);
        panel.tick(0.05, &mut scene);
        assert!(
            matches!(panel.status, MoveStatus::Moving { id: 1, .. }),
            "{:?}",
            panel.status
        );
        assert!(panel.is_moving(), "sent, not yet reported: moving");
        assert!(!stopped.load(Ordering::Relaxed));
        // Reported running, then no longer: stopped.
        state.lock().unwrap().moving = true;
        state.lock().unwrap().move_id = Some(1);
        panel.tick(0.05, &mut scene);
        state.lock().unwrap().moving = false;
        state.lock().unwrap().move_id = None;
        panel.tick(0.05, &mut scene);
        assert!(
            matches!(panel.status, MoveStatus::Stopped(_)),
            "{:?}",
            panel.status
        );
    }

    #[test]
    fn an_external_controller_is_held_until_its_room_is_confirmed_for_this_source() {
        let (mut panel, _) = sent_ago(0.1, false);
        assert_eq!(
            panel.controller().as_deref(),
            Some("controller at 192.0.2.1:7410")
        );
        // Without a source, other holds speak (the target cannot be located).
        assert_eq!(panel.unconfirmed_room(), None);
        let sim = "the simulated suite: lab-radial (seed 2)";
        panel.set_room_source(Some(sim.into()));
        assert_eq!(
            panel.unconfirmed_room().as_deref(),
            Some(
                "the cameras show the simulated suite: lab-radial (seed 2), not the room of the controller at 192.0.2.1:7410. If its room is clear (a test bench), tick the box below"
            )
        );
        // Confirmed (what the tick box does) for this controller and this source only.
        panel.room_confirmed = Some(("controller at 192.0.2.1:7410".into(), sim.into()));
        assert_eq!(panel.unconfirmed_room(), None);
        panel.set_room_source(Some("the recording rec.mcap".into()));
        assert!(
            panel
                .unconfirmed_room()
                .is_some_and(|w| w.starts_with("the cameras show the recording rec.mcap")),
            "another source asks again"
        );
    }

    #[test]
    fn a_move_the_controller_never_reports_is_stopped_and_said_after_the_grace() {
        let mut scene = crate::render3d::Scene::new();
        // Within the grace: still moving, as far as the console knows.
        let (mut panel, stopped) = sent_ago(0.1, false);
        panel.tick(0.05, &mut scene);
        assert!(matches!(panel.status, MoveStatus::Moving { .. }));
        assert!(
            panel.is_moving(),
            "a move sent and not yet reported counts as moving"
        );
        assert!(!stopped.load(Ordering::Relaxed));
        // After it: stopped (sent to the controller too), saying why.
        let (mut panel, stopped) = sent_ago(UNSEEN_MOVE_S + 0.5, false);
        panel.tick(0.05, &mut scene);
        let MoveStatus::Stopped(why) = &panel.status else {
            panic!("{:?}", panel.status);
        };
        assert!(
            why.starts_with(
                "the controller accepted move 1 but did not report it running within 2 s"
            ),
            "{why}"
        );
        assert!(stopped.load(Ordering::Relaxed), "the stop was sent");
        assert!(!panel.is_moving());
        // Seen running, the grace does not apply.
        let (mut panel, stopped) = sent_ago(UNSEEN_MOVE_S + 0.5, true);
        panel.tick(0.05, &mut scene);
        assert!(matches!(panel.status, MoveStatus::Moving { .. }));
        assert!(!stopped.load(Ordering::Relaxed));
    }

    #[test]
    fn a_scan_run_the_controller_never_reports_is_stopped_after_the_grace() {
        let mut scene = crate::render3d::Scene::new();
        let (mut panel, stopped) = sent_ago(0.1, false);
        panel.status = MoveStatus::Arrived;
        panel.scan = Some(2);
        panel.scan_sent_at = Some(std::time::Instant::now());
        panel.tick(0.05, &mut scene);
        assert_eq!(
            panel.scan_progress(),
            Some(super::super::ScanProgress::Running)
        );
        assert!(!stopped.load(Ordering::Relaxed));
        panel.scan_sent_at = std::time::Instant::now()
            .checked_sub(std::time::Duration::from_secs_f64(UNSEEN_MOVE_S + 0.5));
        panel.tick(0.05, &mut scene);
        assert_eq!(
            panel.scan_progress(),
            Some(super::super::ScanProgress::StoppedEarly)
        );
        assert!(stopped.load(Ordering::Relaxed), "the stop was sent");
        let said = panel.take_said();
        assert!(
            said.iter().any(|(_, t)| t.starts_with(
                "The controller accepted scan run 2 but did not report it running within 2 s: a stop was sent"
            )),
            "{said:?}"
        );
    }

    #[test]
    fn a_move_whose_link_is_lost_is_not_left_moving() {
        let mut scene = crate::render3d::Scene::new();
        let (mut panel, _, state) = sent_ago_with_state(0.5, true);
        panel.tick(0.05, &mut scene);
        assert!(matches!(panel.status, MoveStatus::Moving { .. }));
        // The link is lost mid-move: the state keeps the move's id, no longer moving.
        {
            let mut s = state.lock().unwrap();
            s.fault = Some("link lost: no state from the controller for 1.0 s".into());
            s.moving = false;
        }
        panel.tick(0.05, &mut scene);
        let MoveStatus::Stopped(why) = &panel.status else {
            panic!("{:?}", panel.status);
        };
        assert_eq!(
            why,
            "link lost: no state from the controller for 1.0 s: where the C-arm stands is not known"
        );
    }

    #[test]
    fn a_controller_with_other_joints_or_another_order_is_named() {
        let panel = CArmPanel::builtin(crate::carm::BuiltinCArm::Floor).unwrap();
        let ours = panel.suite().joint_names();
        let mut theirs = panel.driver.joints().to_vec();
        assert_eq!(joints_differ(&theirs, &ours), None);
        theirs.swap(0, 1);
        let why = joints_differ(&theirs, &ours).unwrap();
        assert!(
            why.starts_with(&format!("its joints are {}, {}", ours[1], ours[0])),
            "{why}"
        );
        theirs.pop();
        assert!(joints_differ(&theirs, &ours).is_some());
    }
}
