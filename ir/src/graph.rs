//! The dataflow graph: nodes, port-level edges, graph inputs and outputs, and the phase.
//!
//! Storage is a `petgraph::StableDiGraph`, kept private: its indices are wrapped in
//! [`NodeId`]s and edges carry the producer's port and the consumer's operand slot, so an
//! edge is `Outlet -> (NodeId, slot)`.

use std::collections::{BTreeMap, HashMap};
use std::ops::{Index, IndexMut};

use petgraph::Direction;
use petgraph::stable_graph::{EdgeIndex, NodeIndex, StableDiGraph};
use petgraph::visit::{EdgeRef, IntoEdgeReferences, NodeIndexable};

use crate::id::{NodeId, Outlet};
use crate::op::Op;
use crate::phase::Phase;
use crate::types::TensorType;

/// One node: an op, the types of its results, and the name it had in the source model.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    /// What the node computes.
    pub op: Op,
    /// The type of each result port.
    pub outputs: Vec<TensorType>,
    /// The original ONNX node name, kept across transformations so diagnostics and diffs can
    /// name the node the user knows.
    pub name: Option<String>,
}

impl Node {
    /// A node with one result.
    pub fn new(op: Op, output: TensorType) -> Node {
        Node { op, outputs: vec![output], name: None }
    }

    /// The same node with a source name.
    pub fn named(mut self, name: impl Into<String>) -> Node {
        self.name = Some(name.into());
        self
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Edge {
    port: u16,
    slot: u16,
}

/// A dataflow graph.
///
/// Invariants (checked by [`verify`](crate::verify), not by construction, so that broken graphs
/// can still be printed and diagnosed): every operand slot of a node is connected exactly once,
/// slots are numbered `0..arity`, every edge's source port exists, the graph is acyclic,
/// `inputs` lists exactly the `input` nodes and `outputs` exactly the `output` nodes.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    inner: StableDiGraph<Node, Edge, u32>,
    /// The graph's name (`@actor` in the text format).
    pub name: String,
    /// How far the graph has been lowered.
    pub phase: Phase,
    /// The `input` nodes, in the order of the model's inputs.
    pub inputs: Vec<NodeId>,
    /// The `output` nodes, in the order of the model's outputs.
    pub outputs: Vec<NodeId>,
    /// Free-form key/value metadata (ONNX producer, opset, source hash, ...).
    pub metadata: BTreeMap<String, String>,
}

fn ix(id: NodeId) -> NodeIndex<u32> {
    NodeIndex::new(id.index())
}

fn id(ix: NodeIndex<u32>) -> NodeId {
    NodeId(ix.index() as u32)
}

impl Graph {
    /// An empty graph in the `imported` phase.
    pub fn new(name: impl Into<String>) -> Graph {
        Graph { name: name.into(), ..Graph::default() }
    }

    /// Adds a node reading `operands` in slot order.
    ///
    /// # Panics
    /// If an operand names a node that does not exist: callers resolve references first.
    pub fn add(&mut self, node: Node, operands: &[Outlet]) -> NodeId {
        let new = self.inner.add_node(node);
        for (slot, o) in operands.iter().enumerate() {
            assert!(self.contains(o.node), "operand {o} of a new node does not exist");
            self.inner.add_edge(ix(o.node), new, Edge { port: o.port, slot: slot as u16 });
        }
        id(new)
    }

    /// Adds a graph input and returns its value.
    pub fn add_input(&mut self, name: impl Into<String>, ty: TensorType) -> Outlet {
        let node = self.add(Node::new(Op::Input { name: name.into() }, ty), &[]);
        self.inputs.push(node);
        node.into()
    }

    /// Adds a graph output reading `value`, with the value's type.
    pub fn add_output(&mut self, name: impl Into<String>, value: Outlet) -> NodeId {
        let ty = self.outlet_type(value).cloned().expect("output value exists");
        let node = self.add(Node::new(Op::Output { name: name.into() }, ty), &[value]);
        self.outputs.push(node);
        node
    }

    /// Adds a one-result node and returns its value (port 0).
    pub fn push(&mut self, op: Op, operands: &[Outlet], ty: TensorType) -> Outlet {
        self.add(Node::new(op, ty), operands).into()
    }

    /// Whether `node` exists.
    pub fn contains(&self, node: NodeId) -> bool {
        self.inner.contains_node(ix(node))
    }

    /// The node, if it exists.
    pub fn get(&self, node: NodeId) -> Option<&Node> {
        self.inner.node_weight(ix(node))
    }

