//! 2D keypoint detection: the paper's 15 joints in every camera view, each with a confidence ρ
//! and a visibility v.
//!
//! - [`sidecar`]: the JSON that describes a keypoint model, checked against the model at load.
//! - [`crop`]: upright crops, so the lying patient stands head-up in the network's input.
//! - [`onnx`]: a sidecar-described network run through the inference backend ([`Detector`]).
//! - [`paper15`]: COCO-17 (or any named set) to the paper's 15 joints (neck, head top).
//! - [`visibility`]: inside the frustum, and not occluded, from the aligned depth.
//! - [`multiview`]: all views in parallel, both stages, both branches.
//! - [`view`]: one view's two branches, side by side, and their fusion.
//! - [`zoom`]: the second stage's upper-body crop and the rule by which it refines.
//! - [`parts`]: the second stage's tight crops of each forearm and the head.
//! - [`depth_runs`]: the depth network on shifted (and mirrored) copies of a crop, merged.
//! - [`twin`]: two sessions of one network, so a batch of crops can use both cores.
//! - [`score`]: PCK and pixel errors against the simulated suite's truth.
//!
//! - [`fusion`]: the colour and depth branches weighted by their reliability per joint.
//! - [`reliability`]: the classifier that says which branch to trust where they disagree.
//!
//! What ships: the colour branch (MoveNet Lightning, converted here) and the depth branch (a
//! height-map heatmap network trained here on the simulated suite, with its zoom and part networks
//! for the second stage, fine-tuned from it), each with its sidecar.

pub mod crop;
pub mod depth_runs;
pub mod fusion;
pub mod multiview;
pub mod onnx;
pub mod paper15;
pub mod parts;
pub mod region;
pub mod reliability;
pub mod score;
pub mod sidecar;
pub mod training;
pub mod twin;
pub mod view;
pub mod visibility;
pub mod zoom;

#[cfg(test)]
pub(crate) mod testing {
    //! What the detector modules' tests share.

    use std::sync::Arc;

    use crate::sensors::{DepthImage, RgbImage, View};

    /// A view of `camera` with empty images, for fake networks that do not read them.
    pub fn empty_view(camera: &str) -> View {
        View {
            camera: camera.into(),
            stamp_ns: 0,
            rgb: Arc::new(RgbImage {
                width: 0,
                height: 0,
                data: Vec::new(),
            }),
            depth: Arc::new(DepthImage {
                width: 0,
                height: 0,
                depth_mm: Vec::new(),
            }),
        }
    }
}

use glam::DVec2;

pub use crop::UprightCrop;
pub use multiview::{Branches, MultiViewDetector, ViewDetections};
pub use region::PatientRegion;
pub use sidecar::{Branch, Sidecar};

use crate::geometry::camera::Camera;
use crate::ml::MlError;
use crate::sensors::View;

/// What can go wrong loading or running a detector.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// The sidecar could not be read, or says something the detector cannot use.
    #[error("keypoint model sidecar {path}: {reason}")]
    Sidecar {
        /// The sidecar file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// The fusion's parameters could not be read or are not usable.
    #[error("keypoint fusion parameters {path}: {reason}")]
    Fusion {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// The model does not fit its sidecar, or its output is unusable.
    #[error("keypoint model {model}: {reason}")]
    Model {
        /// The model.
        model: String,
        /// What is wrong.
        reason: String,
    },
    /// The inference backend failed.
    #[error(transparent)]
    Ml(#[from] MlError),
    /// The inputs do not fit together.
    #[error("keypoint detection: {0}")]
    Input(String),
}

/// A network's keypoint in image pixels with its score, in the network's joint order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RawKeypoint {
    /// Image pixel (NaN when the network gave none).
    pub uv_px: DVec2,
    /// The network's score in [0, 1].
    pub score: f64,
}

/// A detected joint of the paper's 15.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Keypoint2d {
    /// Image pixel.
    pub uv_px: [f64; 2],
    /// Confidence ρ in [0, 1].
    pub rho: f64,
    /// Visibility v in [0, 1]: inside the frustum and not occluded.
    pub visibility: f64,
    /// True when the second stage refined it.
    pub refined: bool,
}

/// A keypoint network for one view.
pub trait Detector: Send {
    /// A name for messages.
    fn name(&self) -> &str;
    /// Colour or depth.
    fn branch(&self) -> Branch;
    /// The joint names, in output order.
    fn joints(&self) -> &[String];
    /// The side of the square input, pixels.
    fn input_size(&self) -> u32;
    /// The side of the heatmap grid the keypoints are decoded from (a quarter of the input
    /// unless the model says otherwise).
    fn heatmap_side(&self) -> u32 {
        (self.input_size() / 4).max(1)
    }
    /// Runs on a crop of a view seen by `camera`; keypoints come back in image pixels.
    fn detect(
        &mut self,
        view: &View,
        camera: &Camera,
        region: &PatientRegion,
        crop: &UprightCrop,
    ) -> Result<Vec<RawKeypoint>, DetectError>;
    /// Runs on several crops of one view, one keypoint list per crop in their order. The
    /// default runs them one by one; a network with a dynamic batch takes them in one call,
    /// with the same result.
    fn detect_many(
        &mut self,
        view: &View,
        camera: &Camera,
        region: &PatientRegion,
        crops: &[UprightCrop],
    ) -> Result<Vec<Vec<RawKeypoint>>, DetectError> {
        crops
            .iter()
            .map(|c| self.detect(view, camera, region, c))
            .collect()
    }
}
