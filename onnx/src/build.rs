//! Writing ONNX models: a small builder over the generated protobuf types, used to make test
//! models in Rust and to export trained actors, so that no other crate touches onnx-protobuf.

use onnx_protobuf::attribute_proto::AttributeType;
use onnx_protobuf::tensor_proto::DataType;
use onnx_protobuf::tensor_shape_proto::{Dimension, dimension};
use onnx_protobuf::type_proto::{self, Tensor as TypeTensor};
use onnx_protobuf::{
    AttributeProto, FunctionProto, GraphProto, Message, ModelProto, NodeProto, OperatorSetIdProto,
    StringStringEntryProto, TensorProto, TensorShapeProto, TypeProto, ValueInfoProto,
};
use protobuf::{EnumOrUnknown, MessageField};
use s2act_ir::{DType, Dim};

/// A node attribute value for [`ModelBuilder::node`].
#[derive(Clone, Debug, PartialEq)]
pub enum NodeAttr {
    /// `INT`.
    Int(i64),
    /// `FLOAT`.
    Float(f32),
    /// `INTS`.
    Ints(Vec<i64>),
    /// `FLOATS`.
    Floats(Vec<f32>),
    /// `STRING`.
    Str(String),
    /// `TENSOR` with `f32` elements.
    TensorF32(Vec<usize>, Vec<f32>),
    /// `TENSOR` with `i64` elements.
    TensorI64(Vec<usize>, Vec<i64>),
    /// A reference to an attribute of the enclosing function (`ref_attr_name`).
    Ref(String, i32),
}

/// Builds an ONNX `ModelProto`.
pub struct ModelBuilder {
    model: ModelProto,
    graph: GraphProto,
    counter: usize,
}

fn data_type(dtype: DType) -> i32 {
    (match dtype {
        DType::F32 => DataType::FLOAT,
        DType::F64 => DataType::DOUBLE,
        DType::I8 => DataType::INT8,
        DType::I16 => DataType::INT16,
        DType::I32 => DataType::INT32,
        DType::I64 => DataType::INT64,
        DType::U8 => DataType::UINT8,
        DType::Bool => DataType::BOOL,
    }) as i32
}

fn value_info(name: &str, dtype: DType, dims: &[Dim]) -> ValueInfoProto {
    let mut shape = TensorShapeProto::new();
    shape.dim = dims
        .iter()
        .map(|d| {
            let mut dim = Dimension::new();
            dim.value = Some(match d {
                Dim::Fixed(n) => dimension::Value::DimValue(*n as i64),
                Dim::Sym(s) => dimension::Value::DimParam(s.clone()),
            });
            dim
        })
        .collect();
    let mut tt = TypeTensor::new();
    tt.elem_type = data_type(dtype);
    tt.shape = MessageField::some(shape);
    let mut ty = TypeProto::new();
    ty.value = Some(type_proto::Value::TensorType(tt));
    let mut v = ValueInfoProto::new();
    v.name = name.to_string();
    v.type_ = MessageField::some(ty);
    v
}

/// An `f32` tensor proto, stored as little-endian raw data like PyTorch writes it.
pub fn tensor_f32(name: &str, dims: &[usize], data: &[f32]) -> TensorProto {
    let mut t = TensorProto::new();
    t.name = name.to_string();
    t.dims = dims.iter().map(|&d| d as i64).collect();
    t.data_type = DataType::FLOAT as i32;
    t.raw_data = data.iter().flat_map(|x| x.to_le_bytes()).collect();
    t
}

/// An `i64` tensor proto in the typed `int64_data` field.
pub fn tensor_i64(name: &str, dims: &[usize], data: &[i64]) -> TensorProto {
    let mut t = TensorProto::new();
    t.name = name.to_string();
    t.dims = dims.iter().map(|&d| d as i64).collect();
    t.data_type = DataType::INT64 as i32;
    t.int64_data = data.to_vec();
    t
}

fn attribute(name: &str, value: &NodeAttr) -> AttributeProto {
    let mut a = AttributeProto::new();
    a.name = name.to_string();
    let kind = match value {
        NodeAttr::Int(i) => {
            a.i = *i;
            AttributeType::INT
        }
        NodeAttr::Float(f) => {
            a.f = *f;
            AttributeType::FLOAT
        }
        NodeAttr::Ints(v) => {
            a.ints = v.clone();
            AttributeType::INTS
        }
        NodeAttr::Floats(v) => {
            a.floats = v.clone();
            AttributeType::FLOATS
        }
        NodeAttr::Str(s) => {
            a.s = s.as_bytes().to_vec();
            AttributeType::STRING
        }
        NodeAttr::TensorF32(dims, data) => {
            a.t = MessageField::some(tensor_f32("", dims, data));
            AttributeType::TENSOR
        }
        NodeAttr::TensorI64(dims, data) => {
            a.t = MessageField::some(tensor_i64("", dims, data));
            AttributeType::TENSOR
        }
        NodeAttr::Ref(target, kind) => {
            a.ref_attr_name = target.clone();
            a.type_ = EnumOrUnknown::from_i32(*kind);
            return a;
        }
    };
    a.type_ = EnumOrUnknown::new(kind);
    a
}

/// A node proto.
pub fn node_proto(
    name: &str,
    op_type: &str,
    inputs: &[&str],
    outputs: &[&str],
    attrs: &[(&str, NodeAttr)],
) -> NodeProto {
    let mut n = NodeProto::new();
    n.name = name.to_string();
    n.op_type = op_type.to_string();
    n.input = inputs.iter().map(|s| s.to_string()).collect();
    n.output = outputs.iter().map(|s| s.to_string()).collect();
    n.attribute = attrs.iter().map(|(k, v)| attribute(k, v)).collect();
    n
}

