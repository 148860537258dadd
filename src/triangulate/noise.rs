//! A running estimate of the detections' noise, in pixels, from the triangulated joints'
//! reprojection errors; the refinement's Huber threshold follows it
//! ([`super::two_stage::TriangulatorOptions::adaptive_huber`]).
//!
//! Only joints seen by three or more views say something about the noise: a two-view point
//! nearly fits both views whatever their errors. A least-squares point of three views leaves
//! residuals smaller than the noise (it absorbs 3 of their 6 degrees of freedom), so the median
//! of their mean reprojection errors is scaled by [`RESIDUAL_TO_SIGMA`], measured on simulated
//! detections with known noise (the test `the_noise_estimate_follows_the_detections_noise` in
//! `tests/triangulation.rs`: 1.00, 1.99 and 4.84 px for σ = 1, 2 and 5 px). The median keeps
//! the outliers the refinement still met from inflating it.

use super::two_stage::Triangulated;

/// The recent joints the estimate is the median of.
pub const WINDOW: usize = 300;

/// The fewest joints an estimate is made from.
pub const MIN_JOINTS: usize = 45;

/// The per-axis noise σ over the median mean reprojection error of a three-view point
/// (measured: see the module's documentation).
pub const RESIDUAL_TO_SIGMA: f64 = 1.2;

/// The median of the recent three-view joints' mean reprojection errors, scaled to σ.
#[derive(Clone, Debug, Default)]
pub struct NoiseEstimate {
    recent: Vec<f64>,
    next: usize,
    since_update: usize,
    /// The estimate, pixels per axis; `None` until [`MIN_JOINTS`] joints have been seen.
    pub sigma_px: Option<f64>,
}

impl NoiseEstimate {
    /// Takes one triangulated joint into account (those from fewer than three views are not).
    pub fn push(&mut self, t: &Triangulated) {
        if t.cameras.len() < 3 || !t.reprojection_px.is_finite() {
            return;
        }
        if self.recent.len() < WINDOW {
            self.recent.push(t.reprojection_px);
        } else {
            self.recent[self.next] = t.reprojection_px;
            self.next = (self.next + 1) % WINDOW;
        }
        self.since_update += 1;
        // The median is taken again every 15 joints (one frameset), not on every joint.
        if self.recent.len() >= MIN_JOINTS && (self.sigma_px.is_none() || self.since_update >= 15) {
            let mut v = self.recent.clone();
            let mid = v.len() / 2;
            let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
            self.sigma_px = Some(*m * RESIDUAL_TO_SIGMA);
            self.since_update = 0;
        }
    }
}
