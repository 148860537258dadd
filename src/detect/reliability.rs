//! The reliability classifier: for one joint in one view, the probability that the colour
//! branch's keypoint is nearer the truth than the depth branch's.
//!
//! The paper scores each modality's reliability with a classifier over the single-modality
//! predictions, trained on which modality lies nearer the ground truth. Ours is a logistic
//! regression over what a single view tells about a pair of predictions ([`FEATURES`]): which
//! joint it is, both scores, how far apart the two points are, and what the aligned depth shows
//! under each point (its height over the patient surface, whether it lies off the patient
//! region, whether there is a return at all). A depth branch drawn to an object beside the
//! arm, or a colour branch guessing an arm under a drape, shows there.
//!
//! It is fitted by `autocbct dev fusion-calibrate` on the simulated suite's seeds 300 and up,
//! which no evaluation uses, with iteratively reweighted least squares and a small ridge. Each
//! pair is weighted by what a wrong choice costs: the two branches' difference in pixel error,
//! capped, so pairs where both are equally good teach nothing.

use glam::DVec2;
use nalgebra::{DMatrix, DVector, Point2};

use super::region::PatientRegion;
use super::visibility::median_depth_m;
use crate::geometry::camera::Camera;
use crate::sensors::DepthImage;

/// The number of features.
pub const N_FEATURES: usize = 26;

/// The features' names, in order (the first 15 are the joint, one-hot, in PAPER15 order).
pub const FEATURES: [&str; N_FEATURES] = [
    "joint_r_ankle",
    "joint_r_knee",
    "joint_r_hip",
    "joint_l_hip",
    "joint_l_knee",
    "joint_l_ankle",
    "joint_r_wrist",
    "joint_r_elbow",
    "joint_r_shoulder",
    "joint_l_shoulder",
    "joint_l_elbow",
    "joint_l_wrist",
    "joint_neck",
    "joint_head_top",
    "joint_nose",
    "rgb_score",
    "depth_score",
    "log_apart",
    "rgb_height_m",
    "depth_height_m",
    "rgb_off_patient_m",
    "depth_off_patient_m",
    "rgb_no_depth",
    "depth_no_depth",
    "rgb_refined",
    "score_gap_x_log_apart",
];

/// What the aligned depth shows under one candidate keypoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Underfoot {
    /// Height over the mattress, metres, clipped to [-0.1, 0.6] (0 without a return).
    pub height_m: f64,
    /// How far outside the patient region, metres, clipped to 0.3.
    pub off_patient_m: f64,
    /// No depth return around the point.
    pub no_depth: bool,
}

impl Underfoot {
    /// Reads the depth around `uv` (a 5×5 median) and places it on the patient surface.
    pub fn at(camera: &Camera, depth: &DepthImage, region: &PatientRegion, uv: DVec2) -> Self {
        let none = Self {
            height_m: 0.0,
            off_patient_m: 0.0,
            no_depth: true,
        };
        if !uv.is_finite() {
            return none;
        }
        let Some(d) = median_depth_m(depth, uv, 2) else {
            return none;
        };
        let p = region.surface(&camera.unproject(&Point2::new(uv.x, uv.y), d));
        let (lo, hi) = (
            region.foot_end_y_m.min(region.head_end_y_m),
            region.foot_end_y_m.max(region.head_end_y_m),
        );
        let off_x = (p.x.abs() - region.half_width_m).max(0.0);
        let off_y = (lo - p.y).max(p.y - hi).max(0.0);
        Self {
            height_m: p.z.clamp(-0.1, 0.6),
            off_patient_m: off_x.hypot(off_y).min(0.3),
            no_depth: false,
        }
    }
}

