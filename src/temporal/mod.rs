//! Temporal consolidation of the 3D keypoints (the paper's Methods): per joint, a
//! Kolmogorov–Smirnov windowed drift detector over the scored candidates Z = (X, V), and
//! reliability rules that decide, on drift, between real motion and noise.
//!
//! Per joint and frame:
//! 1. the new candidate joins a window of the last `window` (w = 25) candidates;
//! 2. when the window is full, the last `n_stat` (n_S = 10) candidates are compared with
//!    `n_stat` evenly spaced older ones by a two-sample KS test on each feature's marginal
//!    (x, y, z, ρ, v, 1/ℓ); the largest statistic's p-value, Bonferroni-corrected for six tests,
//!    below α = 0.05 is a drift;
//! 3. on drift the window splits into two concepts, before and after. A concept is reliable when
//!    its mean scores pass the thresholds. One reliable concept wins; if both are reliable, a
//!    distance between their mean positions above `motion_m` is a real motion (the new concept
//!    wins, the window restarts from it), otherwise the concept with the better mean reliability
//!    wins; if neither is reliable, the better one wins;
//! 4. the output is the most reliable member of the winning concept — or, without drift, the
//!    newest candidate when it is reliable and within `max_step_m` of the last output (a jump
//!    waits for the drift test to tell motion from noise), else the most reliable one in the
//!    window.
//!
//! One rule the paper does not have: a joint whose cameras keep disagreeing with it. When the
//! old concept is reliable and the new one is not, the new samples are dropped as noise, and
//! the joint stays where it was; if they keep coming from elsewhere (a wrist moved under the
//! drapes, where the detectors are unsure), the joint would stay there for ever, vouched for by
//! its old scores. So a joint whose new concept was dropped at more than `motion_m` from the
//! old at [`TemporalOptions::contest_after`] drift tests in a row is *contested*
//! ([`JointConsolidator::contested_m`]): the model keeps it, but says how far away the cameras
//! see it, and the tracker widens its uncertainty by as much.

pub mod ks;

use std::collections::VecDeque;

use nalgebra::Point3;

/// A scored candidate Z = (X, V).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scored {
    /// The 3D point.
    pub point: Point3<f64>,
    /// V = (ρ, v, 1/ℓ).
    pub scores: [f64; 3],
}

impl Scored {
    /// A single reliability figure: ρ · v · min(1, (1/ℓ) / (1/ℓ_ref)).
    pub fn reliability(&self, reprojection_ref_px: f64) -> f64 {
        let [rho, v, inv_l] = self.scores;
        rho * v * (inv_l * reprojection_ref_px).min(1.0)
    }
}

/// The consolidator's parameters (the paper's values by default).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct TemporalOptions {
    /// Window size w.
    pub window: usize,
    /// Statistical sample size n_S.
    pub n_stat: usize,
    /// Significance level α (before the Bonferroni correction).
    pub alpha: f64,
    /// A concept is reliable when its mean ρ is at least this.
    pub min_confidence: f64,
    /// ... and its mean visibility at least this.
    pub min_visibility: f64,
    /// ... and its mean reprojection error at most this, pixels.
    pub max_reprojection_px: f64,
    /// Concept means farther apart than this are a candidate motion, metres.
    pub motion_m: f64,
    /// Reprojection error at which reliability starts to fall, pixels.
    pub reprojection_ref_px: f64,
    /// Without drift, a reliable candidate farther than this from the last output is held back
    /// until the drift test confirms the change (a real motion moves less per frame), metres.
    pub max_step_m: f64,
    /// A joint not triangulated keeps its window's best sample for at most this many
    /// framesets, then counts as missing: a joint no camera sees any more (staff over it, the
    /// patient gone from the table) must not stay in the model with its old scores. One window.
    pub hold_missing: usize,
    /// A joint whose new samples were dropped as noise, more than `motion_m` from where it is
    /// held, at this many drift tests in a row is contested (about a second each at 15
    /// framesets/s): the cameras keep seeing it elsewhere.
    pub contest_after: usize,
}

impl Default for TemporalOptions {
    fn default() -> Self {
        Self {
            window: 25,
            n_stat: 10,
            alpha: 0.05,
            min_confidence: 0.65,
            min_visibility: 0.5,
            max_reprojection_px: 8.0,
            motion_m: 0.03,
            reprojection_ref_px: 4.0,
            max_step_m: 0.06,
            hold_missing: 25,
            contest_after: 2,
        }
    }
}