impl ModelBuilder {
    /// A model with IR version 8 and the given default-domain opset.
    pub fn new(graph_name: &str, opset: i64) -> ModelBuilder {
        let mut model = ModelProto::new();
        model.ir_version = 8;
        let mut op = OperatorSetIdProto::new();
        op.version = opset;
        model.opset_import.push(op);
        let mut graph = GraphProto::new();
        graph.name = graph_name.to_string();
        ModelBuilder { model, graph, counter: 0 }
    }

    /// Sets the IR version.
    pub fn ir_version(&mut self, v: i64) -> &mut Self {
        self.model.ir_version = v;
        self
    }

    /// Sets the producer name and version.
    pub fn producer(&mut self, name: &str, version: &str) -> &mut Self {
        self.model.producer_name = name.to_string();
        self.model.producer_version = version.to_string();
        self
    }

    /// Adds a `metadata_props` entry.
    pub fn metadata(&mut self, key: &str, value: &str) -> &mut Self {
        let mut e = StringStringEntryProto::new();
        e.key = key.to_string();
        e.value = value.to_string();
        self.model.metadata_props.push(e);
        self
    }

    /// Declares an extra opset import (a custom domain for model-local functions).
    pub fn opset(&mut self, domain: &str, version: i64) -> &mut Self {
        let mut op = OperatorSetIdProto::new();
        op.domain = domain.to_string();
        op.version = version;
        self.model.opset_import.push(op);
        self
    }

    /// Adds a graph input.
    pub fn input(&mut self, name: &str, dtype: DType, dims: &[Dim]) -> &mut Self {
        self.graph.input.push(value_info(name, dtype, dims));
        self
    }

    /// Adds a graph output.
    pub fn output(&mut self, name: &str, dtype: DType, dims: &[Dim]) -> &mut Self {
        self.graph.output.push(value_info(name, dtype, dims));
        self
    }

    /// Adds an `f32` initializer.
    pub fn init_f32(&mut self, name: &str, dims: &[usize], data: &[f32]) -> &mut Self {
        self.graph.initializer.push(tensor_f32(name, dims, data));
        self
    }

    /// Adds an `i64` initializer.
    pub fn init_i64(&mut self, name: &str, dims: &[usize], data: &[i64]) -> &mut Self {
        self.graph.initializer.push(tensor_i64(name, dims, data));
        self
    }

    /// Adds a raw initializer proto (for malformed-input tests).
    pub fn init_raw(&mut self, t: TensorProto) -> &mut Self {
        self.graph.initializer.push(t);
        self
    }

    /// Adds a node with an automatic name `/<op_type>_<n>`.
    pub fn node(&mut self, op_type: &str, inputs: &[&str], outputs: &[&str], attrs: &[(&str, NodeAttr)]) -> &mut Self {
        self.counter += 1;
        let name = format!("/{op_type}_{}", self.counter);
        self.named_node(&name, op_type, inputs, outputs, attrs)
    }

    /// Adds a node with a given name.
    pub fn named_node(
        &mut self,
        name: &str,
        op_type: &str,
        inputs: &[&str],
        outputs: &[&str],
        attrs: &[(&str, NodeAttr)],
    ) -> &mut Self {
        self.graph.node.push(node_proto(name, op_type, inputs, outputs, attrs));
        self
    }

    /// Adds a node in a custom domain (a model-local function call or an unknown operator).
    pub fn domain_node(
        &mut self,
        domain: &str,
        op_type: &str,
        inputs: &[&str],
        outputs: &[&str],
        attrs: &[(&str, NodeAttr)],
    ) -> &mut Self {
        self.counter += 1;
        let mut n = node_proto(&format!("/{op_type}_{}", self.counter), op_type, inputs, outputs, attrs);
        n.domain = domain.to_string();
        self.graph.node.push(n);
        self
    }

    /// Adds a model-local function: `attributes` are the names of attributes without a
    /// default, `defaults` the attributes with one.
    #[allow(clippy::too_many_arguments)] // mirrors FunctionProto's fields one to one
    pub fn function(
        &mut self,
        domain: &str,
        name: &str,
        inputs: &[&str],
        outputs: &[&str],
        nodes: Vec<NodeProto>,
        attributes: &[&str],
        defaults: &[(&str, NodeAttr)],
    ) -> &mut Self {
        let mut f = FunctionProto::new();
        f.domain = domain.to_string();
        f.name = name.to_string();
        f.input = inputs.iter().map(|s| s.to_string()).collect();
        f.output = outputs.iter().map(|s| s.to_string()).collect();
        f.node = nodes;
        f.attribute = attributes.iter().map(|s| s.to_string()).collect();
        f.attribute_proto = defaults.iter().map(|(k, v)| attribute(k, v)).collect();
        let mut op = OperatorSetIdProto::new();
        op.version = self.model.opset_import[0].version;
        f.opset_import.push(op);
        self.model.functions.push(f);
        self
    }

    /// The model proto.
    pub fn model(&self) -> ModelProto {
        let mut m = self.model.clone();
        m.graph = MessageField::some(self.graph.clone());
        m
    }

    /// The serialized model.
    pub fn to_bytes(&self) -> Vec<u8> {
        self.model().write_to_bytes().expect("an in-memory model always serializes")
    }
}
