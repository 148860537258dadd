//! The picked target stays the patient's: it moves with the table, follows the live patient
//! model until the C-arm is sent, and "Move to target" is held while the cameras cannot vouch
//! for it.
//!
//! A target picked on the body map is a point on the patient at the moment of the pick. Three
//! things can make it wrong before the C-arm gets there, and each is handled here:
//! - the table moves: the target is kept on the table top ([`Target::on_table`]), so it moves
//!   with the table;
//! - the patient moves: until a move is sent, each new patient model relocates the target when
//!   it has moved more than [`FOLLOW_M`] (less is the model's own jitter, and the pick stands),
//!   and then on every frameset for [`SETTLE_FRAMESETS`] more, until the patient has settled;
//! - the model stops being current: the cameras send no frames for [`SILENT_S`], or (before
//!   the move) the model no longer locates the target. Then "Move to target" is held, with the
//!   reason, until it is current again.
//!
//! Once a move is sent, the target stays where it is on the table: with the C-arm at the
//! target, the cameras see it partly through the C-arm, and the model is not to be trusted
//! there (measured in `tests/workflow_ui.rs`: on arrival at the radial artery, the model put it
//! 3.3–4.7 cm from the isocenter while the truth was 1.1 cm from it). After the arrival, a table
//! or C-arm moved by hand that takes the isocenter more than [`DRIFT_M`] off the target turns
//! the arrival into "off target": the test run is void, the scan is held, and "Move to target"
//! puts it right. That check is the joints' kinematics, not the cameras, so it cannot raise a
//! false alarm. A patient who moves on the table after the arrival is caught by a comparison of
//! the model with itself, which the C-arm's occlusion does not bias ([`super::patient_watch`]):
//! the target moves with the patient, and the arrival turns "off target" in the same way.

use super::ConsoleApp;
use super::carm_panel::{CArmPanel, MoveStatus, Target};
use super::patient_watch::{Moved, PatientWatch, displacement};
use super::source::Snapshot;
use super::status::Severity;
use crate::body::RoiId;
use crate::render3d::primitives;

/// Before the move, the target follows the patient model when it has moved this much, metres.
/// Less is the model's own jitter: on the default scenario, still, the target moved 6–12 mm
/// from one frameset to the next.
pub const FOLLOW_M: f64 = 0.02;

/// After the arrival, the isocenter is off target when it is this far from the target (moved
/// with the table), metres.
pub const DRIFT_M: f64 = 0.02;

/// Once the target has followed a motion, it follows every frameset for this many more, so
/// that it ends where the patient settled and not [`FOLLOW_M`] short of it.
pub const SETTLE_FRAMESETS: usize = 10;

/// The cameras' frames may be this old before the move is held, seconds.
pub const SILENT_S: f64 = 2.0;

/// Why the C-arm is held once the camera source has been paused for more than [`SILENT_S`]
/// (`paused_s`, real seconds summed over the console's frames).
pub fn paused_hold(paused_s: f64) -> Option<String> {
    (paused_s > SILENT_S).then(|| {
        format!(
            "the camera source has been paused for {paused_s:.0} s: press Play (Space), so that the cameras see the room before the C-arm moves"
        )
    })
}

/// The following's own state, in the workflow's.
#[derive(Clone, Debug, Default)]
pub struct Following {
    /// The frameset last looked at.
    seen: Option<u64>,
    /// A move was sent since the pick: the target no longer follows the model.
    sent: bool,
    /// Where the marker was drawn, and its radius, metres.
    marker: Option<(nalgebra::Point3<f64>, f64)>,
    /// Framesets left in which the target follows the model whatever the distance: after a
    /// motion, until the patient has settled.
    settling: usize,
    /// After the arrival: the patient model compared with itself.
    pub watch: PatientWatch,
    /// The patient model's joints on the table top when the target was last placed (picked,
    /// or moved to follow the model): what tells a patient who moved as a whole from a target
    /// the model places anew.
    pub(super) body_at_target: Option<Vec<Option<nalgebra::Point3<f64>>>>,
}

