//! A keypoint network described by a sidecar, run through the inference backend on an upright
//! crop: the shipped MoveNet, or a user's own model (colour or depth).

use std::path::Path;

use glam::DVec2;

use super::crop::UprightCrop;
use super::region::PatientRegion;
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

/// The most crops one call takes, for a network with a dynamic batch.
const MAX_BATCH: usize = 8;

/// A sidecar-described network with its pre-allocated input tensor (room for a batch of crops
/// when the network's batch dimension is dynamic, kept from call to call).
pub struct OnnxDetector {
    sidecar: Sidecar,
    model: Box<dyn InferenceModel>,
    input_i32: Vec<i32>,
    input_f32: Vec<f32>,
    /// The values of one crop's input.
    per_crop: usize,
    /// How many crops one call takes: 1 unless the model's batch dimension is dynamic.
    max_batch: usize,
    name: String,
}

impl std::fmt::Debug for OnnxDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxDetector")
            .field("name", &self.name)
            .finish()
    }
}

/// A model file read once and checked against its sidecar (its SHA-256, when the sidecar gives
/// one), from which any number of sessions are made: the views' sessions of one network then
/// cost one read and one checksum, and the bytes a session runs are the bytes that were checked.
pub struct VerifiedModel {
    sidecar: Sidecar,
    model_path: std::path::PathBuf,
    bytes: Vec<u8>,
}

impl std::fmt::Debug for VerifiedModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VerifiedModel")
            .field("model", &self.model_path)
            .field("bytes", &self.bytes.len())
            .finish()
    }
}

impl VerifiedModel {
    /// Reads the sidecar and the model it names, and checks the model's checksum.
    pub fn read(sidecar_path: &Path) -> Result<Self, DetectError> {
        let (sidecar, model_path) = Sidecar::read(sidecar_path)?;
        let bytes = std::fs::read(&model_path).map_err(|e| DetectError::Model {
            model: model_path.display().to_string(),
            reason: e.to_string(),
        })?;
        if let Some(want) = &sidecar.sha256 {
            let found = crate::util::sha256_bytes(&bytes);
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
        Ok(Self {
            sidecar,
            model_path,
            bytes,
        })
    }

    /// A session of the model, its tensors checked against the sidecar.
    pub fn session(&self, backend: &dyn InferenceBackend) -> Result<OnnxDetector, DetectError> {
        OnnxDetector::from_bytes(
            backend,
            self.sidecar.clone(),
            &self.model_path.display().to_string(),
            &self.bytes,
        )
    }
}

impl OnnxDetector {
    /// Loads the model a sidecar names, checks its checksum (when the sidecar gives one) and its
    /// tensors against the sidecar.
    pub fn load(backend: &dyn InferenceBackend, sidecar_path: &Path) -> Result<Self, DetectError> {
        VerifiedModel::read(sidecar_path)?.session(backend)
    }

    /// A session of a checked model's bytes (`name` for messages), its tensors checked against
    /// the sidecar.
    fn from_bytes(
        backend: &dyn InferenceBackend,
        sidecar: Sidecar,
        name: &str,
        bytes: &[u8],
    ) -> Result<Self, DetectError> {
        let model = backend.load_bytes(name, bytes)?;
        sidecar.check_model(model.as_ref())?;
        // The sidecar gives one crop's shape; a model whose first dimension is free takes many.
        let dynamic_batch = model
            .inputs()
            .first()
            .and_then(|i| i.shape.first())
            .is_some_and(Option::is_none);
        let per_crop: usize = sidecar.input.shape.iter().skip(1).product();
        let (input_i32, input_f32) = if sidecar.input_elem() == crate::ml::ElemType::I32 {
            (vec![0; per_crop], Vec::new())
        } else {
            (Vec::new(), vec![0.0; per_crop])
        };
        Ok(Self {
            name: format!("{} ({})", sidecar.name, model.name()),
            sidecar,
            model,
            input_i32,
            input_f32,
            per_crop,
            max_batch: if dynamic_batch { MAX_BATCH } else { 1 },
        })
    }

