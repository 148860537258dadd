//! The `track.json` format `autocbct track` writes:
//!
//! ```json
//! {"source": "rec.mcap", "joints": ["right_ankle", ...], "cameras": ["cam0", ...],
//!  "frames": [{"index": 0, "t_s": 0.0,
//!              "joints": [{"xyz": [x, y, z], "rho": ρ, "visibility": v, "reprojection_px": ℓ,
//!                          "cameras": ["cam0", "cam2"], "contested_m": null or d} or null, ...],
//!              "theta": [72 values] or null, "betas": [10 values] or null,
//!              "targets": {"radial_artery_right": {"xyz": [...], "normal": [...], "radius95_m": r}},
//!              "body_error": null or "why there is no body",
//!              "times": {"detect_ms": ..., "triangulate_ms": ..., "temporal_ms": ..., "body_ms": ...}}],
//!  "latency_ms": {"detect": {"median": m, "p95": p}, ...},
//!  "camera_exclusion": [["cam0", 0.05], ...], "camera_hidden": [["cam0", 0.07], ...]}
//! ```
//!
//! Metres in the room (calibration) frame. The joints are the consolidated ones; `cameras` names
//! the views the frame's own triangulation used (empty when the joint was held from earlier);
//! `contested_m`, how far away the cameras keep seeing a joint the consolidation holds where it
//! was ([`super::contest`]; the targets it places are widened by as much).

use std::collections::BTreeMap;

use super::{StageTimes, TrackFrame};
use crate::body::RoiId;
use crate::body::joints::PAPER15;

/// One joint.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointJson {
    /// Room frame, metres.
    pub xyz: [f64; 3],
    /// Confidence ρ.
    pub rho: f64,
    /// Visibility v.
    pub visibility: f64,
    /// Reprojection error ℓ, pixels.
    pub reprojection_px: f64,
    /// The cameras this frame's triangulation used.
    pub cameras: Vec<String>,
    /// How far from here the cameras keep seeing the joint, metres, when it is contested.
    #[serde(default)]
    pub contested_m: Option<f64>,
}

/// A target.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TargetJson {
    /// Room frame, metres.
    pub xyz: [f64; 3],
    /// Outward surface normal (zero for interior targets).
    pub normal: [f64; 3],
    /// The 95 % radius of the position, metres.
    pub radius95_m: f64,
    /// Moved onto what the depth images show (the head top onto the crown), not the mesh's.
    #[serde(default)]
    pub refined_on_depth: bool,
}

/// One frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameJson {
    /// The frameset's index.
    pub index: u64,
    /// Its time, seconds.
    pub t_s: f64,
    /// The 15 joints.
    pub joints: Vec<Option<JointJson>>,
    /// SMPL pose θ.
    pub theta: Option<Vec<f64>>,
    /// Shape β.
    pub betas: Option<Vec<f64>>,
    /// The targets by key.
    pub targets: BTreeMap<String, TargetJson>,
    /// Why there is no body, when there is none.
    pub body_error: Option<String>,
    /// Stage times, milliseconds.
    pub times: StageTimesJson,
}

/// Stage times, milliseconds.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageTimesJson {
    /// 2D keypoints.
    pub detect_ms: f64,
    /// Triangulation.
    pub triangulate_ms: f64,
    /// Temporal consolidation.
    pub temporal_ms: f64,
    /// Body and targets.
    pub body_ms: f64,
    /// The targets refined on depth.
    #[serde(default)]
    pub depth_refine_ms: f64,
}

/// Median and 95th percentile.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Latency {
    /// Median, milliseconds.
    pub median: f64,
    /// 95th percentile, milliseconds.
    pub p95: f64,
}

/// The whole file.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackJson {
    /// The input.
    pub source: String,
    /// Joint names.
    pub joints: Vec<String>,
    /// Camera names.
    pub cameras: Vec<String>,
    /// The frames.
    pub frames: Vec<FrameJson>,
    /// Per stage.
    pub latency_ms: BTreeMap<String, Latency>,
    /// Per camera, the share of joints it was left out of.
    pub camera_exclusion: Vec<(String, f64)>,
    /// Per camera, the share of the joints it detected that were hidden from its view
    /// (something in front of them; those are not counted in `camera_exclusion`).
    #[serde(default)]
    pub camera_hidden: Vec<(String, f64)>,
    /// The detections' noise per axis at the end, pixels, estimated from the joints three or
    /// more cameras saw (null before 45 of them); the triangulation's Huber threshold follows it.
    #[serde(default)]
    pub detection_noise_px: Option<f64>,
    /// The patient position tracked with, and its check against the cameras at the end
    /// ([`super::position`]).
    #[serde(default)]
    pub patient_position: Option<PositionJson>,
}

/// The patient position in the output.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PositionJson {
    /// `head first` or `feet first`.
    pub set: String,
    /// `agrees`, `unsure`, `contradicted` or `pending` (never checked).
    pub check: String,
    /// The last checks' mean keypoint confidence as set, and the other way round.
    pub confidence: Option<[f64; 2]>,
}

impl PositionJson {
    /// The check's state.
    pub fn of(check: &super::position::PositionCheck) -> Self {
        use super::position::Verdict;
        Self {
            set: super::position::position_name(check.head_first).to_owned(),
            check: match check.verdict() {
                Verdict::Pending => "pending",
                Verdict::Agrees => "agrees",
                Verdict::Unsure => "unsure",
                Verdict::Contradicted => "contradicted",
            }
            .to_owned(),
            confidence: check.confidences(),
        }
    }
}