impl Following {
    /// A target just picked, with the patient model's joints on the table top then.
    pub(super) fn picked(body: Option<Vec<Option<nalgebra::Point3<f64>>>>) -> Self {
        Self {
            body_at_target: body,
            ..Self::default()
        }
    }
}

/// What the status bar says when the target follows the patient model before the move: the
/// target `moved_m` from where it was, and the body as a whole `body` (the joints' median
/// displacement since the target was placed, when enough joints were located both times). The
/// patient is said to have moved only when the body did: a target the model places anew while
/// the body stays (an arm that moved, or the model's estimate of a target the cameras see
/// badly) is said to be that.
pub fn follow_message(label: &str, moved_m: f64, body: Option<Moved>) -> String {
    match body {
        Some(b) if b.median_m > FOLLOW_M => format!(
            "The patient moved {:.1} cm on the table: the target follows, {:.1} cm from where it was",
            b.median_m * 100.0,
            moved_m * 100.0
        ),
        Some(b) => format!(
            "The patient model now places the {} {:.1} cm from where it was, the body as a whole {:.1} cm: the target follows the model",
            label.to_lowercase(),
            moved_m * 100.0,
            b.median_m * 100.0
        ),
        None => format!(
            "The patient model now places the {} {:.1} cm from where it was: the target follows the model",
            label.to_lowercase(),
            moved_m * 100.0
        ),
    }
}

/// The largest 95 % radius of a target the console positions the C-arm by, metres: beyond it
/// the model cannot vouch for the target (a fit that barely constrains it).
pub const MAX_TARGET_RADIUS_M: f64 = 0.15;

/// `id` located on a snapshot's patient model: the console's target, with the table state the
/// frameset was captured at, and the text that says what it is.
///
/// Refused while the cameras see the patient lying the other way round from the position set
/// and the operator has not kept it ([`crate::track::position::PositionCheck::hold`]): the
/// model then has the head at the feet.
pub fn locate(snap: &Snapshot, carm: &CArmPanel, id: RoiId) -> Result<(Target, f64), String> {
    let patient = snap
        .patient
        .as_ref()
        .ok_or("no patient model yet: the target cannot be located")?;
    if let Some(why) = patient.position.hold() {
        return Err(why);
    }
    let t = patient
        .target(id)
        .ok_or_else(|| format!("{} is not located on the patient model", id.label()))?;
    let seen_in_depth = match id {
        RoiId::HeadTop if patient.crown.is_some() => ", on the crown seen in depth",
        RoiId::RadialArteryRight if patient.forearms[0].is_some() => {
            ", on the forearm seen in depth"
        }
        RoiId::RadialArteryLeft if patient.forearms[1].is_some() => {
            ", on the forearm seen in depth"
        }
        _ => "",
    };
    // Widened by the joints the cameras keep seeing elsewhere (the tracker did it; not a
    // target placed on depth): say so.
    let doubted = match crate::track::contest::doubt_text(id, &patient.contested_m) {
        Some(d) if seen_in_depth.is_empty() => format!(", widened: {d}"),
        _ => String::new(),
    };
    let p = t.location.position;
    let position = nalgebra::Point3::new(p.x, p.y, p.z);
    if !position.coords.iter().all(|c| c.is_finite()) || !t.radius95_m.is_finite() {
        return Err(format!(
            "the patient model gives the {} no finite place or uncertainty: the target cannot be located",
            id.label().to_lowercase()
        ));
    }
    if t.radius95_m > MAX_TARGET_RADIUS_M {
        return Err(format!(
            "the patient model places the {} only within ±{:.0} cm (95 %), more than the {:.0} cm the console positions the C-arm by: check that the cameras see the patient",
            id.label().to_lowercase(),
            t.radius95_m * 100.0,
            MAX_TARGET_RADIUS_M * 100.0
        ));
    }
    let on_table = room_from_table(snap, carm).map(|r| r.inverse_transform_point(&position));
    let protocol = super::body_map::protocol_for(id).to_owned();
    Ok((
        Target {
            label: format!(
                "{} (±{:.1} cm, 95 %{seen_in_depth}{doubted})",
                id.label(),
                t.radius95_m * 100.0
            ),
            position,
            on_table,
            protocol,
        },
        t.radius95_m,
    ))
}

