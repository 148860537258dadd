//! After the arrival, the patient model is watched for a patient who moves on the table.
//!
//! With the C-arm at the target, the cameras see the target partly through the C-arm, and the
//! model is not to be trusted there in absolute terms (on arrival at the radial artery it put
//! the target 3.3–4.7 cm from the isocenter while the truth was 1.1 cm from it). What it can
//! still vouch for is a change: the same cameras, the same occlusion and the same model, one
//! frameset after another. So the watch takes the consolidated joints on the table top a few
//! framesets after the arrival as its baseline, and compares each later frameset with it.
//!
//! The baseline is also compared, once, with the joints when the target was last placed,
//! before the move: a patient who moved between "Move to target" and the arrival (the target
//! stays on the table top once the move is sent) is caught the same way, against those joints,
//! when they lie more than [`MOVED_SINCE_PLACED_M`] from the baseline.
//!
//! The watch runs while nothing moves: a scan run, or a joint moved by hand, changes what the
//! cameras see of the patient, so when all is still again it takes a new baseline. A patient
//! who moves during a scan run is caught only after it, and only by the comparison with the
//! placement: when the new baseline lies more than [`MOVED_SINCE_PLACED_M`] from it.
//!
//! The measure is the median, over the joints located in both, of how far each joint moved:
//! the joints under the C-arm can be off on their own, the body as a whole cannot. When that
//! median exceeds [`MOVED_M`] on [`MOVED_FRAMESETS`] framesets in a row, the patient moved. The
//! body's shift (the median of the joints' displacements, axis by axis) then moves the target
//! with them, and the arrival turns "off target": the scan is held until the C-arm is sent
//! again. The target keeps following the shift for [`SETTLE_FRAMESETS`] more framesets, so that
//! it ends where the patient settled and not where the motion was caught, and again whenever
//! the body moves more than [`MOVED_M`] from there (a patient slid back by hand). The shift is a
//! translation: a patient who turns, or moves only an arm, is followed as far as the body's
//! median joint moved.

use nalgebra::{Point3, Vector3};

use crate::util::median;

/// The patient moved when the median joint moved more than this from the baseline, metres.
/// On a still patient with the C-arm at the radial artery, the median stayed under 1 cm
/// (`tests/workflow_ui.rs`).
pub const MOVED_M: f64 = 0.03;

/// Framesets in a row over [`MOVED_M`] before the patient counts as moved: one frameset's
/// outlier is not a motion.
pub const MOVED_FRAMESETS: usize = 3;

/// Framesets made at the arrival before the baseline is taken, so that the consolidation has
/// taken in the C-arm's occlusion.
pub const BASELINE_AFTER: usize = 5;

/// A patient who moved between "Move to target" and the arrival: when the joints at the
/// baseline lie more than this from where they were when the target was last placed (median,
/// metres), the placement's joints are the baseline instead, and the watch catches the move as
/// it catches one after the arrival. More than [`MOVED_M`]: the C-arm over the patient shifts
/// the model by itself (a still patient's median joint moved 1.3 cm from the placement to the
/// baseline at the radial artery, `tests/workflow_ui.rs`).
pub const MOVED_SINCE_PLACED_M: f64 = 0.04;

/// Joints that must be located in both the baseline and the frameset for a comparison.
pub const MIN_JOINTS: usize = 8;

/// Once the motion is caught, the target follows the body's shift for this many framesets
/// more.
pub const SETTLE_FRAMESETS: usize = 10;

/// How far the joints moved from the baseline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Moved {
    /// The body's shift on the table top (the joints' median displacement, axis by axis),
    /// metres, in the table-top frame.
    pub on_table_m: Vector3<f64>,
    /// How far the median joint moved, metres.
    pub median_m: f64,
}

/// What a frameset told the watch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Report {
    /// The patient was caught moving on this frameset (`false`: a frameset of the settling
    /// after it).
    pub caught: bool,
    /// How far the target is to move on the table top now, metres, in the table-top frame: the
    /// body's whole shift when caught, then what it moved since the last report.
    pub target_by_m: Vector3<f64>,
    /// How far the median joint has moved since the baseline, metres.
    pub median_m: f64,
}

