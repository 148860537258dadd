//! [`InferenceBackend`] on ONNX Runtime through `ort`.
//!
//! Sessions run with one intra-op thread by default: the program runs the three camera views in
//! parallel itself, and the machine it targets has two cores.

use std::path::Path;
use std::sync::Arc;

use ort::session::{Session, SessionInputValue};
use ort::value::{TensorElementType, TensorRef, ValueType};

use super::runtime::OrtRuntime;
use super::tensor::TensorViewData;
use super::{ElemType, InferenceBackend, InferenceModel, MlError, Tensor, TensorData, TensorSpec};

/// ONNX Runtime as an inference backend.
#[derive(Clone, Debug)]
pub struct OrtBackend {
    runtime: Arc<OrtRuntime>,
    intra_threads: usize,
}

impl OrtBackend {
    /// A backend on a loaded runtime, with `intra_threads` threads per session.
    pub fn new(runtime: Arc<OrtRuntime>, intra_threads: usize) -> Self {
        Self {
            runtime,
            intra_threads: intra_threads.max(1),
        }
    }

    fn builder(&self, name: &str) -> Result<ort::session::builder::SessionBuilder, MlError> {
        let load_err = |reason: String| MlError::Load {
            path: name.to_owned(),
            reason,
        };
        Session::builder(&self.runtime.env)
            .map_err(|e| load_err(e.to_string()))?
            .with_intra_threads(self.intra_threads)
            .map_err(|e| load_err(e.to_string()))
    }
}

impl InferenceBackend for OrtBackend {
    fn describe(&self) -> String {
        format!("ONNX Runtime {}", self.runtime.version)
    }

    fn load(&self, path: &Path) -> Result<Box<dyn InferenceModel>, MlError> {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| MlError::Load {
            path: name.clone(),
            reason: e.to_string(),
        })?;
        self.load_bytes(&name, &bytes)
    }

    fn load_bytes(&self, name: &str, bytes: &[u8]) -> Result<Box<dyn InferenceModel>, MlError> {
        let session = self
            .builder(name)?
            .commit_from_memory(bytes)
            .map_err(|e| MlError::Load {
                path: name.to_owned(),
                reason: e.to_string(),
            })?;
        let spec = |outlets: &[ort::value::Outlet]| -> Vec<TensorSpec> {
            outlets
                .iter()
                .map(|o| spec_of(o.name(), o.dtype()))
                .collect()
        };
        let inputs = spec(session.inputs());
        let outputs = spec(session.outputs());
        Ok(Box::new(OrtModel {
            name: name.to_owned(),
            session,
            inputs,
            outputs,
        }))
    }
}

fn spec_of(name: &str, ty: &ValueType) -> TensorSpec {
    let elem = match ty.tensor_type() {
        Some(TensorElementType::Float32) => ElemType::F32,
        Some(TensorElementType::Int32) => ElemType::I32,
        Some(TensorElementType::Int64) => ElemType::I64,
        Some(_) => ElemType::Other("another tensor type"),
        None => ElemType::Other("not a tensor"),
    };
    let shape = ty
        .tensor_shape()
        .map(|s| {
            s.iter()
                .map(|d| usize::try_from(*d).ok())
                .collect::<Vec<_>>()
        })
        .unwrap_or_default();
    TensorSpec {
        name: name.to_owned(),
        elem,
        shape,
    }
}

struct OrtModel {
    name: String,
    session: Session,
    inputs: Vec<TensorSpec>,
    outputs: Vec<TensorSpec>,
}

impl InferenceModel for OrtModel {
    fn name(&self) -> &str {
        &self.name
    }

    fn inputs(&self) -> &[TensorSpec] {
        &self.inputs
    }

    fn outputs(&self) -> &[TensorSpec] {
        &self.outputs
    }

    fn run(&mut self, inputs: &[super::tensor::TensorView<'_>]) -> Result<Vec<Tensor>, MlError> {
        let mismatch = |what: String, expected: String, found: String| MlError::Mismatch {
            model: self.name.clone(),
            what,
            expected,
            found,
        };
        if inputs.len() != self.inputs.len() {
            return Err(mismatch(
                "number of inputs".into(),
                self.inputs.len().to_string(),
                inputs.len().to_string(),
            ));
        }
        let run_err = |e: ort::Error| MlError::Run {
            model: self.name.clone(),
            reason: e.to_string(),
        };
        let mut values: Vec<(std::borrow::Cow<'_, str>, SessionInputValue<'_>)> = Vec::new();
        for (spec, view) in self.inputs.iter().zip(inputs) {
            if !spec.accepts(view.shape) || spec.elem != view.elem() {
                return Err(mismatch(
                    format!("input '{}'", spec.name),
                    format!("{} {}", spec.elem, spec.shape_text()),
                    format!("{} {:?}", view.elem(), view.shape),
                ));
            }
            let value: SessionInputValue<'_> = match view.data {
                TensorViewData::F32(d) => TensorRef::from_array_view((view.shape, d))
                    .map_err(run_err)?
                    .into(),
                TensorViewData::I32(d) => TensorRef::from_array_view((view.shape, d))
                    .map_err(run_err)?
                    .into(),
            };
            values.push((spec.name.clone().into(), value));
        }
        let model_name = self.name.clone();
        let outputs = self.session.run(values).map_err(|e| MlError::Run {
            model: model_name.clone(),
            reason: e.to_string(),
        })?;
        let mut result = Vec::with_capacity(outputs.len());
        for (_, value) in outputs.iter() {
            let to_shape = |s: &ort::value::Shape| s.iter().map(|d| (*d).max(0) as usize).collect();
            let tensor = if let Ok((shape, data)) = value.try_extract_tensor::<f32>() {
                Tensor {
                    shape: to_shape(shape),
                    data: TensorData::F32(data.to_vec()),
                }
            } else if let Ok((shape, data)) = value.try_extract_tensor::<i32>() {
                Tensor {
                    shape: to_shape(shape),
                    data: TensorData::I32(data.to_vec()),
                }
            } else if let Ok((shape, data)) = value.try_extract_tensor::<i64>() {
                Tensor {
                    shape: to_shape(shape),
                    data: TensorData::I64(data.to_vec()),
                }
            } else {
                return Err(MlError::Run {
                    model: model_name,
                    reason: "an output is not a float32, int32 or int64 tensor".into(),
                });
            };
            result.push(tensor);
        }
        Ok(result)
    }
}
