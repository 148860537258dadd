//! Reliability-weighted fusion of the colour and depth branches.
//!
//! Each branch's reliability for a joint is its score divided by its typical squared pixel error
//! for that joint, so a branch that is both confident and usually accurate there dominates. The
//! typical errors are measured against the simulated suite's truth on seeds the evaluation does
//! not use (`autocbct dev fusion-calibrate`, written to `assets/models/fusion.json`). When the
//! two branches disagree by more than [`Fusion::gate`] combined typical errors, they saw
//! different things (a drape hides the arm from colour; a person's arm confuses depth) and the
//! more reliable one is taken alone instead of averaging the two.
//!
//! Which one is more reliable there is the [`Reliability`] classifier's call when the file
//! carries one (the shipped one does): it reads the pair of predictions and the depth under each
//! point, and its gate is fitted with it. Without one, the branch with the larger
//! score-over-typical-error is taken.

use std::path::{Path, PathBuf};

use glam::DVec2;

use super::DetectError;
use super::crop::UprightCrop;
use super::paper15::Scored;
use super::region::PatientRegion;
use super::reliability::{Pair, Reliability, Underfoot};
use crate::geometry::camera::Camera;
use crate::sensors::DepthImage;

/// The shipped fusion parameters.
pub fn default_path() -> PathBuf {
    crate::doctor::assets_dir()
        .join("models")
        .join("fusion.json")
}

/// The fusion's parameters.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Fusion {
    /// Typical (mean) pixel error of the colour branch per joint, PAPER15 order.
    pub rgb_err_px: Vec<f64>,
    /// The same for the depth branch.
    pub depth_err_px: Vec<f64>,
    /// Disagreement beyond this many combined typical errors picks one branch.
    pub gate: f64,
    /// How they were measured.
    #[serde(default)]
    pub provenance: String,
    /// The classifier that picks a branch when they disagree (replaces [`Fusion::gate`]).
    #[serde(default)]
    pub reliability: Option<Reliability>,
}

/// What the fusion may read of the view besides the two keypoints.
#[derive(Clone, Copy, Debug)]
pub struct ViewContext<'a> {
    /// The view's camera.
    pub camera: &'a Camera,
    /// Its aligned depth.
    pub depth: &'a DepthImage,
    /// Where the patient lies.
    pub region: &'a PatientRegion,
    /// The first-stage crop's side in image pixels.
    pub crop_side_px: f64,
}

impl<'a> ViewContext<'a> {
    /// The context of a view whose first stage ran on `crop`.
    pub fn new(
        camera: &'a Camera,
        depth: &'a DepthImage,
        region: &'a PatientRegion,
        crop: &UprightCrop,
    ) -> Self {
        Self {
            camera,
            depth,
            region,
            crop_side_px: crop.side_px(),
        }
    }
}

/// How one joint was fused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fused {
    /// The keypoint, image pixels.
    pub uv_px: DVec2,
    /// Its score.
    pub score: f64,
    /// The colour branch's share of the weight (1 = colour alone, 0 = depth alone).
    pub rgb_share: f64,
}