/// The watch's state, from one arrival to the next.
#[derive(Clone, Debug, Default)]
pub struct PatientWatch {
    /// The frameset last looked at.
    seen: Option<u64>,
    /// Framesets seen at this arrival.
    framesets: usize,
    /// The joints on the table top a few framesets after the arrival.
    baseline: Option<Vec<Option<Point3<f64>>>>,
    /// Framesets in a row whose median joint moved more than [`MOVED_M`].
    over: usize,
    /// The largest median displacement seen since the baseline, metres.
    largest_m: f64,
    /// Once caught: the shift the target has been moved by so far, and the framesets of
    /// settling left.
    caught: Option<(Vector3<f64>, usize)>,
    /// The joints on the table top when the target was last placed (before the move).
    placed: Option<Vec<Option<Point3<f64>>>>,
    /// How far the median joint lay from them at the baseline, metres.
    since_placed_m: Option<f64>,
    /// The baseline is the placement's joints: the patient moved before the arrival.
    from_placement: bool,
}

impl PatientWatch {
    /// Forgets the arrival: the next one takes a new baseline.
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// The largest median displacement from the baseline seen at this arrival, metres (0 before
    /// the baseline).
    pub fn largest_m(&self) -> f64 {
        self.largest_m
    }

    /// Whether the baseline is taken.
    pub fn watching(&self) -> bool {
        self.baseline.is_some()
    }

    /// Whether the patient was caught moving at this arrival.
    pub fn caught(&self) -> bool {
        self.caught.is_some()
    }

    /// The joints on the table top when the target was last placed, before the move: the
    /// baseline is compared with them once ([`MOVED_SINCE_PLACED_M`]). Kept from the first
    /// call of an arrival.
    pub fn set_placed(&mut self, placed: Option<&[Option<Point3<f64>>]>) {
        if self.baseline.is_none() && self.placed.is_none() {
            self.placed = placed.map(<[_]>::to_vec);
        }
    }

    /// How far the median joint lay, at the baseline, from where it was when the target was
    /// placed, metres (`None` before the baseline, or without the placement's joints).
    pub fn since_placed_m(&self) -> Option<f64> {
        self.since_placed_m
    }

    /// Whether the watch compares with the placement's joints: the patient moved between the
    /// press and the arrival.
    pub fn from_placement(&self) -> bool {
        self.from_placement
    }

    /// Looks at frameset `index`'s joints on the table top (once per frameset). `Some` when the
    /// patient is caught moving since the baseline, and then on each frameset of the settling,
    /// with how far the target is to move.
    pub fn observe(&mut self, index: u64, on_table: &[Option<Point3<f64>>]) -> Option<Report> {
        if self.seen == Some(index) {
            return None;
        }
        self.seen = Some(index);
        self.framesets += 1;
        let Some(baseline) = &self.baseline else {
            let located = on_table.iter().flatten().count();
            if self.framesets > BASELINE_AFTER && located >= MIN_JOINTS {
                let placed = self.placed.take();
                let since = placed.as_deref().and_then(|p| displacement(p, on_table));
                self.since_placed_m = since.map(|m| m.median_m);
                self.baseline = Some(match (placed, since) {
                    (Some(p), Some(m)) if m.median_m > MOVED_SINCE_PLACED_M => {
                        self.from_placement = true;
                        p
                    }
                    _ => on_table.to_vec(),
                });
            }
            return None;
        };
        let moved = displacement(baseline, on_table)?;
        if let Some((applied, left)) = &mut self.caught {
            if *left == 0 {
                // Settled: the target stands until the body moves again (the technologist may
                // slide the patient back), and then follows it as when caught.
                if (moved.on_table_m - *applied).norm() <= MOVED_M {
                    return None;
                }
                *left = SETTLE_FRAMESETS;
            }
            *left -= 1;
            let target_by_m = moved.on_table_m - *applied;
            *applied = moved.on_table_m;
            return Some(Report {
                caught: false,
                target_by_m,
                median_m: moved.median_m,
            });
        }
        self.largest_m = self.largest_m.max(moved.median_m);
        if moved.median_m <= MOVED_M {
            self.over = 0;
            return None;
        }
        self.over += 1;
        if self.over < MOVED_FRAMESETS {
            return None;
        }
        self.caught = Some((moved.on_table_m, SETTLE_FRAMESETS));
        Some(Report {
            caught: true,
            target_by_m: moved.on_table_m,
            median_m: moved.median_m,
        })
    }
}