/// The table top's frame at the pose a snapshot was captured with (`None` without a captured
/// pose or a table model).
fn room_from_table(snap: &Snapshot, carm: &CArmPanel) -> Option<nalgebra::Isometry3<f64>> {
    let suite = carm.suite();
    suite.patient_surface(&suite.pose(snap.captured.as_ref()?))
}

/// A snapshot's consolidated joints on the table top it was captured with (`None` without a
/// patient model, a captured pose or a table model).
pub(super) fn joints_on_table(
    snap: &Snapshot,
    carm: &CArmPanel,
) -> Option<Vec<Option<nalgebra::Point3<f64>>>> {
    let patient = snap.patient.as_ref()?;
    let room_from_table = room_from_table(snap, carm)?;
    Some(
        patient
            .joints
            .iter()
            .map(|j| j.map(|p| room_from_table.inverse_transform_point(&p.into())))
            .collect(),
    )
}

/// Why "Move to target" is held, if it is: the camera source paused for more than [`SILENT_S`]
/// (`paused_s`; the room cloud the move would be checked against is that
/// old, and nothing would watch the way), the cameras silent for more than [`SILENT_S`]
/// (`silent_s`, None while paused), or, before a move was sent since the pick (`sent`), the
/// patient model not locating the target (`lost`, why).
pub fn hold_reason(
    paused_s: f64,
    silent_s: Option<f64>,
    sent: bool,
    lost: Option<String>,
) -> Option<String> {
    if let Some(why) = paused_hold(paused_s) {
        return Some(why);
    }
    match silent_s {
        Some(s) if s > SILENT_S => Some(format!(
            "the cameras have sent no frame for {s:.0} s, so the target cannot be confirmed"
        )),
        _ if sent => None,
        _ => lost,
    }
}

/// Shows the target's marker where it is in the room now, as large as its 95 % radius.
pub fn show_marker(app: &mut ConsoleApp, radius95_m: f64) {
    let Some(p) = app.carm.as_ref().and_then(|c| c.target_room()) else {
        return;
    };
    app.flow.following.marker = Some((p, radius95_m));
    app.scene.set(
        super::flow::TARGET_LAYER,
        primitives::marker(
            glam::Vec3::new(p.x as f32, p.y as f32, p.z as f32),
            (radius95_m as f32).max(0.012),
            [60, 200, 255, 170],
        ),
    );
}

