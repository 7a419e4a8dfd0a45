//! Structural diff of two graphs: nodes added, removed and changed, with weight summaries.
//!
//! Nodes are matched, in this order: graph inputs and outputs by their port names; nodes whose
//! source (ONNX) name is unique in both graphs by that name; the rest by op kind in canonical
//! order. Ids never decide a match, so renumbering alone produces no difference.

use std::collections::{BTreeMap, HashMap};
use std::fmt::{self, Write};

use serde::Serialize;

use crate::attr::AttrValue;
use crate::graph::Graph;
use crate::id::NodeId;
use crate::op::Op;
use crate::tensor::TensorDelta;
use crate::text::{Form, canonical_numbers};

/// A node as the diff names it: its canonical number on its side, op and source name.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NodeRef {
    /// The canonical number (`%n` in the printed graph).
    pub id: u32,
    /// The op name.
    pub op: String,
    /// The source name, if any.
    pub name: Option<String>,
}

impl fmt::Display for NodeRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "%{} {}", self.id, self.op)?;
        if let Some(n) = &self.name {
            write!(f, " @{n:?}")?;
        }
        Ok(())
    }
}

/// One difference inside a matched pair of nodes.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Change {
    /// The op kind changed (attributes are then not compared).
    Op {
        /// Op on side A.
        from: String,
        /// Op on side B.
        to: String,
    },
    /// A non-tensor attribute changed, was added (`from` is none) or removed (`to` is none).
    Attr {
        /// Attribute name.
        name: String,
        /// Value on side A, as printed.
        from: Option<String>,
        /// Value on side B, as printed.
        to: Option<String>,
    },
    /// A tensor attribute of unchanged type changed elements.
    Weights {
        /// Attribute name.
        name: String,
        /// Element count.
        n_elements: usize,
        /// How many elements changed, and by how much.
        #[serde(flatten)]
        delta: TensorDelta,
    },
    /// The operands read different nodes.
    Operands {
        /// Operands on side A (A's numbering).
        from: Vec<String>,
        /// Operands on side B (B's numbering).
        to: Vec<String>,
    },
    /// The result types changed.
    Types {
        /// Types on side A.
        from: Vec<String>,
        /// Types on side B.
        to: Vec<String>,
    },
}

/// A matched pair of nodes that differ.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NodeChange {
    /// The node in A.
    pub a: NodeRef,
    /// The node in B.
    pub b: NodeRef,
    /// What differs.
    pub changes: Vec<Change>,
}

/// The difference between two graphs.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct GraphDiff {
    /// Graph-level differences (name, phase, metadata).
    pub graph: Vec<String>,
    /// Nodes only in B.
    pub added: Vec<NodeRef>,
    /// Nodes only in A.
    pub removed: Vec<NodeRef>,
    /// Matched nodes that differ.
    pub changed: Vec<NodeChange>,
}

impl GraphDiff {
    /// Whether the graphs are the same.
    pub fn is_empty(&self) -> bool {
        self.graph.is_empty() && self.added.is_empty() && self.removed.is_empty() && self.changed.is_empty()
    }
}

/// Compares graph `a` with graph `b`.
pub fn diff(a: &Graph, b: &Graph) -> GraphDiff {
    let mut out = GraphDiff { graph: graph_level(a, b), ..GraphDiff::default() };
    let (num_a, num_b) = (canonical_numbers(a), canonical_numbers(b));
    let node_ref = |g: &Graph, nums: &HashMap<NodeId, u32>, n: NodeId| NodeRef {
        id: nums[&n],
        op: g[n].op.name().to_string(),
        name: g[n].name.clone(),
    };
    let matching = match_nodes(a, b);
    let matched_b: HashMap<NodeId, NodeId> = matching.iter().map(|(&x, &y)| (y, x)).collect();
    for n in a.canonical_order() {
        match matching.get(&n) {
            None => out.removed.push(node_ref(a, &num_a, n)),
            Some(&m) => {
                let changes = compare_nodes(a, b, n, m, &matching, &num_a, &num_b);
                if !changes.is_empty() {
                    out.changed.push(NodeChange { a: node_ref(a, &num_a, n), b: node_ref(b, &num_b, m), changes });
                }
            }
        }
    }
    for n in b.canonical_order() {
        if !matched_b.contains_key(&n) {
            out.added.push(node_ref(b, &num_b, n));
        }
    }
    out
}

