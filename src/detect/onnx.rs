//! A keypoint network described by a sidecar, run through the inference backend on an upright
//! crop: the shipped MoveNet, or a user's own model (colour or depth).

use std::path::Path;

use glam::DVec2;

use super::crop::{PatientRegion, UprightCrop};
use super::sidecar::{Branch, Sidecar};
use super::{DetectError, Detector, RawKeypoint};
use crate::geometry::camera::Camera;
use crate::ml::tensor::{TensorView, TensorViewData};
use crate::ml::{InferenceBackend, InferenceModel};
use crate::sensors::View;

/// The shipped colour model's sidecar.
pub fn default_rgb_sidecar() -> std::path::PathBuf {
    crate::doctor::assets_dir()
        .join("models")
        .join("movenet")
        .join("movenet_lightning.json")
}

/// The shipped depth model's sidecar.
pub fn default_depth_sidecar() -> std::path::PathBuf {
    crate::doctor::assets_dir()
        .join("models")
        .join("depth_keypoints")
        .join("depth_keypoints.json")
}

/// The shipped depth zoom model's sidecar (the depth branch's second stage).
pub fn default_depth_zoom_sidecar() -> std::path::PathBuf {
    crate::doctor::assets_dir()
        .join("models")
        .join("depth_zoom")
        .join("depth_zoom.json")
}

/// The shipped depth part network's sidecar (the second stage's forearm and head crops).
pub fn default_depth_parts_sidecar() -> std::path::PathBuf {
    crate::doctor::assets_dir()
        .join("models")
        .join("depth_parts")
        .join("depth_parts.json")
}

/// A sidecar-described network with its pre-allocated input tensor.
pub struct OnnxDetector {
    sidecar: Sidecar,
    model: Box<dyn InferenceModel>,
    input_i32: Vec<i32>,
    input_f32: Vec<f32>,
    name: String,
}

impl std::fmt::Debug for OnnxDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxDetector")
            .field("name", &self.name)
            .finish()
    }
}

impl OnnxDetector {
    /// Loads the model a sidecar names, checks its checksum (when the sidecar gives one) and its
    /// tensors against the sidecar.
    pub fn load(backend: &dyn InferenceBackend, sidecar_path: &Path) -> Result<Self, DetectError> {
        let (sidecar, model_path) = Sidecar::read(sidecar_path)?;
        if let Some(want) = &sidecar.sha256 {
            let found = crate::util::sha256_file(&model_path).map_err(|e| DetectError::Model {
                model: model_path.display().to_string(),
                reason: e.to_string(),
            })?;
            if !found.eq_ignore_ascii_case(want) {
                return Err(DetectError::Model {
                    model: model_path.display().to_string(),
                    reason: format!(
                        "SHA-256 {found} differs from {want} in the sidecar {}",
                        sidecar_path.display()
                    ),
                });
            }
        }
        let model = backend.load(&model_path)?;
        sidecar.check_model(model.as_ref())?;
        let n: usize = sidecar.input.shape.iter().product();
        let (input_i32, input_f32) = if sidecar.input_elem() == crate::ml::ElemType::I32 {
            (vec![0; n], Vec::new())
        } else {
            (Vec::new(), vec![0.0; n])
        };
        Ok(Self {
            name: format!("{} ({})", sidecar.name, model.name()),
            sidecar,
            model,
            input_i32,
            input_f32,
        })
    }

    /// The sidecar.
    pub fn sidecar(&self) -> &Sidecar {
        &self.sidecar
    }

    fn fill(&mut self, view: &View, camera: &Camera, region: &PatientRegion, crop: &UprightCrop) {
        let [lo, hi] = self.sidecar.input.range;
        match self.sidecar.branch {
            Branch::Rgb => {
                let rgb = &view.rgb;
                if self.input_i32.is_empty() {
                    let mut tmp = vec![0i32; self.input_f32.len()];
                    crop.sample_rgb(rgb.width, rgb.height, &rgb.data, &mut tmp);
                    for (d, s) in self.input_f32.iter_mut().zip(&tmp) {
                        *d = (lo + (hi - lo) * f64::from(*s) / 255.0) as f32;
                    }
                } else {
                    crop.sample_rgb(rgb.width, rgb.height, &rgb.data, &mut self.input_i32);
                    if (lo, hi) != (0.0, 255.0) {
                        for v in &mut self.input_i32 {
                            *v = (lo + (hi - lo) * f64::from(*v) / 255.0).round() as i32;
                        }
                    }
                }
            }
            Branch::Depth => {
                // The sidecar check makes depth inputs float32.
                let d = &view.depth;
                if self.sidecar.input.channels == "height_m" {
                    crop.sample_height(camera, region, d, [lo, hi], &mut self.input_f32);
                } else {
                    crop.sample_depth(
                        d.width,
                        d.height,
                        &d.depth_mm,
                        [lo, hi],
                        &mut self.input_f32,
                    );
                }
            }
        }
    }
}

impl Detector for OnnxDetector {
    fn name(&self) -> &str {
        &self.name
    }

    fn branch(&self) -> Branch {
        self.sidecar.branch
    }

    fn joints(&self) -> &[String] {
        &self.sidecar.joints
    }

    fn input_size(&self) -> u32 {
        self.sidecar.input.shape[1].min(self.sidecar.input.shape[2]) as u32
    }

    fn heatmap_side(&self) -> u32 {
        self.sidecar.heatmap_side()
    }

    fn detect(
        &mut self,
        view: &View,
        camera: &Camera,
        region: &PatientRegion,
        crop: &UprightCrop,
    ) -> Result<Vec<RawKeypoint>, DetectError> {
        self.fill(view, camera, region, crop);
        let shape = self.sidecar.input.shape.clone();
        let data = if self.input_i32.is_empty() {
            TensorViewData::F32(&self.input_f32)
        } else {
            TensorViewData::I32(&self.input_i32)
        };
        let outs = self.model.run(&[TensorView {
            shape: &shape,
            data,
        }])?;
        let idx = self
            .model
            .outputs()
            .iter()
            .position(|o| o.name == self.sidecar.output.name)
            .unwrap_or(0);
        let bad = |reason: String| DetectError::Model {
            model: self.name.clone(),
            reason,
        };
        let values = outs
            .get(idx)
            .and_then(|t| t.as_f32())
            .ok_or_else(|| bad("the keypoint output is not a float tensor".into()))?;
        let j = self.sidecar.joints.len();
        if values.len() != j * 3 {
            return Err(bad(format!(
                "the keypoint output has {} values, expected {}",
                values.len(),
                j * 3
            )));
        }
        let size = f64::from(crop.size);
        Ok(values
            .chunks_exact(3)
            .map(|r| {
                let (y, x, s) = (f64::from(r[0]), f64::from(r[1]), f64::from(r[2]));
                if !(x.is_finite() && y.is_finite() && s.is_finite()) {
                    return RawKeypoint {
                        uv_px: DVec2::NAN,
                        score: 0.0,
                    };
                }
                // Normalized input coordinates → crop pixels → image pixels.
                let q = DVec2::new(x * size, y * size);
                RawKeypoint {
                    uv_px: crop.to_image(q),
                    score: s.clamp(0.0, 1.0),
                }
            })
            .collect())
    }
}
