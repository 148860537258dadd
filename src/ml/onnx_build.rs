//! A small writer of ONNX model files (protobuf), enough to build test and self-check models
//! without Python: a graph of nodes with attributes, float initializers, typed inputs and outputs.
//!
//! `autocbct doctor` uses it to check that ONNX Runtime computes what it should, and tests use it
//! to make models with wrong shapes on purpose.

/// ONNX `TensorProto.DataType` codes used here.
#[derive(Clone, Copy, Debug)]
pub enum DataType {
    /// FLOAT = 1
    Float = 1,
    /// INT32 = 6
    Int32 = 6,
    /// INT64 = 7
    Int64 = 7,
}

/// A node attribute value.
#[derive(Clone, Debug)]
pub enum Attr {
    /// A single integer.
    Int(i64),
    /// A single float.
    Float(f32),
    /// A list of integers.
    Ints(Vec<i64>),
}

/// A graph node.
#[derive(Clone, Debug)]
pub struct Node {
    /// The operator (`Conv`, `MatMul`, ...).
    pub op: String,
    /// Input tensor names.
    pub inputs: Vec<String>,
    /// Output tensor names.
    pub outputs: Vec<String>,
    /// Attributes by name.
    pub attrs: Vec<(String, Attr)>,
}

/// A model under construction.
#[derive(Clone, Debug, Default)]
pub struct ModelBuilder {
    nodes: Vec<Node>,
    initializers: Vec<(String, Vec<i64>, Vec<f32>)>,
    inputs: Vec<(String, DataType, Vec<i64>)>,
    outputs: Vec<(String, DataType, Vec<i64>)>,
}

impl ModelBuilder {
    /// An empty model.
    pub fn new() -> Self {
        Self::default()
    }

    /// Declares a graph input; a negative dimension is dynamic.
    pub fn input(mut self, name: &str, ty: DataType, shape: &[i64]) -> Self {
        self.inputs.push((name.into(), ty, shape.to_vec()));
        self
    }

    /// Declares a graph output; a negative dimension is dynamic.
    pub fn output(mut self, name: &str, ty: DataType, shape: &[i64]) -> Self {
        self.outputs.push((name.into(), ty, shape.to_vec()));
        self
    }

    /// Adds a float constant.
    pub fn initializer(mut self, name: &str, shape: &[i64], values: &[f32]) -> Self {
        self.initializers
            .push((name.into(), shape.to_vec(), values.to_vec()));
        self
    }

    /// Adds a node.
    pub fn node(
        mut self,
        op: &str,
        inputs: &[&str],
        outputs: &[&str],
        attrs: Vec<(&str, Attr)>,
    ) -> Self {
        self.nodes.push(Node {
            op: op.into(),
            inputs: inputs.iter().map(|s| (*s).to_owned()).collect(),
            outputs: outputs.iter().map(|s| (*s).to_owned()).collect(),
            attrs: attrs.into_iter().map(|(k, v)| (k.to_owned(), v)).collect(),
        });
        self
    }

    /// Encodes the model (IR version 8, default opset 13).
    pub fn build(&self) -> Vec<u8> {
        let mut graph = Vec::new();
        for n in &self.nodes {
            let mut node = Vec::new();
            for i in &n.inputs {
                put_bytes(&mut node, 1, i.as_bytes());
            }
            for o in &n.outputs {
                put_bytes(&mut node, 2, o.as_bytes());
            }
            put_bytes(&mut node, 4, n.op.as_bytes());
            for (name, value) in &n.attrs {
                let mut a = Vec::new();
                put_bytes(&mut a, 1, name.as_bytes());
                match value {
                    Attr::Float(f) => {
                        put_tag(&mut a, 2, 5);
                        a.extend_from_slice(&f.to_le_bytes());
                        put_varint_field(&mut a, 20, 1);
                    }
                    Attr::Int(i) => {
                        put_varint_field(&mut a, 3, *i as u64);
                        put_varint_field(&mut a, 20, 2);
                    }
                    Attr::Ints(v) => {
                        for i in v {
                            put_varint_field(&mut a, 8, *i as u64);
                        }
                        put_varint_field(&mut a, 20, 7);
                    }
                }
                put_bytes(&mut node, 5, &a);
            }
            put_bytes(&mut graph, 1, &node);
        }
        put_bytes(&mut graph, 2, b"autocbct");
        for (name, shape, values) in &self.initializers {
            let mut t = Vec::new();
            for d in shape {
                put_varint_field(&mut t, 1, *d as u64);
            }
            put_varint_field(&mut t, 2, DataType::Float as u64);
            put_bytes(&mut t, 8, name.as_bytes());
            let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
            put_bytes(&mut t, 9, &raw);
            put_bytes(&mut graph, 5, &t);
        }
        for (field, list) in [(11, &self.inputs), (12, &self.outputs)] {
            for (name, ty, shape) in list {
                put_bytes(&mut graph, field, &value_info(name, *ty, shape));
            }
        }
        let mut model = Vec::new();
        put_varint_field(&mut model, 1, 8);
        put_bytes(&mut model, 2, b"autocbct");
        put_bytes(&mut model, 7, &graph);
        let mut opset = Vec::new();
        put_bytes(&mut opset, 1, b"");
        put_varint_field(&mut opset, 2, 13);
        put_bytes(&mut model, 8, &opset);
        model
    }
}

fn value_info(name: &str, ty: DataType, shape: &[i64]) -> Vec<u8> {
    let mut dims = Vec::new();
    for d in shape {
        let mut dim = Vec::new();
        if *d >= 0 {
            put_varint_field(&mut dim, 1, *d as u64);
        } else {
            put_bytes(&mut dim, 2, b"N");
        }
        put_bytes(&mut dims, 1, &dim);
    }
    let mut tensor_type = Vec::new();
    put_varint_field(&mut tensor_type, 1, ty as u64);
    put_bytes(&mut tensor_type, 2, &dims);
    let mut type_proto = Vec::new();
    put_bytes(&mut type_proto, 1, &tensor_type);
    let mut vi = Vec::new();
    put_bytes(&mut vi, 1, name.as_bytes());
    put_bytes(&mut vi, 2, &type_proto);
    vi
}

fn put_varint(buf: &mut Vec<u8>, mut v: u64) {
    loop {
        let byte = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            buf.push(byte);
            break;
        }
        buf.push(byte | 0x80);
    }
}

fn put_tag(buf: &mut Vec<u8>, field: u32, wire: u8) {
    put_varint(buf, (u64::from(field) << 3) | u64::from(wire));
}

fn put_varint_field(buf: &mut Vec<u8>, field: u32, v: u64) {
    put_tag(buf, field, 0);
    put_varint(buf, v);
}

fn put_bytes(buf: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    put_tag(buf, field, 2);
    put_varint(buf, bytes.len() as u64);
    buf.extend_from_slice(bytes);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_encode_like_protobuf() {
        let mut b = Vec::new();
        put_varint(&mut b, 300);
        assert_eq!(b, [0xac, 0x02]);
        let mut b = Vec::new();
        put_varint(&mut b, (-1_i64) as u64);
        assert_eq!(b.len(), 10);
    }
}
