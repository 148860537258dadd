//! Which way the patient lies on the table (head first or feet first), as the operator sets
//! it, and whether the cameras agree.
//!
//! The detector cuts each view upright along the table, the head end up
//! ([`PatientRegion::head_first`]), so the setting tells it at which end to look for the head.
//! Set the wrong way, the networks still find a person, upside down: they put the head where
//! the feet are, every view the same way round, so the views agree, and the triangulation, the
//! body and its targets follow with no sign of trouble. A feet-first patient tracked as head
//! first had the head top 2.0 m from where it was, at the feet, with the joints' confidence
//! still 0.64–0.87 (`autocbct track` on a feet-first lab-head recording, seed 1).
//!
//! So the check runs the colour branch's first stage twice, as set and the other way round,
//! on the first frameset and then every [`CHECK_EVERY`] framesets, and compares the two
//! detections' mean keypoint confidence ([`check_options`]). Measured on 3 framesets each of
//! seeds 1–3 of lab-head, draped, lab-radial and staff-walkthrough, head first and feet first,
//! and cluttered head first (27 cases, 81 framesets; cluttered feet first cannot be built, the
//! C-arm cannot reach the head there): the mean confidence was higher the right way round on
//! every frameset, by 0.068 to 0.294 (0.25–0.74 the right way, 0.17–0.58 the wrong way). The
//! fused detection discriminated less well (margins down to 0.030 on 2 framesets each of 24
//! cases) at about three times the cost. The test
//! `the_position_check_finds_a_patient_set_the_wrong_way_round` in `tests/track.rs` checks it
//! frameset by frameset. The verdict is the mean of the last [`CHECKS`] checks' margins;
//! within [`MARGIN`] of even, the cameras cannot tell.
//!
//! A contradiction holds the targets ([`PositionCheck::hold`]: the console refuses to pick one
//! or to send the C-arm to one) until the operator sets the position the cameras see, or keeps
//! the one set ([`PositionCheck::keep`]): the registered patient position can be right where
//! the networks are not (a patient the body model fits poorly), and the operator decides. A
//! move already sent, or a scan at a target reached, is not held: the position does not change
//! under them without the operator setting it, which drops the target.

use std::collections::VecDeque;

use crate::detect::multiview::DetectOptions;
use crate::detect::{Branches, DetectError, MultiViewDetector, PatientRegion, ViewDetections};
use crate::sensors::FrameSet;

use super::Tracker;

/// Checks whose margins make the verdict.
pub const CHECKS: usize = 3;

/// Framesets between checks once the first has been made.
pub const CHECK_EVERY: u64 = 20;

/// Within this much mean confidence of each other, the two ways round are even.
pub const MARGIN: f64 = 0.01;

/// The name of a position, for messages.
pub fn position_name(head_first: bool) -> &'static str {
    if head_first {
        "head first"
    } else {
        "feet first"
    }
}

/// What the checks say of the position set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// No check yet (no view of the patient region so far).
    Pending,
    /// The cameras see the patient lying as set.
    Agrees,
    /// The two ways round are within [`MARGIN`]: the cameras cannot tell.
    Unsure,
    /// The cameras see the patient lying the other way round.
    Contradicted,
}

/// The position set and its checks against the cameras.
#[derive(Clone, Debug, PartialEq)]
pub struct PositionCheck {
    /// The position set: head toward the table's head end.
    pub head_first: bool,
    /// The operator keeps the position set against the cameras' check.
    pub kept: bool,
    /// The recent checks' mean confidences: as set, and the other way round.
    recent: VecDeque<[f64; 2]>,
    /// Framesets since the last check.
    since_check: u64,
}

impl PositionCheck {
    /// A position set, not checked yet.
    pub fn new(head_first: bool) -> Self {
        Self {
            head_first,
            kept: false,
            recent: VecDeque::with_capacity(CHECKS),
            since_check: 0,
        }
    }

    /// True when this frameset is to be checked: the first one that can be, then every
    /// [`CHECK_EVERY`].
    pub fn due(&self) -> bool {
        self.recent.is_empty() || self.since_check + 1 >= CHECK_EVERY
    }

    /// Takes one check: the mean confidence as set and the other way round.
    pub fn push(&mut self, as_set: f64, other_way: f64) {
        if self.recent.len() == CHECKS {
            self.recent.pop_front();
        }
        self.recent.push_back([as_set, other_way]);
        self.since_check = 0;
    }

    /// Counts a frameset that was not checked.
    pub fn skip(&mut self) {
        self.since_check += 1;
    }

    /// The recent checks' mean confidences, as set and the other way round.
    pub fn confidences(&self) -> Option<[f64; 2]> {
        if self.recent.is_empty() {
            return None;
        }
        let n = self.recent.len() as f64;
        let sum = self
            .recent
            .iter()
            .fold([0.0, 0.0], |a, c| [a[0] + c[0], a[1] + c[1]]);
        Some([sum[0] / n, sum[1] / n])
    }

    /// The verdict of the recent checks.
    pub fn verdict(&self) -> Verdict {
        match self.confidences() {
            None => Verdict::Pending,
            Some([set, other]) if set - other >= MARGIN => Verdict::Agrees,
            Some([set, other]) if other - set >= MARGIN => Verdict::Contradicted,
            Some(_) => Verdict::Unsure,
        }
    }

    /// The operator keeps the position set, whatever the cameras see.
    pub fn keep(&mut self) {
        self.kept = true;
    }

    /// Why moves are held, if they are: the cameras see the patient the other way round and
    /// the operator has not kept the position set.
    pub fn hold(&self) -> Option<String> {
        (self.verdict() == Verdict::Contradicted && !self.kept).then(|| {
            format!(
                "{}. Set the patient position, or keep it",
                self.contradiction()
            )
        })
    }