    /// The node, mutably, if it exists.
    pub fn get_mut(&mut self, node: NodeId) -> Option<&mut Node> {
        self.inner.node_weight_mut(ix(node))
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.inner.node_count()
    }

    /// Whether the graph has no nodes.
    pub fn is_empty(&self) -> bool {
        self.inner.node_count() == 0
    }

    /// Every node id, in increasing order.
    pub fn node_ids(&self) -> Vec<NodeId> {
        let mut ids: Vec<NodeId> = self.inner.node_indices().map(id).collect();
        ids.sort_unstable();
        ids
    }

    /// The operands of `node`, in slot order.
    pub fn operands(&self, node: NodeId) -> Vec<Outlet> {
        self.operand_edges(node).into_iter().map(|(_, o, _)| o).collect()
    }

    /// The operands with their slot numbers, as stored (for the verifier, which must see
    /// duplicate or missing slots).
    pub fn operand_slots(&self, node: NodeId) -> Vec<(u16, Outlet)> {
        self.operand_edges(node).into_iter().map(|(slot, o, _)| (slot, o)).collect()
    }

    fn operand_edges(&self, node: NodeId) -> Vec<(u16, Outlet, EdgeIndex<u32>)> {
        let mut v: Vec<_> = self
            .inner
            .edges_directed(ix(node), Direction::Incoming)
            .map(|e| (e.weight().slot, Outlet::new(id(e.source()), e.weight().port), e.id()))
            .collect();
        v.sort_by_key(|(slot, o, _)| (*slot, *o));
        v
    }

    /// The operand in `slot`, if connected.
    pub fn operand(&self, node: NodeId, slot: usize) -> Option<Outlet> {
        self.operand_edges(node).into_iter().find(|(s, _, _)| usize::from(*s) == slot).map(|(_, o, _)| o)
    }

    /// Who reads `value`: `(consumer, slot)` pairs, sorted.
    pub fn consumers(&self, value: Outlet) -> Vec<(NodeId, u16)> {
        let mut v: Vec<_> = self
            .inner
            .edges_directed(ix(value.node), Direction::Outgoing)
            .filter(|e| e.weight().port == value.port)
            .map(|e| (id(e.target()), e.weight().slot))
            .collect();
        v.sort_unstable();
        v
    }

