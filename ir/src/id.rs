//! Typed ids: nodes and their output ports.
//!
//! Ids display as the text format writes them (`%3`, `%3.1`), so messages and dumps agree.

use std::fmt;

use serde::{Deserialize, Serialize};

/// A node of a [`Graph`](crate::Graph).
///
/// Ids are stable while a graph is edited (removing a node does not renumber the others) but
/// not across [`Graph::compact`](crate::Graph::compact) or printing, which renumber canonically.
/// Nodes keep their original ONNX name, which is the stable way to refer to them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct NodeId(pub u32);

impl NodeId {
    /// The id as an index.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "%{}", self.0)
    }
}

/// One output port of a node: the source end of an edge.
///
/// Most nodes have one output (port 0); unsupported ONNX operators may have several.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Outlet {
    /// The producing node.
    pub node: NodeId,
    /// Which of its outputs.
    pub port: u16,
}

impl Outlet {
    /// Port `port` of `node`.
    pub fn new(node: NodeId, port: u16) -> Outlet {
        Outlet { node, port }
    }
}

impl From<NodeId> for Outlet {
    /// Port 0 of the node.
    fn from(node: NodeId) -> Outlet {
        Outlet { node, port: 0 }
    }
}

impl fmt::Display for Outlet {
    /// `%3` for port 0 and `%3.1` for other ports, as in the text format.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.port == 0 { write!(f, "{}", self.node) } else { write!(f, "{}.{}", self.node, self.port) }
    }
}