/// Per camera, the share of its detected joints hidden from its view over `frames` (each
/// frame's [`TrackFrame::camera_use`], in the order of `cameras`).
pub fn hidden_shares<'a>(
    cameras: &[String],
    frames: impl IntoIterator<Item = &'a [super::CameraUse]>,
) -> Vec<(String, f64)> {
    let mut totals = vec![super::CameraUse::default(); cameras.len()];
    for f in frames {
        for (t, u) in totals.iter_mut().zip(f) {
            t.add(u);
        }
    }
    cameras
        .iter()
        .zip(&totals)
        .map(|(n, t)| (n.clone(), t.hidden_share()))
        .collect()
}

/// A tracked frame as JSON; `cameras` in triangulation order.
pub fn frame_json(f: &TrackFrame, cameras: &[String]) -> FrameJson {
    let joints = f
        .joints
        .iter()
        .zip(&f.raw)
        .zip(f.contested_m.iter().chain(std::iter::repeat(&None)))
        .map(|((j, raw), contested_m)| {
            j.map(|s| JointJson {
                xyz: [s.point.x, s.point.y, s.point.z],
                rho: s.scores[0],
                visibility: s.scores[1],
                reprojection_px: 1.0 / s.scores[2].max(1e-9),
                cameras: raw
                    .as_ref()
                    .filter(|r| (r.point - s.point).norm() < 1e-9)
                    .map(|r| {
                        r.cameras
                            .iter()
                            .filter_map(|c| cameras.get(*c).cloned())
                            .collect()
                    })
                    .unwrap_or_default(),
                contested_m: *contested_m,
            })
        })
        .collect();
    let (theta, betas, targets, body_error) = match &f.body {
        Ok(b) => (
            Some(b.fit.params.theta72().to_vec()),
            Some(b.fit.params.betas.to_vec()),
            b.targets
                .iter()
                .map(|t| {
                    (
                        t.location.id.key().to_owned(),
                        TargetJson {
                            xyz: t.location.position.to_array(),
                            normal: t.location.normal.to_array(),
                            radius95_m: t.radius95_m,
                            refined_on_depth: match t.location.id {
                                RoiId::HeadTop => f.crown.is_some(),
                                RoiId::RadialArteryRight => f.forearms[0].is_some(),
                                RoiId::RadialArteryLeft => f.forearms[1].is_some(),
                                _ => false,
                            },
                        },
                    )
                })
                .collect(),
            None,
        ),
        Err(e) => (None, None, BTreeMap::new(), Some(e.clone())),
    };
    let StageTimes {
        detect_ms,
        triangulate_ms,
        temporal_ms,
        body_ms,
        depth_refine_ms,
    } = f.times;
    FrameJson {
        index: f.index,
        t_s: f.stamp_ns as f64 * 1e-9,
        joints,
        theta,
        betas,
        targets,
        body_error,
        times: StageTimesJson {
            detect_ms,
            triangulate_ms,
            temporal_ms,
            body_ms,
            depth_refine_ms,
        },
    }
}

/// The median and p95 of each stage, and of the 3D stages together (triangulation, temporal,
/// body).
pub fn latency_summary(times: &[StageTimes]) -> BTreeMap<String, Latency> {
    let stat = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            if v.is_empty() {
                f64::NAN
            } else {
                v[((v.len() - 1) as f64 * q).round() as usize]
            }
        };
        Latency {
            median: at(0.5),
            p95: at(0.95),
        }
    };
    let mut out = BTreeMap::new();
    out.insert(
        "detect".into(),
        stat(times.iter().map(|t| t.detect_ms).collect()),
    );
    out.insert(
        "triangulate".into(),
        stat(times.iter().map(|t| t.triangulate_ms).collect()),
    );
    out.insert(
        "temporal".into(),
        stat(times.iter().map(|t| t.temporal_ms).collect()),
    );
    out.insert(
        "body".into(),
        stat(times.iter().map(|t| t.body_ms).collect()),
    );
    out.insert(
        "depth_refine".into(),
        stat(times.iter().map(|t| t.depth_refine_ms).collect()),
    );
    out.insert(
        "patient_3d".into(),
        stat(
            times
                .iter()
                .map(|t| t.triangulate_ms + t.temporal_ms + t.body_ms)
                .collect(),
        ),
    );
    out.insert(
        "total".into(),
        stat(
            times
                .iter()
                .map(|t| {
                    t.detect_ms + t.triangulate_ms + t.temporal_ms + t.body_ms + t.depth_refine_ms
                })
                .collect(),
        ),
    );
    out
}

/// The joint names, in output order.
pub fn joint_names() -> Vec<String> {
    PAPER15.iter().map(|s| (*s).to_owned()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::CameraUse;

    #[test]
    fn hidden_shares_pool_the_frames_per_camera() {
        let use_of = |offered, hidden| CameraUse {
            offered,
            left_out: 0,
            hidden,
        };
        let frames = [
            vec![use_of(15, 0), use_of(10, 5)],
            vec![use_of(12, 3), use_of(15, 0)],
        ];
        let names = ["cam0".to_owned(), "cam1".to_owned()];
        let shares = hidden_shares(&names, frames.iter().map(Vec::as_slice));
        assert_eq!(shares[0], ("cam0".to_owned(), 0.1));
        assert_eq!(shares[1].0, "cam1");
        assert!((shares[1].1 - 5.0 / 30.0).abs() < 1e-12);
        let none = hidden_shares(&names, std::iter::empty());
        assert_eq!(none[0].1, 0.0, "no detections: nothing hidden");
    }
}
