//! A numeric self-check of the inference backend: a tiny model built in memory
//! ([`super::onnx_build`]), run through the backend, compared with the same arithmetic done here.
//!
//! `autocbct doctor` runs it, so a broken or mismatched ONNX Runtime shows up as a failed check
//! with the numbers, not as wrong keypoints later.

use super::onnx_build::{Attr, DataType, ModelBuilder};
use super::tensor::{TensorView, TensorViewData};
use super::{InferenceBackend, MlError};

/// The outcome of the self-check.
#[derive(Clone, Debug)]
pub struct SelfTest {
    /// What the backend computed.
    pub got: Vec<f32>,
    /// What the reference arithmetic gives.
    pub expected: Vec<f32>,
    /// The largest absolute difference.
    pub max_abs_diff: f32,
}

impl SelfTest {
    /// True when the backend agrees with the reference to 1e-4.
    pub fn passed(&self) -> bool {
        self.got.len() == self.expected.len() && self.max_abs_diff < 1e-4
    }
}

const IN: usize = 8;
const OUT: usize = 4;

fn weights() -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let w: Vec<f32> = (0..IN * OUT)
        .map(|i| ((i * 7 % 11) as f32 - 5.0) / 4.0)
        .collect();
    let b: Vec<f32> = (0..OUT).map(|j| 0.5 - j as f32 * 0.375).collect();
    let x: Vec<f32> = (0..IN).map(|i| (i as f32 - 3.5) / 2.0).collect();
    (w, b, x)
}

/// The tiny model: `y = relu(x · W + b)` followed by a 1×1 `Conv` scaling by 2, with
/// `x: [1, 8]`, `W: [8, 4]`, `b: [4]`.
pub fn tiny_model() -> Vec<u8> {
    let (w, b, _) = weights();
    ModelBuilder::new()
        .input("x", DataType::Float, &[1, IN as i64])
        .output("y", DataType::Float, &[1, OUT as i64, 1, 1])
        .initializer("W", &[IN as i64, OUT as i64], &w)
        .initializer("b", &[OUT as i64], &b)
        .initializer("shape", &[4], &[1.0, OUT as f32, 1.0, 1.0])
        .initializer("k", &[OUT as i64, 1, 1, 1], &[2.0; OUT])
        .node("MatMul", &["x", "W"], &["xw"], vec![])
        .node("Add", &["xw", "b"], &["lin"], vec![])
        .node("Relu", &["lin"], &["r"], vec![])
        .node(
            "Cast",
            &["shape"],
            &["shape_i64"],
            vec![("to", Attr::Int(7))],
        )
        .node("Reshape", &["r", "shape_i64"], &["r4"], vec![])
        .node(
            "Conv",
            &["r4", "k"],
            &["y"],
            vec![
                ("group", Attr::Int(OUT as i64)),
                ("kernel_shape", Attr::Ints(vec![1, 1])),
            ],
        )
        .build()
}

/// What the tiny model must output, computed here.
pub fn tiny_model_expected() -> Vec<f32> {
    let (w, b, x) = weights();
    (0..OUT)
        .map(|j| {
            let lin: f32 = (0..IN).map(|i| x[i] * w[i * OUT + j]).sum::<f32>() + b[j];
            2.0 * lin.max(0.0)
        })
        .collect()
}

/// Builds the tiny model, runs it through `backend` and compares.
pub fn run(backend: &dyn InferenceBackend) -> Result<SelfTest, MlError> {
    let mut model = backend.load_bytes("self-test model", &tiny_model())?;
    let (_, _, x) = weights();
    let shape = [1, IN];
    let out = model.run(&[TensorView {
        shape: &shape,
        data: TensorViewData::F32(&x),
    }])?;
    let got = out
        .first()
        .and_then(|t| t.as_f32())
        .map(<[f32]>::to_vec)
        .unwrap_or_default();
    let expected = tiny_model_expected();
    let max_abs_diff = got.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(
        if got.len() == expected.len() {
            0.0
        } else {
            f32::INFINITY
        },
        f32::max,
    );
    Ok(SelfTest {
        got,
        expected,
        max_abs_diff,
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn expected_values_exercise_relu() {
        let e = super::tiny_model_expected();
        assert_eq!(e.len(), 4);
        assert!(e.contains(&0.0), "{e:?}");
        assert!(e.iter().any(|v| *v > 0.0), "{e:?}");
    }
}
