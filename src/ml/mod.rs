//! Machine learning behind a trait.
//!
//! The keypoint networks and the body regressor run through [`InferenceBackend`] and
//! [`InferenceModel`], so that everything else builds and tests without ONNX Runtime. The one
//! implementation for real models is ONNX Runtime through `ort` ([`ort_backend`]), loaded at run
//! time from a library the program finds or provisions itself ([`runtime`]).

pub mod onnx_build;
pub mod ort_backend;
pub mod runtime;
pub mod selftest;
pub mod tensor;

pub use tensor::{ElemType, Tensor, TensorData, TensorSpec};

use std::path::Path;

/// What can go wrong loading or running a model.
#[derive(Debug, thiserror::Error)]
pub enum MlError {
    /// The runtime library could not be found or loaded.
    #[error(transparent)]
    Runtime(#[from] runtime::RuntimeError),
    /// The model file could not be loaded.
    #[error("model {path}: {reason}")]
    Load {
        /// The model file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// The model's inputs or outputs do not fit what the caller expects.
    #[error("model {model}: {what}: expected {expected}, found {found}")]
    Mismatch {
        /// The model (file name or description).
        model: String,
        /// Which input or output.
        what: String,
        /// What the caller expects.
        expected: String,
        /// What the model has.
        found: String,
    },
    /// Inference failed.
    #[error("model {model}: inference failed: {reason}")]
    Run {
        /// The model.
        model: String,
        /// What went wrong.
        reason: String,
    },
}

/// A loaded model that maps named input tensors to output tensors.
pub trait InferenceModel: Send {
    /// A short name for messages (usually the file name).
    fn name(&self) -> &str;
    /// The model's declared inputs.
    fn inputs(&self) -> &[TensorSpec];
    /// The model's declared outputs.
    fn outputs(&self) -> &[TensorSpec];
    /// Runs the model. `inputs` are in the order of [`InferenceModel::inputs`].
    fn run(&mut self, inputs: &[tensor::TensorView<'_>]) -> Result<Vec<Tensor>, MlError>;
}

/// Something that can load models.
pub trait InferenceBackend: Send + Sync {
    /// A description for `doctor` and the status bar, e.g. "ONNX Runtime 1.31.1".
    fn describe(&self) -> String;
    /// Loads a model from a file.
    fn load(&self, path: &Path) -> Result<Box<dyn InferenceModel>, MlError>;
    /// Loads a model from bytes in memory; `name` is used in messages.
    fn load_bytes(&self, name: &str, bytes: &[u8]) -> Result<Box<dyn InferenceModel>, MlError>;
}