/// One joint's pair of predictions in one view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pair {
    /// The joint, PAPER15 index.
    pub joint: usize,
    /// The colour branch's keypoint and score.
    pub rgb: (DVec2, f64),
    /// The depth branch's.
    pub depth: (DVec2, f64),
    /// The depth under each.
    pub rgb_under: Underfoot,
    /// The depth under the depth branch's point.
    pub depth_under: Underfoot,
    /// The colour keypoint came from the second stage.
    pub rgb_refined: bool,
    /// The side of the first-stage crop in image pixels (the patient's length on screen).
    pub crop_side_px: f64,
}

impl Pair {
    /// The feature vector, in [`FEATURES`] order.
    pub fn features(&self) -> [f64; N_FEATURES] {
        let mut x = [0.0; N_FEATURES];
        if self.joint < 15 {
            x[self.joint] = 1.0;
        }
        let (sr, sd) = (self.rgb.1.clamp(0.0, 1.0), self.depth.1.clamp(0.0, 1.0));
        let apart = (self.rgb.0 - self.depth.0).length() / self.crop_side_px.max(1.0);
        let log_apart = (1.0 + 100.0 * apart).ln();
        let flag = |b: bool| f64::from(u8::from(b));
        x[15] = sr;
        x[16] = sd;
        x[17] = log_apart;
        x[18] = self.rgb_under.height_m;
        x[19] = self.depth_under.height_m;
        x[20] = self.rgb_under.off_patient_m;
        x[21] = self.depth_under.off_patient_m;
        x[22] = flag(self.rgb_under.no_depth);
        x[23] = flag(self.depth_under.no_depth);
        x[24] = flag(self.rgb_refined);
        x[25] = (sr - sd) * log_apart;
        x
    }
}

/// A fitted classifier.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Reliability {
    /// The features' names, as [`FEATURES`] (checked at load).
    pub features: Vec<String>,
    /// The logistic regression's weights, one per feature (no separate intercept: the joint
    /// one-hot carries it).
    pub weights: Vec<f64>,
    /// Branches further apart than this many combined typical errors are not averaged: the
    /// classifier picks one.
    pub pick_gate: f64,
    /// On its own training pairs: how often the branch it picks is the nearer one, percent.
    pub train_accuracy_pct: f64,
    /// Beyond the gate, blend the branches by the probability times each one's precision
    /// instead of taking the likelier one alone.
    #[serde(default)]
    pub soft: bool,
}

impl Reliability {
    /// Checks the features and weights fit this build.
    pub fn check(&self) -> Result<(), String> {
        if self.features.len() != N_FEATURES || self.weights.len() != N_FEATURES {
            return Err(format!(
                "the reliability classifier has {} features and {} weights; this build expects {N_FEATURES}",
                self.features.len(),
                self.weights.len()
            ));
        }
        if let Some((i, (a, b))) = self
            .features
            .iter()
            .zip(FEATURES)
            .enumerate()
            .find(|(_, (a, b))| a.as_str() != *b)
        {
            return Err(format!(
                "reliability feature {i} is {a:?}, this build expects {b:?}"
            ));
        }
        if !(self.weights.iter().all(|w| w.is_finite())
            && self.pick_gate.is_finite()
            && self.pick_gate > 0.0)
        {
            return Err("reliability weights and pick_gate must be finite (gate > 0)".into());
        }
        Ok(())
    }

    /// The probability that the colour keypoint is the nearer one.
    pub fn p_rgb(&self, x: &[f64; N_FEATURES]) -> f64 {
        let z: f64 = self.weights.iter().zip(x).map(|(w, x)| w * x).sum();
        1.0 / (1.0 + (-z).exp())
    }

