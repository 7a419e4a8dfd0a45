//! JSON (serde) form of a graph: a flat list of nodes with their ids, operands, types and
//! attributes. It round-trips exactly, including node ids and every float bit.

use std::collections::BTreeMap;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::attr::AttrValue;
use crate::graph::{Graph, Node};
use crate::id::{NodeId, Outlet};
use crate::op::Op;
use crate::phase::Phase;
use crate::tensor::Tensor;
use crate::types::TensorType;

/// The version of the JSON graph layout.
pub const GRAPH_JSON_VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
struct GraphRepr {
    s2ir_json: u32,
    name: String,
    phase: Phase,
    #[serde(default)]
    metadata: BTreeMap<String, String>,
    inputs: Vec<NodeId>,
    outputs: Vec<NodeId>,
    nodes: Vec<NodeRepr>,
}

#[derive(Serialize, Deserialize)]
struct NodeRepr {
    id: NodeId,
    op: String,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    operands: Vec<Outlet>,
    outputs: Vec<TensorType>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    name: Option<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    attrs: Vec<(String, JsonAttr)>,
}

/// [`AttrValue`] with an explicit kind tag, so integers, floats, names and strings stay apart.
#[derive(Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum JsonAttr {
    Int(i64),
    Float(#[serde(with = "exact_f64")] f64),
    Bool(bool),
    Str(String),
    Ident(String),
    List(Vec<JsonAttr>),
    Tensor(Tensor),
    Struct(String, Vec<(String, JsonAttr)>),
}

impl From<&AttrValue> for JsonAttr {
    fn from(v: &AttrValue) -> JsonAttr {
        match v {
            AttrValue::Int(i) => JsonAttr::Int(*i),
            AttrValue::Float(x) => JsonAttr::Float(*x),
            AttrValue::Bool(b) => JsonAttr::Bool(*b),
            AttrValue::Str(s) => JsonAttr::Str(s.clone()),
            AttrValue::Ident(s) => JsonAttr::Ident(s.clone()),
            AttrValue::List(l) => JsonAttr::List(l.iter().map(JsonAttr::from).collect()),
            AttrValue::Tensor(t) => JsonAttr::Tensor(t.clone()),
            AttrValue::Struct(n, f) => {
                JsonAttr::Struct(n.clone(), f.iter().map(|(k, v)| (k.clone(), v.into())).collect())
            }
        }
    }
}

impl From<JsonAttr> for AttrValue {
    fn from(v: JsonAttr) -> AttrValue {
        match v {
            JsonAttr::Int(i) => AttrValue::Int(i),
            JsonAttr::Float(x) => AttrValue::Float(x),
            JsonAttr::Bool(b) => AttrValue::Bool(b),
            JsonAttr::Str(s) => AttrValue::Str(s),
            JsonAttr::Ident(s) => AttrValue::Ident(s),
            JsonAttr::List(l) => AttrValue::List(l.into_iter().map(AttrValue::from).collect()),
            JsonAttr::Tensor(t) => AttrValue::Tensor(t),
            JsonAttr::Struct(n, f) => AttrValue::Struct(n, f.into_iter().map(|(k, v)| (k, v.into())).collect()),
        }
    }
}

impl Serialize for Graph {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let nodes = self
            .node_ids()
            .into_iter()
            .map(|id| {
                let n = &self[id];
                NodeRepr {
                    id,
                    op: n.op.name().to_string(),
                    operands: self.operands(id),
                    outputs: n.outputs.clone(),
                    name: n.name.clone(),
                    attrs: n.op.attrs().iter().map(|(k, v)| (k.clone(), v.into())).collect(),
                }
            })
            .collect();
        GraphRepr {
            s2ir_json: GRAPH_JSON_VERSION,
            name: self.name.clone(),
            phase: self.phase,
            metadata: self.metadata.clone(),
            inputs: self.inputs.clone(),
            outputs: self.outputs.clone(),
            nodes,
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for Graph {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Graph, D::Error> {
        use serde::de::Error;
        let repr = GraphRepr::deserialize(d)?;
        if repr.s2ir_json != GRAPH_JSON_VERSION {
            return Err(D::Error::custom(format!(
                "graph JSON version {} is not supported (this build reads version {GRAPH_JSON_VERSION})",
                repr.s2ir_json
            )));
        }
        let mut nodes = repr.nodes;
        nodes.sort_by_key(|n| n.id);
        if let Some(w) = nodes.windows(2).find(|w| w[0].id == w[1].id) {
            return Err(D::Error::custom(format!("node {} is defined twice", w[0].id)));
        }
        // Ids are kept, but a gap larger than the graph itself is refused so that a bad file
        // cannot make deserialization allocate billions of placeholder nodes.
        let id_limit = nodes.len() * 2 + 1024;
        if let Some(n) = nodes.iter().find(|n| n.id.index() >= id_limit) {
            return Err(D::Error::custom(format!("node id {} is far beyond the node count {}", n.id, nodes.len())));
        }
        let mut graph = Graph::new(repr.name);
        graph.phase = repr.phase;
        graph.metadata = repr.metadata;
        let mut edges = Vec::new();
        for n in nodes {
            let attrs = n.attrs.into_iter().map(|(k, v)| (k, v.into())).collect();
            let op = Op::from_parts(&n.op, attrs).map_err(|e| D::Error::custom(format!("node {}: {e}", n.id)))?;
            edges.extend(n.operands.iter().enumerate().map(|(slot, o)| (*o, n.id, slot as u16)));
            graph.insert_at(n.id, Node { op, outputs: n.outputs, name: n.name });
        }
        for (from, to, slot) in edges {
            if !graph.contains(from.node) {
                return Err(D::Error::custom(format!("node {to} reads {from}, which is not defined")));
            }
            graph.connect(from, to, slot);
        }
        graph.inputs = repr.inputs;
        graph.outputs = repr.outputs;
        Ok(graph)
    }
}

/// An `f64` that survives NaN and infinities in JSON (as strings), like tensor elements.
mod exact_f64 {
    use serde::{Deserialize, Deserializer, Serializer};

    pub(super) fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() { s.serialize_f64(*x) } else { s.serialize_str(&crate::text::num::fmt_f64(*x)) }
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Num {
            F(f64),
            S(String),
        }
        match Num::deserialize(d)? {
            Num::F(x) => Ok(x),
            Num::S(s) => {
                crate::text::num::parse_f64(&s).ok_or_else(|| serde::de::Error::custom(format!("invalid float `{s}`")))
            }
        }
    }
}
