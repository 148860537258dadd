//! The `detections.json` interchange format (so the same inputs feed Pose2Sim and aniposelib):
//!
//! ```json
//! {"joints": ["right_ankle", ...], "cameras": ["cam0", ...],
//!  "frames": [ [ [ [u, v, confidence] or null, ...per joint ], ...per camera ], ...per frame ]}
//! ```
//!
//! Pixels are in the undistorted image. The output of `autocbct triangulate` is, per frame and
//! joint, `{"xyz": [x, y, z] or null, "reprojection_px": e, "cameras": [names]}`, metres in the
//! calibration's world frame.

use std::path::Path;

/// What can go wrong reading detections.
#[derive(Debug, thiserror::Error)]
pub enum DetectionsError {
    /// The file could not be read or parsed.
    #[error("detections {path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A frame has the wrong shape.
    #[error("detections {path}: frame {frame}, {what}")]
    Shape {
        /// The file.
        path: String,
        /// The frame index.
        frame: usize,
        /// What is wrong, naming the camera when it applies.
        what: String,
    },
}

/// The parsed file.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Detections {
    /// Joint names.
    pub joints: Vec<String>,
    /// Camera names.
    pub cameras: Vec<String>,
    /// frames × cameras × joints of `[u, v, confidence]` or null.
    pub frames: Vec<Vec<Vec<Option<[f64; 3]>>>>,
}

impl Detections {
    /// Reads and checks a file: every frame has one entry per camera and each of those one per
    /// joint.
    pub fn read(path: &Path) -> Result<Self, DetectionsError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| DetectionsError::File {
            path: p.clone(),
            reason: e.to_string(),
        })?;
        let d: Detections = serde_json::from_str(&text).map_err(|e| DetectionsError::File {
            path: p.clone(),
            reason: e.to_string(),
        })?;
        for (f, frame) in d.frames.iter().enumerate() {
            if frame.len() != d.cameras.len() {
                return Err(DetectionsError::Shape {
                    path: p,
                    frame: f,
                    what: format!(
                        "{} camera entries for {} cameras ({})",
                        frame.len(),
                        d.cameras.len(),
                        d.cameras.join(", ")
                    ),
                });
            }
            for (c, cam) in frame.iter().enumerate() {
                if cam.len() != d.joints.len() {
                    return Err(DetectionsError::Shape {
                        path: p,
                        frame: f,
                        what: format!(
                            "camera '{}' has {} joints, expected {}",
                            d.cameras[c],
                            cam.len(),
                            d.joints.len()
                        ),
                    });
                }
                if let Some(bad) = cam
                    .iter()
                    .flatten()
                    .find(|v| v.iter().any(|x| !x.is_finite()))
                {
                    return Err(DetectionsError::Shape {
                        path: p,
                        frame: f,
                        what: format!("camera '{}' has a non-finite value {bad:?}", d.cameras[c]),
                    });
                }
            }
        }
        Ok(d)
    }
}

/// One joint's output.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointOut {
    /// The point, or null.
    pub xyz: Option<[f64; 3]>,
    /// Mean reprojection error over the cameras used, pixels.
    pub reprojection_px: Option<f64>,
    /// The cameras used.
    pub cameras: Vec<String>,
}

/// The whole output.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TriangulationOut {
    /// Joint names.
    pub joints: Vec<String>,
    /// frames × joints.
    pub frames: Vec<Vec<JointOut>>,
    /// Per camera: the share of its detections left out.
    pub camera_exclusion: Vec<(String, f64)>,
    /// The detections' noise per axis at the end, pixels, estimated from the joints three or
    /// more cameras saw (null before 45 of them); the refinement's Huber threshold follows it.
    #[serde(default)]
    pub detection_noise_px: Option<f64>,
}