/// What the consolidator decided on a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    /// Not enough history yet, or no drift.
    Stable,
    /// Drift; the old concept was kept (the new samples are noise).
    KeptOld,
    /// Drift; the new concept was adopted as real motion.
    AdoptedMotion,
    /// Drift; the new concept was adopted as the more reliable one.
    AdoptedNew,
}

/// The consolidator of one joint.
#[derive(Clone, Debug)]
pub struct JointConsolidator {
    opts: TemporalOptions,
    window: VecDeque<Scored>,
    last_output: Option<Scored>,
    /// Framesets since the joint was last triangulated.
    missed: usize,
    /// The last decision.
    pub last: Decision,
    /// Drift tests in a row that dropped a new concept far from the old one, and the distance
    /// between the two concepts' centres at the last of them, metres.
    rejected: (usize, f64),
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { 0.0 } else { s / n as f64 }
}

impl JointConsolidator {
    /// A consolidator with these parameters.
    pub fn new(opts: TemporalOptions) -> Self {
        Self {
            opts,
            window: VecDeque::new(),
            last_output: None,
            missed: 0,
            last: Decision::Stable,
            rejected: (0, 0.0),
        }
    }

    /// A frameset in which the joint was not triangulated: the window's best sample while the
    /// joint has been missing for at most [`TemporalOptions::hold_missing`] framesets; then
    /// none, and the window starts afresh when the joint is seen again.
    pub fn missing(&mut self) -> Option<Scored> {
        self.missed += 1;
        if self.missed > self.opts.hold_missing {
            self.window.clear();
            self.last_output = None;
            self.rejected = (0, 0.0);
            return None;
        }
        self.best(&self.window.iter().copied().collect::<Vec<_>>())
    }

    /// When the joint is contested (see the module's docs): how far from where it is held the
    /// cameras see it, metres, between the centres of the concept kept and the one dropped.
    pub fn contested_m(&self) -> Option<f64> {
        let (n, apart_m) = self.rejected;
        (self.opts.contest_after > 0 && n >= self.opts.contest_after).then_some(apart_m)
    }

    fn reliable(&self, c: &[Scored]) -> bool {
        let rho = mean(c.iter().map(|z| z.scores[0]));
        let v = mean(c.iter().map(|z| z.scores[1]));
        let l = mean(c.iter().map(|z| 1.0 / z.scores[2].max(1e-6)));
        rho >= self.opts.min_confidence
            && v >= self.opts.min_visibility
            && l <= self.opts.max_reprojection_px
    }

    fn best(&self, c: &[Scored]) -> Option<Scored> {
        c.iter().copied().max_by(|a, b| {
            a.reliability(self.opts.reprojection_ref_px)
                .total_cmp(&b.reliability(self.opts.reprojection_ref_px))
        })
    }

    fn centre(c: &[Scored]) -> Point3<f64> {
        let n = c.len().max(1) as f64;
        Point3::from(
            c.iter()
                .fold(nalgebra::Vector3::zeros(), |s, z| s + z.point.coords)
                / n,
        )
    }

    /// The drift test on the current window: Some((p, old, new)) when the window is full.
    fn drift(&self) -> Option<(f64, Vec<Scored>, Vec<Scored>)> {
        let (w, n) = (self.opts.window, self.opts.n_stat);
        if self.window.len() < w || n == 0 || 2 * n > w {
            return None;
        }
        let all: Vec<Scored> = self.window.iter().copied().collect();
        let (old, new) = all.split_at(w - n);
        // n evenly spaced samples of the older part.
        let reference: Vec<Scored> = (0..n).map(|k| old[k * old.len() / n]).collect();
        let feature = |z: &Scored, f: usize| if f < 3 { z.point[f] } else { z.scores[f - 3] };
        let mut worst_p: f64 = 1.0;
        for f in 0..6 {
            let a: Vec<f64> = reference.iter().map(|z| feature(z, f)).collect();
            let b: Vec<f64> = new.iter().map(|z| feature(z, f)).collect();
            let (_, p) = ks::test(&a, &b);
            worst_p = worst_p.min(p);
        }
        // Bonferroni over the six marginal tests.
        Some(((worst_p * 6.0).min(1.0), old.to_vec(), new.to_vec()))
    }