impl ConsoleApp {
    /// One UI frame of the target's following: the hold, the arrival's check, and (before the
    /// move) the newest patient model.
    pub(super) fn follow_tick(&mut self) {
        if let Some(c) = &mut self.carm {
            c.set_room_source(self.live.as_ref().map(|l| format!("the {}", l.label())));
        }
        let Some(id) = self.flow.body_map.picked else {
            if let Some(c) = &mut self.carm {
                c.set_hold(None);
                c.watching_patient = false;
            }
            return;
        };
        if let Some(c) = &self.carm
            && matches!(c.status, MoveStatus::Moving { .. })
        {
            self.flow.following.sent = true;
        }
        // The marker rides with the table.
        if let (Some((drawn, radius95_m)), Some(now)) = (
            self.flow.following.marker,
            self.carm.as_ref().and_then(|c| c.target_room()),
        ) && (now - drawn).norm() > 1e-3
        {
            show_marker(self, radius95_m);
        }
        if let Some(c) = &mut self.carm {
            c.watching_patient = self.live.is_some();
        }
        let (Some(live), Some(carm)) = (&self.live, &mut self.carm) else {
            return;
        };
        let following = &mut self.flow.following;
        let snap = live.latest().cloned();
        let located = snap.as_ref().map(|s| locate(s, carm, id));
        let lost = match &located {
            None => Some("no frames from the cameras yet".to_owned()),
            Some(Err(e)) => Some(e.clone()),
            Some(Ok(_)) => None,
        };
        let room = carm.unconfirmed_room();
        carm.set_hold(
            hold_reason(
                self.flow.paused_s,
                live.silent_for_s(),
                following.sent,
                lost,
            )
            .or(room),
        );
        if carm.status == MoveStatus::Arrived
            && let (Some(target), Some(iso)) = (carm.target_room(), carm.isocenter())
            && (target - iso).norm() > DRIFT_M
        {
            let why = format!(
                "the isocenter is {:.1} cm from the {}: the table or the C-arm was moved. Move to target again",
                (target - iso).norm() * 100.0,
                id.label().to_lowercase(),
            );
            // The motion log says it ("Off the right radial artery after the arrival: ...").
            carm.status = MoveStatus::OffTarget(why);
            return;
        }
        // The C-arm stands at the target: the patient model is compared with itself. Anything
        // that moves (a scan run, a joint moved by hand) changes what the cameras see of the
        // patient, so the watch starts again, with a new baseline, once all is still.
        if !matches!(carm.status, MoveStatus::Arrived | MoveStatus::OffTarget(_))
            || carm.is_moving()
        {
            following.watch.reset();
        } else if let Some(s) = live.in_sync()
            && let Some(on_table) = joints_on_table(s, carm)
            && let Some(r) = {
                following
                    .watch
                    .set_placed(following.body_at_target.as_deref());
                following.watch.observe(s.frameset.index, &on_table)
            }
        {
            carm.shift_target_on_table(r.target_by_m);
            // The target is placed anew, with the body where it is now: the next arrival is
            // compared with this, not with where the patient lay before.
            following.body_at_target = Some(on_table);
            let since = if following.watch.from_placement() {
                "since the target was placed (between Move to target and the arrival)"
            } else {
                "since the arrival"
            };
            let why = format!(
                "the patient moved {:.1} cm on the table {since}, and the target with them. Check the patient, then Move to target again",
                r.median_m * 100.0,
            );
            // Caught (the motion log says it once), or settling after it (the status is then
            // already this one's: only a move changes it, and a move starts the watch again):
            // the figure follows the patient.
            carm.status = MoveStatus::OffTarget(why);
            return;
        }
        let (Some(snap), Some(Ok((target, radius95_m)))) = (snap, located) else {
            return;
        };
        if following.sent || following.seen == Some(snap.frameset.index) {
            return;
        }
        following.seen = Some(snap.frameset.index);
        let Some(held) = carm.target_room() else {
            return;
        };
        let moved_m = (carm.room_now(&target) - held).norm();
        // The route being checked goes to the target as it was when "Move to target" was
        // pressed: while the C-arm still stands away, a model that places it elsewhere now
        // (the patient moved during the check) drops the check, and the target follows.
        if carm.is_checking() {
            if moved_m <= FOLLOW_M {
                return;
            }
            let why = format!(
                "the patient model moved the {} {:.1} cm while its way was checked: the target follows. Press Move to target again",
                id.label().to_lowercase(),
                moved_m * 100.0
            );
            // The motion log says it ("The move to ... was refused: ...").
            carm.drop_check(&why);
        }
        if following.settling > 0 {
            following.settling -= 1;
            carm.follow_target(target);
            following.body_at_target = joints_on_table(&snap, carm);
            show_marker(self, radius95_m);
            return;
        }
        if moved_m <= FOLLOW_M {
            return;
        }
        let body_now = joints_on_table(&snap, carm);
        let body = following
            .body_at_target
            .as_deref()
            .zip(body_now.as_deref())
            .and_then(|(then, now)| displacement(then, now));
        following.settling = SETTLE_FRAMESETS;
        following.body_at_target = body_now;
        carm.follow_target(target);
        self.status
            .push(Severity::Info, follow_message(id.label(), moved_m, body));
        show_marker(self, radius95_m);
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Point3, Vector3};

    use super::*;
    use crate::carm::BuiltinCArm;
    use crate::render3d::Scene;