    /// The sidecar.
    pub fn sidecar(&self) -> &Sidecar {
        &self.sidecar
    }

    /// How many crops one call of the network takes.
    pub fn max_batch(&self) -> usize {
        self.max_batch
    }

    /// Samples `crop` of the view into the `slot`-th crop of the input tensor.
    fn fill(
        &mut self,
        view: &View,
        camera: &Camera,
        region: &PatientRegion,
        crop: &UprightCrop,
        slot: usize,
    ) {
        let [lo, hi] = self.sidecar.input.range;
        let range = slot * self.per_crop..(slot + 1) * self.per_crop;
        match self.sidecar.branch {
            Branch::Rgb => {
                let rgb = &view.rgb;
                if self.input_i32.is_empty() {
                    let mut tmp = vec![0i32; self.per_crop];
                    crop.sample_rgb(rgb.width, rgb.height, &rgb.data, &mut tmp);
                    for (d, s) in self.input_f32[range].iter_mut().zip(&tmp) {
                        *d = (lo + (hi - lo) * f64::from(*s) / 255.0) as f32;
                    }
                } else {
                    let input = &mut self.input_i32[range];
                    crop.sample_rgb(rgb.width, rgb.height, &rgb.data, input);
                    if (lo, hi) != (0.0, 255.0) {
                        for v in input {
                            *v = (lo + (hi - lo) * f64::from(*v) / 255.0).round() as i32;
                        }
                    }
                }
            }
            Branch::Depth => {
                // The sidecar check makes depth inputs float32.
                let d = &view.depth;
                let input = &mut self.input_f32[range];
                if self.sidecar.input.channels == "height_m" {
                    crop.sample_height(camera, region, d, [lo, hi], input);
                } else {
                    crop.sample_depth(d.width, d.height, &d.depth_mm, [lo, hi], input);
                }
            }
        }
    }

    /// One call of the network on up to [`Self::max_batch`] crops.
    fn run_batch(
        &mut self,
        view: &View,
        camera: &Camera,
        region: &PatientRegion,
        crops: &[UprightCrop],
    ) -> Result<Vec<Vec<RawKeypoint>>, DetectError> {
        let n = crops.len();
        let values_in = n * self.per_crop;
        if self.input_i32.is_empty() {
            if self.input_f32.len() < values_in {
                self.input_f32.resize(values_in, 0.0);
            }
        } else if self.input_i32.len() < values_in {
            self.input_i32.resize(values_in, 0);
        }
        for (slot, crop) in crops.iter().enumerate() {
            self.fill(view, camera, region, crop, slot);
        }
        let mut shape = self.sidecar.input.shape.clone();
        shape[0] = n;
        let data = if self.input_i32.is_empty() {
            TensorViewData::F32(&self.input_f32[..values_in])
        } else {
            TensorViewData::I32(&self.input_i32[..values_in])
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
        if values.len() != n * j * 3 {
            return Err(bad(format!(
                "the keypoint output has {} values for {n} crop(s), expected {}",
                values.len(),
                n * j * 3
            )));
        }
        Ok(values
            .chunks_exact(j * 3)
            .zip(crops)
            .map(|(one, crop)| decode(one, crop))
            .collect())
    }
}

/// One crop's output rows (y, x, score), normalized to the input, in image pixels.
fn decode(rows: &[f32], crop: &UprightCrop) -> Vec<RawKeypoint> {
    let size = f64::from(crop.size);
    rows.chunks_exact(3)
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
        .collect()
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
        let mut one = self.run_batch(view, camera, region, std::slice::from_ref(crop))?;
        Ok(one.pop().unwrap_or_default())
    }

    fn detect_many(
        &mut self,
        view: &View,
        camera: &Camera,
        region: &PatientRegion,
        crops: &[UprightCrop],
    ) -> Result<Vec<Vec<RawKeypoint>>, DetectError> {
        let mut out = Vec::with_capacity(crops.len());
        for chunk in crops.chunks(self.max_batch) {
            out.extend(self.run_batch(view, camera, region, chunk)?);
        }
        Ok(out)
    }
}