fn graph_level(a: &Graph, b: &Graph) -> Vec<String> {
    let mut v = Vec::new();
    if a.name != b.name {
        v.push(format!("name: @{} -> @{}", a.name, b.name));
    }
    if a.phase != b.phase {
        v.push(format!("phase: {} -> {}", a.phase, b.phase));
    }
    let keys: std::collections::BTreeSet<&String> = a.metadata.keys().chain(b.metadata.keys()).collect();
    for k in keys {
        match (a.metadata.get(k), b.metadata.get(k)) {
            (Some(x), Some(y)) if x == y => {}
            (x, y) => v.push(format!("meta {k:?}: {} -> {}", show_opt(x), show_opt(y))),
        }
    }
    v
}

fn show_opt(v: Option<&String>) -> String {
    v.map_or("(none)".into(), |s| format!("{s:?}"))
}

/// A key that identifies a node across graphs before falling back to position.
fn identity_key(g: &Graph, n: NodeId) -> Option<String> {
    match &g[n].op {
        Op::Input { name } => Some(format!("input:{name}")),
        Op::Output { name } => Some(format!("output:{name}")),
        _ => g[n].name.as_ref().map(|s| format!("name:{s}")),
    }
}

fn match_nodes(a: &Graph, b: &Graph) -> HashMap<NodeId, NodeId> {
    let unique_keys = |g: &Graph| {
        let mut count: BTreeMap<String, Vec<NodeId>> = BTreeMap::new();
        for n in g.canonical_order() {
            if let Some(k) = identity_key(g, n) {
                count.entry(k).or_default().push(n);
            }
        }
        count.into_iter().filter(|(_, v)| v.len() == 1).map(|(k, v)| (k, v[0])).collect::<HashMap<_, _>>()
    };
    let (ka, kb) = (unique_keys(a), unique_keys(b));
    let mut matching: HashMap<NodeId, NodeId> = HashMap::new();
    for (k, &na) in &ka {
        if let Some(&nb) = kb.get(k) {
            matching.insert(na, nb);
        }
    }
    let taken_b: std::collections::HashSet<NodeId> = matching.values().copied().collect();
    let mut by_kind_b: HashMap<&str, Vec<NodeId>> = HashMap::new();
    for n in b.canonical_order() {
        if !taken_b.contains(&n) {
            by_kind_b.entry(b[n].op.name()).or_default().push(n);
        }
    }
    for list in by_kind_b.values_mut() {
        list.reverse();
    }
    for n in a.canonical_order() {
        if matching.contains_key(&n) {
            continue;
        }
        if let Some(m) = by_kind_b.get_mut(a[n].op.name()).and_then(Vec::pop) {
            matching.insert(n, m);
        }
    }
    matching
}

fn compare_nodes(
    a: &Graph,
    b: &Graph,
    na: NodeId,
    nb: NodeId,
    matching: &HashMap<NodeId, NodeId>,
    num_a: &HashMap<NodeId, u32>,
    num_b: &HashMap<NodeId, u32>,
) -> Vec<Change> {
    let (x, y) = (&a[na], &b[nb]);
    let mut changes = Vec::new();
    if x.op.name() != y.op.name() {
        changes.push(Change::Op { from: x.op.name().into(), to: y.op.name().into() });
    } else {
        compare_attrs(&x.op.attrs(), &y.op.attrs(), "", &mut changes);
    }
    let ops_a = a.operands(na);
    let ops_b = b.operands(nb);
    let same_operands = ops_a.len() == ops_b.len()
        && ops_a.iter().zip(&ops_b).all(|(p, q)| matching.get(&p.node) == Some(&q.node) && p.port == q.port);
    if !same_operands {
        let show = |ops: &[crate::Outlet], nums: &HashMap<NodeId, u32>| -> Vec<String> {
            ops.iter()
                .map(|o| {
                    let n = nums.get(&o.node).copied().unwrap_or(o.node.0);
                    if o.port == 0 { format!("%{n}") } else { format!("%{n}.{}", o.port) }
                })
                .collect()
        };
        changes.push(Change::Operands { from: show(&ops_a, num_a), to: show(&ops_b, num_b) });
    }
    if x.outputs != y.outputs {
        let show = |v: &[crate::TensorType]| v.iter().map(ToString::to_string).collect();
        changes.push(Change::Types { from: show(&x.outputs), to: show(&y.outputs) });
    }
    changes
}

