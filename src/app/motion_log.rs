//! The C-arm's motions in the session's messages, and so in the event log: each move sent (to
//! what, from how far), its arrival, its stop before the target and why, a move refused before
//! it was sent, an arrival lost to a table or C-arm moved by hand, and a scan run's early end.
//! The C-arm panel shows only the present state; what the radiologist asks afterwards ("why
//! did it stop on the way?") needs the sequence, with times.
//!
//! [`MotionLog`] turns the panel's state, read once per console frame, into one message per
//! change.

use super::carm_panel::{MoveStatus, ScanProgress};
use super::status::Severity;

/// What the motion log has said so far.
#[derive(Debug, Default)]
pub struct MotionLog {
    last: Option<MoveStatus>,
    motion: Option<u64>,
    scan_end_said: Option<u64>,
}

/// "the right radial artery" from "Right radial artery (±3.7 cm, 95 %, …)": the target's name
/// without its uncertainty, which the move's line would carry through every message.
fn the(label: Option<&str>) -> String {
    let Some(label) = label.and_then(|l| l.split(" (").next()) else {
        return "the target".to_owned();
    };
    let mut chars = label.chars();
    match chars.next() {
        Some(c) => format!("the {}{}", c.to_lowercase(), chars.as_str()),
        None => "the target".to_owned(),
    }
}

/// A refusal's reason without the lead that says it was refused or not sent ("move refused: ",
/// "Not sent: "), for a message that says so itself: "The move to the head top was refused:
/// move refused: ..." said it twice.
pub(super) fn plain_reason(why: &str) -> &str {
    ["move refused: ", "Not sent: "]
        .iter()
        .find_map(|lead| why.strip_prefix(lead))
        .unwrap_or(why)
}

impl MotionLog {
    /// The message for the move's status `status`, when it changed since the last call;
    /// `target` is the target's label.
    pub fn change(
        &mut self,
        status: &MoveStatus,
        target: Option<&str>,
    ) -> Option<(Severity, String)> {
        if self.last.as_ref() == Some(status) {
            return None;
        }
        let before = self.last.replace(status.clone());
        if matches!(
            (&before, status),
            (Some(MoveStatus::OffTarget(_)), MoveStatus::OffTarget(_))
        ) {
            // Off target still: the figure follows the patient while they settle (the panel
            // shows it); the messages said it when it began.
            return None;
        }
        let to = the(target);
        let motion = self.motion.map_or_else(String::new, |id| format!(" {id}"));
        match status {
            MoveStatus::Idle | MoveStatus::Checking => None,
            MoveStatus::Moving {
                id,
                start_distance_m,
            } => {
                self.motion = Some(*id);
                Some((
                    Severity::Info,
                    format!(
                        "Move {id} sent: the C-arm goes to {to}, {:.0} mm away",
                        start_distance_m * 1e3
                    ),
                ))
            }
            MoveStatus::Arrived => Some((
                Severity::Info,
                format!("Move{motion} arrived: the isocenter is on {to}"),
            )),
            MoveStatus::Stopped(why) if before == Some(MoveStatus::Checking) => Some((
                Severity::Warning,
                format!("The move to {to} was not sent: {why}"),
            )),
            MoveStatus::Stopped(why) => Some((
                Severity::Warning,
                format!("Move{motion} stopped before {to}: {why}"),
            )),
            MoveStatus::Refused(why) => Some((
                Severity::Warning,
                format!("The move to {to} was refused: {}", plain_reason(why)),
            )),
            MoveStatus::OffTarget(why) => Some((
                Severity::Warning,
                format!("Off {to} after the arrival: {why}"),
            )),
        }
    }

    /// The message for a scan run `scan` that ended before its last waypoint, once; `fault` is
    /// what the controller gave as the reason.
    pub fn scan_end(
        &mut self,
        scan: Option<u64>,
        progress: Option<ScanProgress>,
        protocol: &str,
        fault: Option<&str>,
    ) -> Option<(Severity, String)> {
        if progress != Some(ScanProgress::StoppedEarly) || scan.is_none() {
            return None;
        }
        if self.scan_end_said == scan {
            return None;
        }
        self.scan_end_said = scan;
        Some((
            Severity::Warning,
            format!(
                "Scan {protocol} stopped before its end{}",
                fault.map_or_else(String::new, |f| format!(": {f}"))
            ),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_change_of_a_move_is_said_once_in_the_operator_s_words() {
        let mut log = MotionLog::default();
        let target = Some("Right radial artery (±3.7 cm, 95 %, on the forearm seen in depth)");
        assert_eq!(log.change(&MoveStatus::Idle, target), None);
        assert_eq!(log.change(&MoveStatus::Checking, target), None);
        let moving = MoveStatus::Moving {
            id: 3,
            start_distance_m: 0.2864,
        };
        assert_eq!(
            log.change(&moving, target),
            Some((
                Severity::Info,
                "Move 3 sent: the C-arm goes to the right radial artery, 286 mm away".into()
            ))
        );
        assert_eq!(log.change(&moving, target), None, "said once");
        let stopped = MoveStatus::Stopped("stopped by the operator".into());
        assert_eq!(
            log.change(&stopped, target).unwrap().1,
            "Move 3 stopped before the right radial artery: stopped by the operator"
        );
        assert_eq!(log.change(&MoveStatus::Checking, target), None);
        assert_eq!(
            log.change(
                &MoveStatus::Stopped("Stop pressed before the move was sent".into()),
                target
            )
            .unwrap()
            .1,
            "The move to the right radial artery was not sent: Stop pressed before the move was sent"
        );
        log.change(
            &MoveStatus::Moving {
                id: 4,
                start_distance_m: 0.1,
            },
            target,
        );
        assert_eq!(
            log.change(&MoveStatus::Arrived, target).unwrap(),
            (
                Severity::Info,
                "Move 4 arrived: the isocenter is on the right radial artery".into()
            )
        );
        assert_eq!(
            log.change(&MoveStatus::Refused("Not sent: the table".into()), None)
                .unwrap()
                .1,
            "The move to the target was refused: the table"
        );
        let off =
            |cm: f64| MoveStatus::OffTarget(format!("the patient moved {cm:.1} cm on the table"));
        assert_eq!(
            log.change(&off(4.3), target).unwrap().1,
            "Off the right radial artery after the arrival: the patient moved 4.3 cm on the table"
        );
        assert_eq!(log.change(&off(4.9), target), None, "settling: said once");
        assert_eq!(
            plain_reason("move refused: the way would meet the room. An object ..."),
            "the way would meet the room. An object ..."
        );
        assert_eq!(
            plain_reason("the target is out of reach"),
            "the target is out of reach"
        );
    }

    #[test]
    fn a_scan_s_early_end_is_said_once_and_a_finished_one_not() {
        let mut log = MotionLog::default();
        let early = Some(ScanProgress::StoppedEarly);
        assert_eq!(
            log.scan_end(Some(7), Some(ScanProgress::Done), "head-cbct-200", None),
            None
        );
        assert_eq!(
            log.scan_end(Some(7), early, "head-cbct-200", Some("watchdog: silent"))
                .unwrap()
                .1,
            "Scan head-cbct-200 stopped before its end: watchdog: silent"
        );
        assert_eq!(log.scan_end(Some(7), early, "head-cbct-200", None), None);
        assert!(
            log.scan_end(Some(8), early, "head-cbct-200", None)
                .is_some()
        );
    }
}