    /// Adds the newest candidate and returns the consolidated one.
    pub fn push(&mut self, z: Scored) -> Scored {
        self.missed = 0;
        self.window.push_back(z);
        while self.window.len() > self.opts.window {
            self.window.pop_front();
        }
        let newest_ok = self.reliable(&[z]);
        let decision = match self.drift() {
            Some((p, old, new)) if p < self.opts.alpha => {
                let (ro, rn) = (self.reliable(&old), self.reliable(&new));
                let keep_new = match (ro, rn) {
                    (false, true) => Some(Decision::AdoptedNew),
                    (true, false) => None,
                    (true, true) => {
                        // Both concepts are confident: a displacement between them is the patient
                        // moving, not noise.
                        let moved =
                            (Self::centre(&old) - Self::centre(&new)).norm() > self.opts.motion_m;
                        if moved {
                            Some(Decision::AdoptedMotion)
                        } else {
                            let rel = |c: &[Scored]| {
                                mean(
                                    c.iter()
                                        .map(|z| z.reliability(self.opts.reprojection_ref_px)),
                                )
                            };
                            (rel(&new) > rel(&old)).then_some(Decision::AdoptedNew)
                        }
                    }
                    (false, false) => {
                        let rel = |c: &[Scored]| {
                            mean(
                                c.iter()
                                    .map(|z| z.reliability(self.opts.reprojection_ref_px)),
                            )
                        };
                        (rel(&new) > rel(&old)).then_some(Decision::AdoptedNew)
                    }
                };
                match keep_new {
                    Some(d) => {
                        // Restart the window from the new concept.
                        self.window = new.iter().copied().collect();
                        d
                    }
                    None => {
                        // Drop the noisy samples; keep the old concept.
                        let apart_m = (Self::centre(&old) - Self::centre(&new)).norm();
                        self.rejected = if apart_m > self.opts.motion_m {
                            (self.rejected.0 + 1, apart_m)
                        } else {
                            (0, 0.0)
                        };
                        self.window = old.iter().copied().collect();
                        Decision::KeptOld
                    }
                }
            }
            _ => Decision::Stable,
        };
        // An adopted concept, or a full window without drift (the new samples agree with the
        // old), ends a contest.
        let agreed = decision == Decision::Stable && self.window.len() >= self.opts.window;
        if agreed || matches!(decision, Decision::AdoptedMotion | Decision::AdoptedNew) {
            self.rejected = (0, 0.0);
        }
        self.last = decision;
        let window: Vec<Scored> = self.window.iter().copied().collect();
        let small_step = self
            .last_output
            .is_none_or(|o| (o.point - z.point).norm() <= self.opts.max_step_m);
        let out = match decision {
            Decision::Stable => match (newest_ok, small_step) {
                (true, true) => z,
                // A reliable jump: hold the last output until the drift test decides.
                (true, false) => self.last_output.unwrap_or(z),
                (false, _) => self.best(&window).unwrap_or(z),
            },
            Decision::AdoptedMotion | Decision::AdoptedNew if newest_ok => z,
            _ => self.best(&window).unwrap_or(z),
        };
        self.last_output = Some(out);
        out
    }
}

/// Consolidators for a whole skeleton.
#[derive(Clone, Debug)]
pub struct Consolidator {
    joints: Vec<JointConsolidator>,
}

impl Consolidator {
    /// One consolidator per joint.
    pub fn new(joints: usize, opts: TemporalOptions) -> Self {
        Self {
            joints: (0..joints)
                .map(|_| JointConsolidator::new(opts.clone()))
                .collect(),
        }
    }

    /// Consolidates one frame: `None` joints (not triangulated) keep their window's best
    /// sample for a while ([`JointConsolidator::missing`]).
    pub fn push(&mut self, frame: &[Option<Scored>]) -> Vec<Option<Scored>> {
        self.joints
            .iter_mut()
            .zip(frame)
            .map(|(c, z)| match z {
                Some(z) => Some(c.push(*z)),
                None => c.missing(),
            })
            .collect()
    }

    /// The per-joint decisions of the last frame.
    pub fn decisions(&self) -> Vec<Decision> {
        self.joints.iter().map(|j| j.last).collect()
    }

    /// Per joint, how far from where it is held the cameras see it, when it is contested
    /// ([`JointConsolidator::contested_m`]).
    pub fn contested_m(&self) -> Vec<Option<f64>> {
        self.joints.iter().map(|j| j.contested_m()).collect()
    }
}
