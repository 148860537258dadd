//! The body regressor: the shipped PointNet-style network (3D keypoints → θ, β) run through the
//! inference backend (ONNX Runtime).
//!
//! The network was trained on keypoints in room axes (the patient supine along the table, as the
//! lying-pose prior draws them) centred on the mid-hip point; see
//! `assets/models/body_regressor/body_regressor.json` for its training.

use std::path::{Path, PathBuf};

use glam::DVec3;

use super::N_BETAS;
use crate::ml::tensor::{TensorView, TensorViewData};
use crate::ml::{ElemType, InferenceBackend, InferenceModel, MlError};

/// The shipped network.
pub fn default_path() -> PathBuf {
    crate::doctor::assets_dir()
        .join("models")
        .join("body_regressor")
        .join("body_regressor.onnx")
}

/// The network's prediction.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    /// SMPL pose, 24 axis-angle rotations.
    pub theta: [f64; 72],
    /// Shape.
    pub betas: [f64; N_BETAS],
}

/// A loaded regressor.
pub struct BodyRegressor {
    model: Box<dyn InferenceModel>,
}

impl std::fmt::Debug for BodyRegressor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BodyRegressor")
            .field("model", &self.model.name())
            .finish()
    }
}

impl BodyRegressor {
    /// Loads a regressor and checks its inputs and outputs.
    pub fn load(backend: &dyn InferenceBackend, path: &Path) -> Result<Self, MlError> {
        let model = backend.load(path)?;
        let mismatch = |what: &str, expected: &str, found: String| MlError::Mismatch {
            model: model.name().to_owned(),
            what: what.to_owned(),
            expected: expected.to_owned(),
            found,
        };
        match model.inputs() {
            [k] if k.elem == ElemType::F32 && k.accepts(&[1, 15, 3]) => {}
            other => {
                return Err(mismatch(
                    "inputs",
                    "one float32 input [n, 15, 3] (the 15 keypoints)",
                    other
                        .iter()
                        .map(|s| format!("{} {} {}", s.name, s.elem, s.shape_text()))
                        .collect::<Vec<_>>()
                        .join(", "),
                ));
            }
        }
        let outs = model.outputs();
        let ok = outs.len() == 2
            && outs[0].accepts(&[1, 72])
            && outs[1].accepts(&[1, N_BETAS])
            && outs.iter().all(|o| o.elem == ElemType::F32);
        if !ok {
            return Err(mismatch(
                "outputs",
                "float32 theta [n, 72] and betas [n, 10]",
                outs.iter()
                    .map(|s| format!("{} {} {}", s.name, s.elem, s.shape_text()))
                    .collect::<Vec<_>>()
                    .join(", "),
            ));
        }
        Ok(Self { model })
    }

    /// Predicts (θ, β) from the 15 keypoints, centred on their mid-hip point.
    pub fn predict(&mut self, centred: &[DVec3; 15]) -> Result<Prediction, MlError> {
        let input: Vec<f32> = centred
            .iter()
            .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32])
            .collect();
        let shape = [1usize, 15, 3];
        let out = self.model.run(&[TensorView {
            shape: &shape,
            data: TensorViewData::F32(&input),
        }])?;
        let bad = |reason: String| MlError::Run {
            model: self.model.name().to_owned(),
            reason,
        };
        let (Some(t), Some(b)) = (
            out.first().and_then(|t| t.as_f32()),
            out.get(1).and_then(|t| t.as_f32()),
        ) else {
            return Err(bad("the outputs are not two float tensors".into()));
        };
        if t.len() != 72 || b.len() != N_BETAS {
            return Err(bad(format!(
                "output lengths {} and {}, expected 72 and {N_BETAS}",
                t.len(),
                b.len()
            )));
        }
        if t.iter().chain(b).any(|v| !v.is_finite()) {
            return Err(bad("the prediction is not finite".into()));
        }
        let mut theta = [0.0; 72];
        let mut betas = [0.0; N_BETAS];
        for (d, s) in theta.iter_mut().zip(t) {
            *d = f64::from(*s);
        }
        for (d, s) in betas.iter_mut().zip(b) {
            *d = f64::from(*s);
        }
        Ok(Prediction { theta, betas })
    }
}