/// How far the joints located in both `from` and `to` moved: the median of their distances and
/// their median displacement axis by axis. `None` with fewer than [`MIN_JOINTS`] in both.
pub fn displacement(from: &[Option<Point3<f64>>], to: &[Option<Point3<f64>>]) -> Option<Moved> {
    let moves: Vec<Vector3<f64>> = from
        .iter()
        .zip(to)
        .filter_map(|(a, b)| Some(b.as_ref()? - a.as_ref()?))
        .filter(|d| d.iter().all(|c| c.is_finite()))
        .collect();
    if moves.len() < MIN_JOINTS {
        return None;
    }
    let axis = |k: usize| median(&moves.iter().map(|d| d[k]).collect::<Vec<_>>());
    Some(Moved {
        on_table_m: Vector3::new(axis(0), axis(1), axis(2)),
        median_m: median(&moves.iter().map(|d| d.norm()).collect::<Vec<_>>()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body(shift: Vector3<f64>, wild: usize) -> Vec<Option<Point3<f64>>> {
        (0..15)
            .map(|i| {
                let p = Point3::new(0.02 * i as f64, 0.1 * i as f64, 0.9) + shift;
                // The first `wild` joints (those under the C-arm) wander on their own.
                Some(if i < wild {
                    p + Vector3::new(0.2, -0.1, 0.05) * (i as f64 + 1.0)
                } else {
                    p
                })
            })
            .collect()
    }

    #[test]
    fn a_still_patient_with_wandering_joints_under_the_c_arm_has_not_moved() {
        let mut w = PatientWatch::default();
        let still = body(Vector3::zeros(), 0);
        for i in 0..=BASELINE_AFTER as u64 {
            assert_eq!(w.observe(i, &still), None);
        }
        assert!(w.watching());
        // Five of the fifteen joints wander by 20 cm and more: the median does not.
        for i in 10..40 {
            assert_eq!(
                w.observe(i, &body(Vector3::zeros(), 5)),
                None,
                "frameset {i}"
            );
        }
        assert!(w.largest_m() < 1e-9, "{}", w.largest_m());
    }

    #[test]
    fn a_patient_who_slides_5_cm_is_caught_after_three_framesets_with_the_shift() {
        let mut w = PatientWatch::default();
        let still = body(Vector3::zeros(), 0);
        for i in 0..=BASELINE_AFTER as u64 {
            w.observe(i, &still);
        }
        let by = Vector3::new(0.01, 0.05, 0.0);
        let slid = body(by, 3);
        assert_eq!(w.observe(20, &slid), None);
        assert_eq!(w.observe(20, &slid), None, "a frameset counts once");
        assert_eq!(w.observe(21, &slid), None);
        let r = w.observe(22, &slid).expect("moved");
        assert!(r.caught && w.caught());
        assert!((r.target_by_m - by).norm() < 1e-9, "{r:?}");
        assert!((r.median_m - by.norm()).abs() < 1e-9);
        // The patient slides 2 cm more while settling: the target follows that much, once.
        let more = Vector3::new(0.0, 0.02, 0.0);
        let r = w.observe(23, &body(by + more, 3)).expect("settling");
        assert!(!r.caught && (r.target_by_m - more).norm() < 1e-9, "{r:?}");
        let r = w.observe(24, &body(by + more, 3)).expect("settling");
        assert!(r.target_by_m.norm() < 1e-9, "{r:?}");
        // Settled: 2 cm of jitter more moves nothing.
        for i in 25..25 + SETTLE_FRAMESETS as u64 {
            w.observe(i, &body(by + more, 3));
        }
        assert_eq!(w.observe(99, &body(by + 2.0 * more, 3)), None);
        // Slid back by the technologist: the target follows the patient back.
        let r = w.observe(100, &body(Vector3::zeros(), 3)).expect("back");
        assert!(
            !r.caught && (r.target_by_m + by + more).norm() < 1e-9,
            "{r:?}"
        );
        assert_eq!(
            w.observe(101, &body(Vector3::zeros(), 3))
                .map(|r| r.target_by_m.norm() < 1e-9),
            Some(true)
        );
        w.reset();
        assert!(!w.watching() && !w.caught());
    }

    #[test]
    fn an_outlier_frameset_breaks_the_run_and_too_few_joints_say_nothing() {
        let mut w = PatientWatch::default();
        let still = body(Vector3::zeros(), 0);
        for i in 0..=BASELINE_AFTER as u64 {
            w.observe(i, &still);
        }
        let far = body(Vector3::new(0.0, 0.1, 0.0), 0);
        assert_eq!(w.observe(10, &far), None);
        assert_eq!(w.observe(11, &far), None);
        assert_eq!(w.observe(12, &still), None, "back: the run is broken");
        assert_eq!(w.observe(13, &far), None);
        let mut few = far.clone();
        for j in few.iter_mut().skip(MIN_JOINTS - 1) {
            *j = None;
        }
        assert_eq!(displacement(&still, &few), None);
        assert_eq!(w.observe(14, &few), None, "not compared");
        assert_eq!(w.observe(15, &far), None);
        assert!(w.observe(16, &far).is_some(), "three in a row that compare");
    }
}