    /// Fits the weights to pairs labelled `rgb_nearer`, each with a weight, by iteratively
    /// reweighted least squares with a ridge of `l2`; `pick_gate` is set by the caller.
    pub fn fit(samples: &[([f64; N_FEATURES], bool, f64)], l2: f64) -> Self {
        let n = samples.len();
        let x = DMatrix::from_fn(n, N_FEATURES, |i, j| samples[i].0[j]);
        let y = DVector::from_fn(n, |i, _| f64::from(u8::from(samples[i].1)));
        let sw = DVector::from_fn(n, |i, _| samples[i].2.max(0.0));
        let mut beta = DVector::zeros(N_FEATURES);
        for _ in 0..30 {
            let z = &x * &beta;
            let p = z.map(|z| 1.0 / (1.0 + (-z).exp()));
            let w = DVector::from_fn(n, |i, _| sw[i] * (p[i] * (1.0 - p[i])).max(1e-6));
            let g = x.transpose() * sw.component_mul(&(&y - &p)) - &beta * l2;
            // Xᵀ W X with W diagonal: the rows of X scaled by w, not an n × n matrix.
            let xw = DMatrix::from_fn(n, N_FEATURES, |i, j| x[(i, j)] * w[i]);
            let mut h = x.transpose() * xw;
            for d in 0..N_FEATURES {
                h[(d, d)] += l2;
            }
            let Some(step) = h.cholesky().map(|c| c.solve(&g)) else {
                break;
            };
            beta += &step;
            if step.norm() < 1e-8 {
                break;
            }
        }
        let model = Self {
            features: FEATURES.iter().map(|s| (*s).to_owned()).collect(),
            weights: beta.iter().copied().collect(),
            pick_gate: 1.0,
            train_accuracy_pct: 0.0,
            soft: false,
        };
        let (mut right, mut total) = (0.0, 0.0);
        for (x, nearer, w) in samples {
            total += w;
            if (model.p_rgb(x) >= 0.5) == *nearer {
                right += w;
            }
        }
        Self {
            train_accuracy_pct: 100.0 * right / f64::max(total, 1e-12),
            ..model
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn under(height_m: f64) -> Underfoot {
        Underfoot {
            height_m,
            off_patient_m: 0.0,
            no_depth: false,
        }
    }

    #[test]
    fn it_learns_which_branch_a_cue_favours() {
        // The colour branch is nearer whenever the depth branch's point lies high above the
        // mattress (drawn to something on top), and the depth branch otherwise.
        let mut samples = Vec::new();
        for k in 0..400 {
            let high = k % 2 == 0;
            let pair = Pair {
                joint: k % 15,
                rgb: (DVec2::new(100.0, 100.0), 0.5 + 0.001 * (k % 7) as f64),
                depth: (DVec2::new(130.0, 100.0), 0.6),
                rgb_under: under(0.1),
                depth_under: under(if high { 0.45 } else { 0.12 }),
                rgb_refined: false,
                crop_side_px: 400.0,
            };
            samples.push((pair.features(), high, 1.0));
        }
        let model = Reliability::fit(&samples, 1e-3);
        model.check().unwrap();
        assert!(
            model.train_accuracy_pct > 99.0,
            "{}",
            model.train_accuracy_pct
        );
        let mut p = Pair {
            joint: 6,
            rgb: (DVec2::new(100.0, 100.0), 0.5),
            depth: (DVec2::new(130.0, 100.0), 0.6),
            rgb_under: under(0.1),
            depth_under: under(0.5),
            rgb_refined: false,
            crop_side_px: 400.0,
        };
        assert!(model.p_rgb(&p.features()) > 0.9);
        p.depth_under = under(0.1);
        assert!(model.p_rgb(&p.features()) < 0.1);
    }

    #[test]
    fn a_classifier_for_other_features_is_refused() {
        let mut m = Reliability {
            features: FEATURES.iter().map(|s| (*s).to_owned()).collect(),
            weights: vec![0.0; N_FEATURES],
            pick_gate: 1.0,
            train_accuracy_pct: 50.0,
            soft: false,
        };
        assert!(m.check().is_ok());
        m.features[17] = "apart_px".into();
        assert!(m.check().unwrap_err().contains("log_apart"));
        m.features.pop();
        assert!(m.check().unwrap_err().contains("expects 26"));
    }
}
