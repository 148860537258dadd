//! Plain tensors that cross the [`super::InferenceModel`] boundary, and the specs that describe a
//! model's inputs and outputs.

/// The element types the program feeds and reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ElemType {
    /// 32-bit float.
    F32,
    /// 32-bit signed integer (MoveNet takes its image as int32).
    I32,
    /// 64-bit signed integer.
    I64,
    /// Any other type; the string names it.
    Other(&'static str),
}

impl std::fmt::Display for ElemType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::F32 => f.write_str("float32"),
            Self::I32 => f.write_str("int32"),
            Self::I64 => f.write_str("int64"),
            Self::Other(s) => f.write_str(s),
        }
    }
}

/// A declared model input or output: name, element type and shape (`None` = dynamic).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorSpec {
    /// The tensor's name in the graph.
    pub name: String,
    /// Its element type.
    pub elem: ElemType,
    /// Its shape; `None` marks a dynamic dimension.
    pub shape: Vec<Option<usize>>,
}

impl TensorSpec {
    /// The shape as text, `[1, 3, ?, ?]`.
    pub fn shape_text(&self) -> String {
        let dims: Vec<String> = self
            .shape
            .iter()
            .map(|d| d.map_or("?".to_owned(), |v| v.to_string()))
            .collect();
        format!("[{}]", dims.join(", "))
    }

    /// True when a concrete shape fits this spec (dynamic dimensions match anything).
    pub fn accepts(&self, shape: &[usize]) -> bool {
        self.shape.len() == shape.len()
            && self
                .shape
                .iter()
                .zip(shape)
                .all(|(d, s)| d.is_none_or(|d| d == *s))
    }
}

/// Owned tensor data.
#[derive(Clone, Debug, PartialEq)]
pub enum TensorData {
    /// float32 values.
    F32(Vec<f32>),
    /// int32 values.
    I32(Vec<i32>),
    /// int64 values.
    I64(Vec<i64>),
}

/// An owned tensor, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    /// The shape.
    pub shape: Vec<usize>,
    /// The values, `shape.iter().product()` of them.
    pub data: TensorData,
}

impl Tensor {
    /// The float values, if this is a float tensor.
    pub fn as_f32(&self) -> Option<&[f32]> {
        match &self.data {
            TensorData::F32(v) => Some(v),
            _ => None,
        }
    }
}

/// Borrowed tensor data, for feeding pre-allocated buffers without copies.
#[derive(Clone, Copy, Debug)]
pub enum TensorViewData<'a> {
    /// float32 values.
    F32(&'a [f32]),
    /// int32 values.
    I32(&'a [i32]),
}

/// A borrowed tensor.
#[derive(Clone, Copy, Debug)]
pub struct TensorView<'a> {
    /// The shape.
    pub shape: &'a [usize],
    /// The values.
    pub data: TensorViewData<'a>,
}

impl TensorView<'_> {
    /// The element type.
    pub fn elem(&self) -> ElemType {
        match self.data {
            TensorViewData::F32(_) => ElemType::F32,
            TensorViewData::I32(_) => ElemType::I32,
        }
    }

    /// The number of values held.
    pub fn len(&self) -> usize {
        match self.data {
            TensorViewData::F32(v) => v.len(),
            TensorViewData::I32(v) => v.len(),
        }
    }

    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
