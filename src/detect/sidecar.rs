//! The sidecar JSON that describes a keypoint model: its file, input and output tensors, the
//! joint order, provenance and licence.
//!
//! Every model the detector loads, shipped or a user's own, comes with one. The model is checked
//! against it at load, so a model that does not fit is refused with both shapes named instead of
//! producing garbage keypoints.

use std::path::{Path, PathBuf};

use super::DetectError;
use crate::ml::{ElemType, InferenceModel};

/// The largest input side a sidecar may declare, pixels (a crop, not a whole image).
pub const MAX_INPUT_SIDE: usize = 2048;

/// Which image a model reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Branch {
    /// Colour images.
    Rgb,
    /// Depth images.
    Depth,
}

/// The input tensor.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InputSpec {
    /// The tensor's name in the graph.
    pub name: String,
    /// `[1, H, W, C]` for NHWC.
    pub shape: Vec<usize>,
    /// `int32` or `float32`.
    pub dtype: String,
    /// `NHWC` (the only layout read so far).
    pub layout: String,
    /// `RGB` for colour; `depth_m` for depth in metres, or `height_m` for the height above the
    /// patient surface in metres (see [`super::crop::UprightCrop::sample_height`]).
    pub channels: String,
    /// The value range the pixels are mapped to, e.g. `[0, 255]`.
    pub range: [f64; 2],
}

/// The output tensor.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OutputSpec {
    /// The tensor's name in the graph.
    pub name: String,
    /// `[1, 1, J, 3]` for `keypoint_yx_score`.
    pub shape: Vec<usize>,
    /// `float32`.
    pub dtype: String,
    /// `keypoint_yx_score`: one (y, x, score) row per joint.
    pub layout: String,
    /// `normalized`: coordinates in [0, 1] of the input image.
    pub coordinates: String,
    /// The side of the network's heatmap grid, when it decodes a heatmap inside the graph: the
    /// depth branch's shifted runs move the crop by half of its cell. A quarter of the input
    /// when absent, as in HRNet-style networks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heatmap_side: Option<u32>,
}

/// Where a model comes from.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Provenance {
    /// The package or dataset it was taken from.
    pub source: String,
    /// How it was converted or trained.
    #[serde(default)]
    pub recipe: Option<String>,
}

/// A parsed sidecar.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sidecar {
    /// A short name.
    pub name: String,
    /// Colour or depth.
    pub branch: Branch,
    /// The ONNX file, relative to the sidecar.
    pub file: String,
    /// The ONNX file's SHA-256, checked at load when given.
    #[serde(default)]
    pub sha256: Option<String>,
    /// The input.
    pub input: InputSpec,
    /// The output.
    pub output: OutputSpec,
    /// The joint names, in output order (COCO or the paper's names; see `body::joints`).
    pub joints: Vec<String>,
    /// Where it comes from.
    pub provenance: Provenance,
    /// The licence of the weights.
    pub licence: String,
}

impl Sidecar {
    /// Reads a sidecar and checks what can be checked without the model; returns it with the
    /// model's path.
    pub fn read(path: &Path) -> Result<(Self, PathBuf), DetectError> {
        let bad = |reason: String| DetectError::Sidecar {
            path: path.display().to_string(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
        let s: Sidecar = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        s.check().map_err(bad)?;
        let model = path
            .parent()
            .unwrap_or_else(|| Path::new("."))
            .join(&s.file);
        Ok((s, model))
    }

    fn check(&self) -> Result<(), String> {
        let i = &self.input;
        if i.layout != "NHWC" || i.shape.len() != 4 || i.shape[0] != 1 {
            return Err(format!(
                "input: expected layout NHWC with shape [1, H, W, C], found {} {:?}",
                i.layout, i.shape
            ));
        }
        let channels = match (self.branch, i.channels.as_str()) {
            (Branch::Rgb, "RGB") => 3,
            (Branch::Depth, "depth_m" | "height_m") if i.dtype == "float32" => 1,
            (b, c) => {
                return Err(format!(
                    "input: channels {c:?} ({}) do not fit the {b:?} branch (RGB; float32 depth_m or height_m)",
                    i.dtype
                ));
            }
        };
        if i.shape[3] != channels
            || i.shape[1] < 16
            || i.shape[1] > MAX_INPUT_SIDE
            || i.shape[2] != i.shape[1]
        {
            return Err(format!(
                "input: expected a square [1, S, S, {channels}] with S from 16 to {MAX_INPUT_SIDE}, found {:?}",
                i.shape
            ));
        }
        if !matches!(i.dtype.as_str(), "int32" | "float32") {
            return Err(format!(
                "input: dtype {} (int32 or float32 are read)",
                i.dtype
            ));
        }
        if !(i.range[0].is_finite() && i.range[1].is_finite() && i.range[1] > i.range[0]) {
            return Err(format!("input: range {:?} is not increasing", i.range));
        }
        let o = &self.output;
        if o.layout != "keypoint_yx_score" || o.coordinates != "normalized" {
            return Err(format!(
                "output: layout {} with {} coordinates; keypoint_yx_score, normalized is read",
                o.layout, o.coordinates
            ));
        }
        let want = [1, 1, self.joints.len(), 3];
        if o.shape != want {
            return Err(format!(
                "output: expected shape {want:?} for {} joints, found {:?}",
                self.joints.len(),
                o.shape
            ));
        }
        if self.joints.is_empty() {
            return Err("joints: the list is empty".into());
        }
        if let Some(side) = o.heatmap_side
            && (side == 0 || side as usize > i.shape[1])
        {
            return Err(format!(
                "output: heatmap_side {side} must be between 1 and the input side {}",
                i.shape[1]
            ));
        }
        Ok(())
    }

    /// The side of the heatmap the keypoints are decoded from: `output.heatmap_side`, or a
    /// quarter of the input side when absent.
    pub fn heatmap_side(&self) -> u32 {
        let input = self.input.shape.get(1).copied().unwrap_or(4) as u32;
        self.output.heatmap_side.unwrap_or(input / 4).max(1)
    }

    /// The input's element type.
    pub fn input_elem(&self) -> ElemType {
        if self.input.dtype == "int32" {
            ElemType::I32
        } else {
            ElemType::F32
        }
    }

    /// Checks a loaded model against the sidecar: tensor names, element types and shapes.
    pub fn check_model(&self, model: &dyn InferenceModel) -> Result<(), DetectError> {
        let mismatch = |what: &str, expected: String, found: String| DetectError::Model {
            model: model.name().to_owned(),
            reason: format!("{what}: the sidecar says {expected}, the model has {found}"),
        };
        let describe = |specs: &[crate::ml::TensorSpec]| {
            specs
                .iter()
                .map(|s| format!("{} {} {}", s.name, s.elem, s.shape_text()))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let expected_in = format!(
            "{} {} {:?}",
            self.input.name, self.input.dtype, self.input.shape
        );
        match model.inputs() {
            [i] if i.name == self.input.name
                && i.elem == self.input_elem()
                && i.accepts(&self.input.shape) => {}
            other => return Err(mismatch("input", expected_in, describe(other))),
        }
        let expected_out = format!(
            "{} {} {:?}",
            self.output.name, self.output.dtype, self.output.shape
        );
        let ok = model.outputs().iter().any(|o| {
            o.name == self.output.name && o.elem == ElemType::F32 && o.accepts(&self.output.shape)
        });
        if !ok {
            return Err(mismatch("output", expected_out, describe(model.outputs())));
        }
        Ok(())
    }
}