    /// The contradiction, in words (also when kept).
    pub fn contradiction(&self) -> String {
        let [set, other] = self.confidences().unwrap_or([0.0, 0.0]);
        format!(
            "the cameras see the patient lying {} (mean keypoint confidence {other:.2}, against {set:.2} {}), but the patient position is set to {}: a patient tracked the wrong way round has the head at the feet",
            position_name(!self.head_first),
            position_name(self.head_first),
            position_name(self.head_first),
        )
    }

    /// The state in a line, for the panel (the position set is beside it).
    pub fn summary(&self) -> String {
        match (self.verdict(), self.confidences()) {
            (Verdict::Pending, _) | (_, None) => "Not checked yet: no view of the table".to_owned(),
            (Verdict::Agrees, Some([s, o])) => format!(
                "The cameras agree (keypoint confidence {s:.2}, {o:.2} the other way round)"
            ),
            (Verdict::Unsure, Some([s, o])) => format!(
                "The cameras cannot tell (keypoint confidence {s:.2} as set, {o:.2} the other way round)"
            ),
            (Verdict::Contradicted, Some([s, o])) if self.kept => format!(
                "Kept by the operator: the cameras see the patient {} (keypoint confidence {o:.2}, against {s:.2})",
                position_name(!self.head_first)
            ),
            (Verdict::Contradicted, Some(_)) => format!(
                "Picking a target and Move to target are held: {}",
                self.contradiction()
            ),
        }
    }

    /// Checks a frameset when one is due: runs the tracker's colour branch, first stage only
    /// ([`check_options`]), as set and the other way round, and compares the two. Returns
    /// whether it checked.
    pub fn run(
        &mut self,
        tracker: &mut Tracker,
        fs: &FrameSet,
        region: &PatientRegion,
    ) -> Result<bool, DetectError> {
        if !self.due() {
            self.skip();
            return Ok(false);
        }
        let options = check_options(tracker.detector_mut());
        let other = PatientRegion {
            head_first: !region.head_first,
            ..region.clone()
        };
        let as_set = tracker.detect_only(fs, region, options)?;
        let flipped = tracker.detect_only(fs, &other, options)?;
        match mean_confidences(&as_set, &flipped) {
            Some([set, other]) => {
                self.push(set, other);
                Ok(true)
            }
            None => {
                self.skip();
                Ok(false)
            }
        }
    }
}

/// The detector's options for the check: the colour branch's first stage alone, when the
/// detector has a colour branch (the branches it has otherwise). The colour network is a
/// general pose model that has seen people every way up, and its first stage costs about a
/// fifth of the fused detection.
pub fn check_options(detector: &MultiViewDetector) -> DetectOptions {
    let mut options = detector.options;
    if detector.supports(Branches::Rgb) {
        options.branches = Branches::Rgb;
    }
    options.second_stage = false;
    options
}

/// The mean confidence of two detections of the same frameset, over the views that cut a crop
/// of the patient region in both; `None` when none did.
pub fn mean_confidences(a: &[ViewDetections], b: &[ViewDetections]) -> Option<[f64; 2]> {
    let mut sum = [0.0, 0.0];
    let mut n = 0usize;
    for va in a.iter().filter(|v| v.crop.is_some()) {
        let Some(vb) = b.iter().find(|v| v.camera == va.camera && v.crop.is_some()) else {
            continue;
        };
        for (ja, jb) in va.joints.iter().zip(&vb.joints) {
            if ja.rho.is_finite() && jb.rho.is_finite() {
                sum[0] += ja.rho;
                sum[1] += jb.rho;
                n += 1;
            }
        }
    }
    (n > 0).then(|| [sum[0] / n as f64, sum[1] / n as f64])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_frameset_is_checked_then_every_twentieth() {
        let mut c = PositionCheck::new(true);
        assert!(c.due());
        assert_eq!(c.verdict(), Verdict::Pending);
        c.push(0.9, 0.5);
        assert_eq!(c.verdict(), Verdict::Agrees);
        let mut checked = 0;
        for _ in 0..60 {
            if c.due() {
                c.push(0.9, 0.5);
                checked += 1;
            } else {
                c.skip();
            }
        }
        assert_eq!(checked, 3);
    }

    #[test]
    fn a_contradiction_holds_until_kept_or_set_anew() {
        let mut c = PositionCheck::new(true);
        c.push(0.6, 0.8);
        assert_eq!(c.verdict(), Verdict::Contradicted);
        let why = c.hold().expect("held");
        assert!(why.contains("feet first"), "{why}");
        assert!(why.contains("0.80"), "{why}");
        c.keep();
        assert_eq!(c.hold(), None);
        assert!(c.summary().starts_with("Kept by the operator"));
        let mut c = PositionCheck::new(false);
        c.push(0.8, 0.6);
        assert_eq!(c.hold(), None);
    }

    #[test]
    fn the_verdict_is_the_mean_of_the_last_checks_and_even_is_unsure() {
        let mut c = PositionCheck::new(true);
        c.push(0.70, 0.705);
        assert_eq!(c.verdict(), Verdict::Unsure);
        assert_eq!(c.hold(), None);
        // One check the other way among three does not turn a clear verdict.
        let mut c = PositionCheck::new(true);
        c.push(0.9, 0.5);
        c.push(0.9, 0.5);
        c.push(0.6, 0.7);
        assert_eq!(c.verdict(), Verdict::Agrees);
        // Only the last three count.
        c.push(0.5, 0.9);
        c.push(0.5, 0.9);
        assert_eq!(c.verdict(), Verdict::Contradicted);
    }
}
