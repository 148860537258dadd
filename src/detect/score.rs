//! Scoring 2D detections against the simulated suite's truth, as the paper's Table S1: PCK at
//! 0.1 and 0.15 of the torso (shoulder to hip) and the mean pixel error, per joint; and how well
//! the visibility v separates the joints outside the frustum.

use super::Keypoint2d;
use crate::body::joints::PAPER15;
use crate::sim::truth::Joint2d;

/// Per-joint tallies.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointScore {
    /// Joints in the frustum that were scored.
    pub n: usize,
    /// Within 0.1 torso.
    pub within_10: usize,
    /// Within 0.15 torso.
    pub within_15: usize,
    /// Sum of pixel errors.
    pub err_sum_px: f64,
}

impl JointScore {
    /// PCK@0.1 in percent.
    pub fn pck10(&self) -> f64 {
        100.0 * self.within_10 as f64 / self.n.max(1) as f64
    }
    /// PCK@0.15 in percent.
    pub fn pck15(&self) -> f64 {
        100.0 * self.within_15 as f64 / self.n.max(1) as f64
    }
    /// Mean pixel error.
    pub fn mpjpe_px(&self) -> f64 {
        self.err_sum_px / self.n.max(1) as f64
    }
}

/// The torso's length in a view, pixels: the mean of the two shoulder-to-hip distances of the
/// truth (`None` when a shoulder or hip is outside the image).
pub fn torso_px(truth: &[Joint2d]) -> Option<f64> {
    let at = |n: &str| PAPER15.iter().position(|c| *c == n).unwrap_or(0);
    let torso_ends = [
        ("left_shoulder", "left_hip"),
        ("right_shoulder", "right_hip"),
    ];
    let mut torso = 0.0;
    for (a, b) in torso_ends {
        let (ta, tb) = (truth.get(at(a))?, truth.get(at(b))?);
        if !(ta.in_frustum && tb.in_frustum) {
            return None;
        }
        torso += 0.5 * ((ta.uv[0] - tb.uv[0]).hypot(ta.uv[1] - tb.uv[1]));
    }
    Some(torso)
}

/// The tallies of one detector variant over many views.
#[derive(Clone, Debug, PartialEq)]
pub struct Scorecard {
    /// Per joint, [`PAPER15`] order.
    pub joints: Vec<JointScore>,
    /// Joints outside the frustum, and of those, how many got v < 0.5.
    pub outside: (usize, usize),
    /// Joints hidden by a person or the C-arm, and of those, how many got v < 0.5.
    pub occluded: (usize, usize),
    /// Views skipped because the truth torso was not in the image.
    pub skipped_views: usize,
}

impl Default for Scorecard {
    fn default() -> Self {
        Self {
            joints: vec![JointScore::default(); 15],
            outside: (0, 0),
            occluded: (0, 0),
            skipped_views: 0,
        }
    }
}

/// A detection's distance from the truth, pixels; `None` when it was not detected.
fn error_px(d: &Keypoint2d, t: &Joint2d) -> Option<f64> {
    (d.uv_px[0].is_finite() && d.uv_px[1].is_finite())
        .then(|| (d.uv_px[0] - t.uv[0]).hypot(d.uv_px[1] - t.uv[1]))
}

/// Per joint, whichever of two detections of one view lies nearer the truth (a missing one is
/// the farther): what a fusion that picks one branch per joint could reach at best, had it an
/// oracle. Scoring it bounds how much the branches' disagreements leave to win.
pub fn nearer_of(a: &[Keypoint2d], b: &[Keypoint2d], truth: &[Joint2d]) -> Vec<Keypoint2d> {
    let err = |d: &Keypoint2d, t: &Joint2d| error_px(d, t).unwrap_or(f64::INFINITY);
    a.iter()
        .zip(b)
        .zip(truth)
        .map(|((x, y), t)| if err(y, t) < err(x, t) { *y } else { *x })
        .collect()
}

impl Scorecard {
    /// Adds one view's detections against its truth (both in [`PAPER15`] order).
    pub fn add(&mut self, detected: &[Keypoint2d], truth: &[Joint2d]) {
        let Some(torso) = torso_px(truth) else {
            self.skipped_views += 1;
            return;
        };
        for (i, (d, t)) in detected.iter().zip(truth).enumerate() {
            if !t.in_frustum {
                self.outside.0 += 1;
                if d.visibility < 0.5 {
                    self.outside.1 += 1;
                }
                continue;
            }
            if let Some(by) = &t.occluded_by
                && (by.starts_with("staff") || by.starts_with("C-arm"))
            {
                self.occluded.0 += 1;
                if d.visibility < 0.5 {
                    self.occluded.1 += 1;
                }
            }
            let s = &mut self.joints[i];
            s.n += 1;
            // Not detected: counts as a miss at the torso's length.
            let e = error_px(d, t).unwrap_or(torso);
            s.err_sum_px += e;
            if e < 0.1 * torso {
                s.within_10 += 1;
            }
            if e < 0.15 * torso {
                s.within_15 += 1;
            }
        }
    }

    /// Adds another scorecard's tallies (per joint, the visibility counts, the skipped views).
    pub fn merge(&mut self, other: &Scorecard) {
        for (a, b) in self.joints.iter_mut().zip(&other.joints) {
            a.n += b.n;
            a.within_10 += b.within_10;
            a.within_15 += b.within_15;
            a.err_sum_px += b.err_sum_px;
        }
        self.outside.0 += other.outside.0;
        self.outside.1 += other.outside.1;
        self.occluded.0 += other.occluded.0;
        self.occluded.1 += other.occluded.1;
        self.skipped_views += other.skipped_views;
    }

    /// All joints pooled.
    pub fn total(&self) -> JointScore {
        self.joints.iter().fold(JointScore::default(), |mut a, s| {
            a.n += s.n;
            a.within_10 += s.within_10;
            a.within_15 += s.within_15;
            a.err_sum_px += s.err_sum_px;
            a
        })
    }

    /// The share of out-of-frustum joints with v < 0.5, percent (100 when there were none).
    pub fn outside_flagged_pct(&self) -> f64 {
        if self.outside.0 == 0 {
            100.0
        } else {
            100.0 * self.outside.1 as f64 / self.outside.0 as f64
        }
    }
}