fn compare_attrs(xa: &[crate::Attr], ya: &[crate::Attr], prefix: &str, changes: &mut Vec<Change>) {
    let find = |list: &[crate::Attr], k: &str| list.iter().find(|(n, _)| n == k).map(|(_, v)| v.clone());
    let mut keys: Vec<&String> = xa.iter().map(|(k, _)| k).collect();
    for (k, _) in ya {
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for k in keys {
        let name = format!("{prefix}{k}");
        match (find(xa, k), find(ya, k)) {
            (Some(AttrValue::Tensor(p)), Some(AttrValue::Tensor(q))) => match p.compare(&q) {
                Some(delta) if delta.n_changed == 0 => {}
                Some(delta) => changes.push(Change::Weights { name, n_elements: p.len(), delta }),
                None => changes.push(Change::Attr {
                    name,
                    from: Some(show_value(&AttrValue::Tensor(p))),
                    to: Some(show_value(&AttrValue::Tensor(q))),
                }),
            },
            (Some(AttrValue::Struct(pn, pf)), Some(AttrValue::Struct(qn, qf))) if pn == qn => {
                compare_attrs(&pf, &qf, &format!("{name}."), changes);
            }
            (p, q) if p == q => {}
            (p, q) => {
                changes.push(Change::Attr { name, from: p.as_ref().map(show_value), to: q.as_ref().map(show_value) })
            }
        }
    }
}

fn show_value(v: &AttrValue) -> String {
    let mut s = String::new();
    // Writing into a String cannot fail.
    let _ = crate::text::write_value(&mut s, v, Form::Summary);
    s
}

impl fmt::Display for GraphDiff {
    /// Human-readable: `-` removed, `+` added, `~` changed, with details indented.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut out = String::new();
        for g in &self.graph {
            writeln!(out, "~ graph {g}")?;
        }
        for n in &self.removed {
            writeln!(out, "- {n}")?;
        }
        for n in &self.added {
            writeln!(out, "+ {n}")?;
        }
        for c in &self.changed {
            if c.a.id == c.b.id {
                writeln!(out, "~ {}", c.a)?;
            } else {
                writeln!(out, "~ {} (now %{})", c.a, c.b.id)?;
            }
            for ch in &c.changes {
                writeln!(out, "    {}", describe_change(ch))?;
            }
        }
        if self.is_empty() {
            out.push_str("no differences\n");
        }
        f.write_str(&out)
    }
}

fn describe_change(ch: &Change) -> String {
    match ch {
        Change::Op { from, to } => format!("op: {from} -> {to}"),
        Change::Attr { name, from, to } => {
            format!("{name}: {} -> {}", from.as_deref().unwrap_or("(none)"), to.as_deref().unwrap_or("(none)"))
        }
        Change::Weights { name, n_elements, delta } => format!(
            "{name}: {} of {n_elements} elements changed, max |diff| = {}",
            delta.n_changed,
            crate::text::num::fmt_short(delta.max_abs_diff)
        ),
        Change::Operands { from, to } => {
            format!("operands: ({}) -> ({})", from.join(", "), to.join(", "))
        }
        Change::Types { from, to } => format!("type: {} -> {}", from.join(", "), to.join(", ")),
    }
}
