//! Reliability-weighted fusion of the colour and depth branches.
//!
//! Each branch's reliability for a joint is its score divided by its typical squared pixel error
//! for that joint, so a branch that is both confident and usually accurate there dominates. The
//! typical errors are measured against the simulated suite's truth on seeds the evaluation does
//! not use (`autocbct dev fusion-calibrate`, written to `assets/models/fusion.json`). When the
//! two branches disagree by more than [`Fusion::gate`] combined typical errors, they saw
//! different things (a drape hides the arm from colour; a person's arm confuses depth) and the
//! more reliable one is taken alone instead of averaging the two.

use std::path::{Path, PathBuf};

use glam::DVec2;

use super::DetectError;
use super::paper15::Scored;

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
        Ok(f)
    }

    /// Fuses one joint's two detections (image pixels and scores); also returns the colour
    /// branch's share of the weight (1 = colour alone, 0 = depth alone).
    pub fn fuse(&self, joint: usize, rgb: Scored, depth: Scored) -> Option<(DVec2, f64, f64)> {
        match (rgb, depth) {
            (None, None) => None,
            (Some((p, s)), None) => Some((p, s, 1.0)),
            (None, Some((p, s))) => Some((p, s, 0.0)),
            (Some((pr, sr)), Some((pd, sd))) => {
                let (er, ed) = (self.rgb_err_px[joint], self.depth_err_px[joint]);
                let wr = sr.max(1e-6) / (er * er);
                let wd = sd.max(1e-6) / (ed * ed);
                let apart = (pr - pd).length();
                if apart > self.gate * (er * er + ed * ed).sqrt() {
                    return Some(if wr >= wd {
                        (pr, sr, 1.0)
                    } else {
                        (pd, sd, 0.0)
                    });
                }
                let share = wr / (wr + wd);
                Some((pr * share + pd * (1.0 - share), sr.max(sd), share))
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
        };
        let (p, s, share) = f
            .fuse(
                0,
                Some((DVec2::new(10.0, 0.0), 0.8)),
                Some((DVec2::new(0.0, 0.0), 0.8)),
            )
            .unwrap();
        // Depth is four times as precise: it gets 4/5 of the weight.
        assert!((share - 0.2).abs() < 1e-9);
        assert!((p.x - 2.0).abs() < 1e-9 && s == 0.8);
        // 100 px apart is beyond 3 × √(64 + 16): the more reliable branch alone.
        let (p, _, share) = f
            .fuse(
                0,
                Some((DVec2::new(100.0, 0.0), 0.9)),
                Some((DVec2::ZERO, 0.5)),
            )
            .unwrap();
        assert_eq!((p, share), (DVec2::ZERO, 0.0));
        let (p, _, share) = f
            .fuse(
                0,
                Some((DVec2::new(100.0, 0.0), 0.9)),
                Some((DVec2::ZERO, 0.1)),
            )
            .unwrap();
        assert_eq!((p, share), (DVec2::new(100.0, 0.0), 1.0));
    }
}