    /// A target 5 cm beside the isocenter of the floor C-arm at home, on the table top.
    fn panel_with_target() -> CArmPanel {
        let mut p = CArmPanel::builtin(BuiltinCArm::Floor).unwrap();
        let iso = p.isocenter().unwrap();
        let position = iso + Vector3::new(0.05, 0.02, 0.0);
        let suite = p.suite();
        let room_from_table = suite.patient_surface(&suite.pose(&p.state())).unwrap();
        let target = Target {
            label: "test target".into(),
            position,
            on_table: Some(room_from_table.inverse_transform_point(&position)),
            protocol: p.protocol.clone(),
        };
        p.set_target(Some(target));
        assert!(matches!(p.current_plan(), Some(Ok(_))), "reachable");
        p
    }

    #[test]
    fn a_held_move_is_refused_with_its_reason_and_nothing_moves() {
        let mut p = panel_with_target();
        let why = "the cameras have sent no frame for 3 s, so the target cannot be confirmed";
        p.set_hold(Some(why.into()));
        p.move_to_target();
        assert_eq!(p.status, MoveStatus::Refused(format!("Not sent: {why}")));
        assert!(!p.is_moving(), "nothing was sent to the C-arm");
        p.set_hold(None);
        p.move_to_target();
        assert_eq!(p.status, MoveStatus::Checking);
        p.finish_route_check();
        assert!(
            matches!(p.status, MoveStatus::Moving { .. }),
            "{:?}",
            p.status
        );
    }

    #[test]
    fn the_move_is_held_while_the_cameras_are_paused_or_silent_or_the_model_lost_the_target() {
        let lost = || Some("Right radial artery is not located on the patient model".to_owned());
        assert_eq!(hold_reason(0.0, Some(0.3), false, None), None);
        assert_eq!(
            hold_reason(1.5, None, true, None),
            None,
            "paused a moment ago: the cloud is as recent as a live one"
        );
        let paused = hold_reason(2.5, None, true, None).expect("held");
        assert!(
            paused.contains("paused for 2 s") && paused.contains("Play"),
            "{paused}"
        );
        let silent = hold_reason(0.0, Some(3.4), true, None).expect("held");
        assert!(silent.contains("no frame for 3 s"), "{silent}");
        assert_eq!(hold_reason(0.0, Some(0.3), false, lost()), lost());
        // After the move was sent the target is on the table, and the model may lose it under
        // the C-arm.
        assert_eq!(hold_reason(0.0, Some(0.3), true, lost()), None);
        assert!(hold_reason(0.0, Some(2.5), true, lost()).is_some_and(|w| w.contains("no frame")));
    }

    #[test]
    fn the_target_moves_with_the_table() {
        let mut p = panel_with_target();
        let before = p.target_room().unwrap();
        let lateral = p.suite().get(&p.state(), "table_lateral").unwrap();
        p.command_joints(vec![("table_lateral".into(), lateral + 0.06)])
            .unwrap();
        let mut scene = Scene::default();
        for _ in 0..200 {
            p.tick(0.05, &mut scene);
        }
        assert!(!p.is_moving());
        let moved = p.target_room().unwrap() - before;
        assert!(
            (moved - Vector3::new(0.06, 0.0, 0.0)).norm() < 1e-6,
            "the target moved {moved:?} with the table's 6 cm"
        );
        // A target located without a table model stays where it was in the room.
        let mut fixed = p.target().unwrap().clone();
        fixed.on_table = None;
        fixed.position = Point3::new(0.1, 0.2, 0.3);
        assert_eq!(p.room_now(&fixed), fixed.position);
    }

    #[test]
    fn the_patient_is_said_to_have_moved_only_when_the_body_did() {
        let body = |median_m: f64| Moved {
            on_table_m: Vector3::new(0.0, median_m, 0.0),
            median_m,
        };
        // The whole body slid 6 cm.
        assert_eq!(
            follow_message("Right radial artery", 0.061, Some(body(0.06))),
            "The patient moved 6.0 cm on the table: the target follows, 6.1 cm from where it was"
        );
        // The chest placed anew, the body where it lay, or too few joints to tell.
        assert_eq!(
            follow_message("Chest", 0.023, Some(body(0.008))),
            "The patient model now places the chest 2.3 cm from where it was, the body as a whole 0.8 cm: the target follows the model"
        );
        assert_eq!(
            follow_message("Chest", 0.023, None),
            "The patient model now places the chest 2.3 cm from where it was: the target follows the model"
        );
    }
}