impl Fusion {
    /// Reads and checks a fusion file.
    pub fn read(path: &Path) -> Result<Self, DetectError> {
        let bad = |reason: String| DetectError::Fusion {
            path: path.display().to_string(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
        let f: Fusion = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        if f.rgb_err_px.len() != 15 || f.depth_err_px.len() != 15 {
            return Err(bad(format!(
                "expected 15 typical errors per branch, found {} and {}",
                f.rgb_err_px.len(),
                f.depth_err_px.len()
            )));
        }
        let ok = |v: &[f64]| v.iter().all(|e| e.is_finite() && *e > 0.0);
        if !(ok(&f.rgb_err_px) && ok(&f.depth_err_px) && f.gate.is_finite() && f.gate > 0.0) {
            return Err(bad(
                "typical errors and the gate must be positive numbers".into()
            ));
        }
        if let Some(r) = &f.reliability {
            r.check().map_err(bad)?;
        }
        Ok(f)
    }

    /// The two branches' combined typical error for a joint, pixels.
    pub fn combined_err_px(&self, joint: usize) -> f64 {
        self.rgb_err_px[joint].hypot(self.depth_err_px[joint])
    }

    /// The two branches averaged by score over squared typical error, the colour branch's
    /// weight times `p_rgb` and the depth branch's times `1 - p_rgb` (0.5: plain precision).
    pub fn average(
        &self,
        joint: usize,
        rgb: (DVec2, f64),
        depth: (DVec2, f64),
        p_rgb: f64,
    ) -> Fused {
        let (er, ed) = (self.rgb_err_px[joint], self.depth_err_px[joint]);
        let wr = p_rgb * rgb.1.max(1e-6) / (er * er);
        let wd = (1.0 - p_rgb) * depth.1.max(1e-6) / (ed * ed);
        let share = wr / (wr + wd).max(1e-300);
        Fused {
            uv_px: rgb.0 * share + depth.0 * (1.0 - share),
            score: rgb.1.max(depth.1),
            rgb_share: share,
        }
    }

    /// The pair the classifier reads, for one joint in one view.
    pub fn pair(
        joint: usize,
        rgb: (DVec2, f64),
        depth: (DVec2, f64),
        rgb_refined: bool,
        view: &ViewContext<'_>,
    ) -> Pair {
        let under = |uv| Underfoot::at(view.camera, view.depth, view.region, uv);
        Pair {
            joint,
            rgb,
            depth,
            rgb_under: under(rgb.0),
            depth_under: under(depth.0),
            rgb_refined,
            crop_side_px: view.crop_side_px,
        }
    }

    /// Fuses one joint's two detections (image pixels and scores). `view` lets the reliability
    /// classifier read the depth; without it (or without a classifier), a disagreement is
    /// settled by score over typical error.
    pub fn fuse(
        &self,
        joint: usize,
        rgb: Scored,
        depth: Scored,
        rgb_refined: bool,
        view: Option<&ViewContext<'_>>,
    ) -> Option<Fused> {
        let one = |(uv_px, score): (DVec2, f64), rgb_share| Fused {
            uv_px,
            score,
            rgb_share,
        };
        match (rgb, depth) {
            (None, None) => None,
            (Some(r), None) => Some(one(r, 1.0)),
            (None, Some(d)) => Some(one(d, 0.0)),
            (Some(r), Some(d)) => {
                let apart = (r.0 - d.0).length() / self.combined_err_px(joint);
                if let (Some(rel), Some(view)) = (&self.reliability, view) {
                    if apart <= rel.pick_gate {
                        return Some(self.average(joint, r, d, 0.5));
                    }
                    let p = rel.p_rgb(&Self::pair(joint, r, d, rgb_refined, view).features());
                    if rel.soft {
                        return Some(self.average(joint, r, d, p));
                    }
                    return Some(if p >= 0.5 { one(r, 1.0) } else { one(d, 0.0) });
                }
                if apart <= self.gate {
                    return Some(self.average(joint, r, d, 0.5));
                }
                let (er, ed) = (self.rgb_err_px[joint], self.depth_err_px[joint]);
                Some(if r.1 / (er * er) >= d.1 / (ed * ed) {
                    one(r, 1.0)
                } else {
                    one(d, 0.0)
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agreeing_branches_average_by_reliability_and_disagreeing_ones_pick() {
        let f = Fusion {
            rgb_err_px: vec![8.0; 15],
            depth_err_px: vec![4.0; 15],
            gate: 3.0,
            provenance: String::new(),
            reliability: None,
        };
        let fuse = |r: DVec2, sr, d: DVec2, sd| {
            let x = f
                .fuse(0, Some((r, sr)), Some((d, sd)), false, None)
                .unwrap();
            (x.uv_px, x.score, x.rgb_share)
        };
        let (p, s, share) = fuse(DVec2::new(10.0, 0.0), 0.8, DVec2::ZERO, 0.8);
        // Depth is four times as precise: it gets 4/5 of the weight.
        assert!((share - 0.2).abs() < 1e-9);
        assert!((p.x - 2.0).abs() < 1e-9 && s == 0.8);
        // 100 px apart is beyond 3 × √(64 + 16): the more reliable branch alone.
        let (p, _, share) = fuse(DVec2::new(100.0, 0.0), 0.9, DVec2::ZERO, 0.5);
        assert_eq!((p, share), (DVec2::ZERO, 0.0));
        let (p, _, share) = fuse(DVec2::new(100.0, 0.0), 0.9, DVec2::ZERO, 0.1);
        assert_eq!((p, share), (DVec2::new(100.0, 0.0), 1.0));
    }
}