    /// Every node that reads any result of `node`, without duplicates, sorted.
    pub fn users(&self, node: NodeId) -> Vec<NodeId> {
        let mut v: Vec<_> = self.inner.neighbors_directed(ix(node), Direction::Outgoing).map(id).collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// The type of a value, if its node and port exist.
    pub fn outlet_type(&self, value: Outlet) -> Option<&TensorType> {
        self.get(value.node)?.outputs.get(usize::from(value.port))
    }

    /// Replaces the operands of `node` with `operands`, in slot order.
    pub fn set_operands(&mut self, node: NodeId, operands: &[Outlet]) {
        let old: Vec<_> = self.inner.edges_directed(ix(node), Direction::Incoming).map(|e| e.id()).collect();
        for e in old {
            self.inner.remove_edge(e);
        }
        for (slot, o) in operands.iter().enumerate() {
            assert!(self.contains(o.node), "operand {o} does not exist");
            self.inner.add_edge(ix(o.node), ix(node), Edge { port: o.port, slot: slot as u16 });
        }
    }

    /// Makes every reader of `old` read `new` instead.
    pub fn replace_uses(&mut self, old: Outlet, new: Outlet) {
        if old == new {
            return;
        }
        let edges: Vec<_> = self
            .inner
            .edges_directed(ix(old.node), Direction::Outgoing)
            .filter(|e| e.weight().port == old.port)
            .map(|e| (e.id(), e.target(), e.weight().slot))
            .collect();
        for (e, target, slot) in edges {
            self.inner.remove_edge(e);
            self.inner.add_edge(ix(new.node), target, Edge { port: new.port, slot });
        }
    }

    /// Removes a node and its edges, and drops it from `inputs`/`outputs`.
    pub fn remove(&mut self, node: NodeId) -> Option<Node> {
        self.inputs.retain(|&n| n != node);
        self.outputs.retain(|&n| n != node);
        self.inner.remove_node(ix(node))
    }

    /// The nodes in a topological order (operands before users), or a node on a cycle.
    pub fn topo_order(&self) -> Result<Vec<NodeId>, NodeId> {
        petgraph::algo::toposort(&self.inner, None)
            .map(|v| v.into_iter().map(id).collect())
            .map_err(|c| id(c.node_id()))
    }

    /// Every cycle of the graph, as the nodes of one strongly connected component (a node
    /// that reads itself counts), each sorted by id, the cycles ordered by their first node.
    pub fn cycles(&self) -> Vec<Vec<NodeId>> {
        let mut cycles: Vec<Vec<NodeId>> = petgraph::algo::tarjan_scc(&self.inner)
            .into_iter()
            .filter(|scc| scc.len() > 1 || self.inner.contains_edge(scc[0], scc[0]))
            .map(|scc| {
                let mut ids: Vec<NodeId> = scc.into_iter().map(id).collect();
                ids.sort();
                ids
            })
            .collect();
        cycles.sort();
        cycles
    }

    /// The canonical order used for printing and comparison; see [`canonical_order`].
    pub fn canonical_order(&self) -> Vec<NodeId> {
        canonical_order(self)
    }

    /// Every node from which some graph output can be reached (the live part of the graph).
    pub fn live_nodes(&self) -> Vec<NodeId> {
        let mut seen = vec![false; self.inner.node_bound()];
        let mut stack: Vec<NodeId> = self.outputs.iter().copied().filter(|&n| self.contains(n)).collect();
        while let Some(n) = stack.pop() {
            if std::mem::replace(&mut seen[n.index()], true) {
                continue;
            }
            stack.extend(self.inner.neighbors_directed(ix(n), Direction::Incoming).map(id));
        }
        self.node_ids().into_iter().filter(|n| seen[n.index()]).collect()
    }

    /// Renumbers the nodes `0..len` in canonical order, returning the map from old to new ids.
    pub fn compact(&mut self) -> HashMap<NodeId, NodeId> {
        let order = self.canonical_order();
        let map: HashMap<NodeId, NodeId> = order.iter().enumerate().map(|(i, &old)| (old, NodeId(i as u32))).collect();
        let mut inner = StableDiGraph::with_capacity(order.len(), self.inner.edge_count());
        for &old in &order {
            inner.add_node(self.inner[ix(old)].clone());
        }
        for e in self.inner.edge_references() {
            let (s, t) = (map[&id(e.source())], map[&id(e.target())]);
            inner.add_edge(ix(s), ix(t), *e.weight());
        }
        self.inner = inner;
        self.inputs = self.inputs.iter().map(|n| map[n]).collect();
        self.outputs = self.outputs.iter().map(|n| map[n]).collect();
        map
    }

    /// A name for `node` in messages: `%3` plus the source name when it has one.
    pub fn describe(&self, node: NodeId) -> String {
        match self.get(node) {
            Some(Node { name: Some(name), op, .. }) => format!("{node} ({} `{name}`)", op.name()),
            Some(n) => format!("{node} ({})", n.op.name()),
            None => format!("{node} (missing)"),
        }
    }

    pub(crate) fn raw_node_bound(&self) -> usize {
        self.inner.node_bound()
    }

    /// Adds a node at exactly index `at` (used by deserialization to keep ids), padding with
    /// placeholder nodes that are removed again.
    pub(crate) fn insert_at(&mut self, at: NodeId, node: Node) {
        let mut pads = Vec::new();
        while self.inner.node_bound() < at.index() {
            pads.push(self.inner.add_node(Node::new(Op::Identity, TensorType::f32([0usize; 0]))));
        }
        let got = self.inner.add_node(node);
        debug_assert_eq!(got.index(), at.index());
        for p in pads {
            self.inner.remove_node(p);
        }
    }

    /// Connects `operand` to `node`'s `slot` directly (used by parsers that resolve forward
    /// references after all nodes exist).
    pub(crate) fn connect(&mut self, operand: Outlet, node: NodeId, slot: u16) {
        self.inner.add_edge(ix(operand.node), ix(node), Edge { port: operand.port, slot });
    }
}

impl Index<NodeId> for Graph {
    type Output = Node;

    /// # Panics
    /// If the node does not exist.
    fn index(&self, node: NodeId) -> &Node {
        &self.inner[ix(node)]
    }
}

impl IndexMut<NodeId> for Graph {
    fn index_mut(&mut self, node: NodeId) -> &mut Node {
        &mut self.inner[ix(node)]
    }
}

/// The canonical node order: the graph inputs in order; then every node that an output needs,
/// in depth-first post-order from the outputs (operands visited in slot order); then dead
/// nodes in id order; then the output nodes in order.
///
/// The live part depends only on the structure, not on ids, so removing a node does not
/// renumber the rest of a snapshot; on a cycle the back edge is ignored, so broken graphs
/// still print. Dead nodes (only broken or half-transformed graphs have them) keep their
/// relative order, which printing preserves, so `parse(print(g)) == g` holds for them too.
pub fn canonical_order(g: &Graph) -> Vec<NodeId> {
    let bound = g.raw_node_bound();
    // 0 = new, 1 = on stack, 2 = done, 3 = a graph output, kept for the end.
    let mut state = vec![0u8; bound];
    let mut order = Vec::with_capacity(g.len());
    let is_output = |n: NodeId| matches!(g[n].op, Op::Output { .. });
    for &n in &g.inputs {
        if g.contains(n) && state[n.index()] == 0 {
            state[n.index()] = 2;
            order.push(n);
        }
    }
    // A broken graph may read an output node; the walk must not place it among the live
    // nodes, or the printed order of the outputs (which is their order in the graph) changes.
    for &out in &g.outputs {
        if g.contains(out) && state[out.index()] == 0 {
            state[out.index()] = 3;
        }
    }
    for &out in &g.outputs {
        if g.contains(out) {
            for o in g.operands(out) {
                if !is_output(o.node) {
                    post_order(g, o.node, &mut state, &mut order);
                }
            }
        }
    }
    // Dead nodes keep their relative id order rather than a walk's: printing numbers them
    // in that order, so a reparsed graph orders them the same way, even where they form a
    // cycle (a walk would enter the cycle at a different node once ids change).
    for n in g.node_ids() {
        if !is_output(n) && state[n.index()] == 0 {
            state[n.index()] = 2;
            order.push(n);
        }
    }
    for &out in &g.outputs {
        if g.contains(out) && state[out.index()] == 3 {
            state[out.index()] = 2;
            order.push(out);
        }
    }
    for n in g.node_ids() {
        if state[n.index()] == 0 {
            state[n.index()] = 2;
            order.push(n);
        }
    }
    order
}

fn post_order(g: &Graph, root: NodeId, state: &mut [u8], order: &mut Vec<NodeId>) {
    if state[root.index()] != 0 {
        return;
    }
    // Iterative DFS: deep chains must not overflow the stack.
    let mut stack: Vec<(NodeId, Vec<NodeId>)> = vec![(root, operand_nodes(g, root))];
    state[root.index()] = 1;
    while let Some(top) = stack.last_mut() {
        match top.1.pop() {
            Some(next) => {
                if state[next.index()] == 0 {
                    state[next.index()] = 1;
                    let ops = operand_nodes(g, next);
                    stack.push((next, ops));
                }
            }
            None => {
                let node = top.0;
                state[node.index()] = 2;
                order.push(node);
                stack.pop();
            }
        }
    }
}

/// Operand nodes in reverse slot order (so popping visits slot 0 first).
fn operand_nodes(g: &Graph, node: NodeId) -> Vec<NodeId> {
    let mut v: Vec<NodeId> = g.operands(node).into_iter().map(|o| o.node).collect();
    v.reverse();
    v
}

impl PartialEq for Graph {
    /// Structural equality: same name, phase, metadata, and the same nodes with the same edges
    /// when both graphs are put in canonical order. Ids themselves do not matter.
    fn eq(&self, other: &Graph) -> bool {
        if self.name != other.name
            || self.phase != other.phase
            || self.metadata != other.metadata
            || self.len() != other.len()
        {
            return false;
        }
        let (a, b) = (self.canonical_order(), other.canonical_order());
        let pos_a: HashMap<NodeId, usize> = a.iter().enumerate().map(|(i, &n)| (n, i)).collect();
        let pos_b: HashMap<NodeId, usize> = b.iter().enumerate().map(|(i, &n)| (n, i)).collect();
        let same_list = |x: &[NodeId], y: &[NodeId]| {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| pos_a.get(p) == pos_b.get(q))
        };
        if !same_list(&self.inputs, &other.inputs) || !same_list(&self.outputs, &other.outputs) {
            return false;
        }
        a.iter().zip(&b).all(|(&na, &nb)| {
            let ops_a: Vec<_> = self.operand_slots(na).into_iter().map(|(s, o)| (s, pos_a[&o.node], o.port)).collect();
            let ops_b: Vec<_> = other.operand_slots(nb).into_iter().map(|(s, o)| (s, pos_b[&o.node], o.port)).collect();
            same_node(&self[na], &other[nb]) && ops_a == ops_b
        })
    }
}

/// Node equality where a NaN attribute equals itself: the derived `==` says a NaN differs
/// from itself, so where it says no, the op is compared again through its attributes (from
/// which the parser rebuilds it) with floats compared by their bits.
fn same_node(a: &Node, b: &Node) -> bool {
    a == b
        || (a.name == b.name
            && a.outputs == b.outputs
            && a.op.name() == b.op.name()
            && crate::attr::attrs_same_bits(&a.op.attrs(), &b.op.attrs()))
}
