//! NIR files: the layout `nir.write` of NIR 1.0.8 produces and `nir.read` expects
//! (LOIHI.md §11.3), read into and written from a generic [`Graph`].
//!
//! ```text
//! /version                       text, e.g. "1.0.8"
//! /node/type                     text "NIRGraph"
//! /node/edges                    text (E, 2): [source, destination] node names
//! /node/nodes/<name>/type        text: "Affine", "LIF", "CubaLIF", "Input", "NIRGraph", ...
//! /node/nodes/<name>/<param>     numeric (float32/float64/int64), deflate-compressed
//! /node/nodes/<name>/metadata/   optional group of text and numeric datasets (and groups)
//! ```
//!
//! A node is kept as its type name and its parameters (numeric, and text), whatever the type, so files
//! with node types s2act cannot compile still load and their nodes can be listed by name;
//! nested `NIRGraph` nodes hold their own graph. Older files (NIR 0.1 and 0.2, as the
//! conformance corpus in `shared/reference/nir/` has) use the same layout.

use std::collections::BTreeMap;

use hdf5_pure::{File, FileBuilder, Group, GroupBuilder};

use crate::Error;
#[cfg(test)]
use crate::h5::Data;
use crate::h5::{self, Array, join};

/// The NIR format version written to files: the Python package whose reader we target.
pub const NIR_VERSION: &str = "1.0.8";

/// A node's or graph's metadata: text, numbers, or nested groups.
pub type Metadata = BTreeMap<String, Meta>;

/// One metadata entry.
#[derive(Clone, Debug, PartialEq)]
pub enum Meta {
    /// A string.
    Text(String),
    /// A numeric array (a scalar has shape `[]`).
    Array(Array),
    /// A nested group.
    Group(Metadata),
}

/// A NIR graph: named nodes and directed edges between them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Graph {
    /// Nodes by name (NIR's order is by name too: h5py lists a group's members sorted).
    pub nodes: BTreeMap<String, Node>,
    /// `(source, destination)` pairs, in file order.
    pub edges: Vec<(String, String)>,
    /// The graph's own metadata.
    pub metadata: Metadata,
}

/// A NIR node: its type and parameters, uninterpreted.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    /// The NIR type name (`Affine`, `CubaLIF`, `Conv2d`, `NIRGraph`, ...).
    pub kind: String,
    /// Numeric parameters by name (`weight`, `tau_mem`, `shape`, ...).
    pub params: BTreeMap<String, Array>,
    /// Text parameters by name (NIR stores a few, e.g. a convolution's `padding = "same"`).
    pub text: BTreeMap<String, String>,
    /// The node's metadata (empty when the file has none).
    pub metadata: Metadata,
    /// For a `NIRGraph` node: the nested graph.
    pub graph: Option<Graph>,
}

impl Node {
    /// A node of type `kind` with these parameters and no metadata.
    pub fn new(kind: &str, params: impl IntoIterator<Item = (&'static str, Array)>) -> Node {
        Node {
            kind: kind.into(),
            params: params.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
            text: BTreeMap::new(),
            metadata: Metadata::new(),
            graph: None,
        }
    }

    /// A parameter, if present.
    pub fn param(&self, name: &str) -> Option<&Array> {
        self.params.get(name)
    }
}

/// A NIR file: the version it declares and its top-level graph.
#[derive(Clone, Debug, PartialEq)]
pub struct NirFile {
    /// The `/version` string (`"1.0.8"`, `"0.2.0"`, ...).
    pub version: String,
    /// The graph under `/node`.
    pub graph: Graph,
}

/// Whether `bytes` start with the HDF5 signature (NIR and netx files are HDF5).
pub fn is_hdf5(bytes: &[u8]) -> bool {
    hdf5_pure::is_hdf5_bytes(bytes)
}

/// Reads a NIR file from its bytes.
pub fn read(bytes: Vec<u8>) -> Result<NirFile, Error> {
    let file = File::from_bytes(bytes).map_err(|e| Error::NotHdf5(e.to_string()))?;
    let root = file.root();
    let version = h5::read_text(&root, "version", "").unwrap_or_else(|_| "unknown".into());
    let node =
        root.group("node").map_err(|_| Error::format("/node", "missing: a NIR file has its graph under /node"))?;
    let top = read_node(&node, "/node")?;
    match top.graph {
        Some(graph) => Ok(NirFile { version, graph }),
        None => Err(Error::format("/node", format!("the top-level node is a `{}`, expected a `NIRGraph`", top.kind))),
    }
}

fn read_node(g: &Group, path: &str) -> Result<Node, Error> {
    let kind = h5::read_text(g, "type", path)?;
    let is_graph = kind == "NIRGraph";
    let mut params = BTreeMap::new();
    let mut text = BTreeMap::new();
    let mut edges = Vec::new();
    for name in g.datasets().map_err(|e| Error::format(path, e.to_string()))? {
        let p = join(path, &name);
        if name == "type" {
            continue;
        }
        let ds = g.dataset(&name).map_err(|e| Error::format(&p, e.to_string()))?;
        if is_graph && name == "edges" {
            edges = read_edges(&ds, &p)?;
        } else if h5::is_text(&ds) {
            let (_, strings) = h5::read_strings(&ds, &p)?;
            text.insert(name, strings.join("\n"));
        } else {
            params.insert(name, h5::read_array(&ds, &p)?);
        }
    }
    let mut metadata = Metadata::new();
    let mut nodes = BTreeMap::new();
    for name in g.groups().map_err(|e| Error::format(path, e.to_string()))? {
        let p = join(path, &name);
        let sub = g.group(&name).map_err(|e| Error::format(&p, e.to_string()))?;
        match name.as_str() {
            "metadata" => metadata = read_metadata(&sub, &p)?,
            "nodes" if is_graph => {
                for child in sub.groups().map_err(|e| Error::format(&p, e.to_string()))? {
                    let cp = join(&p, &child);
                    let cg = sub.group(&child).map_err(|e| Error::format(&cp, e.to_string()))?;
                    nodes.insert(child, read_node(&cg, &cp)?);
                }
            }
            _ => return Err(Error::format(&p, format!("unexpected group in a `{kind}` node"))),
        }
    }
    // A graph's metadata belongs to the graph; other nodes keep their own.
    if is_graph {
        let graph = Graph { nodes, edges, metadata };
        return Ok(Node { kind, params, text, metadata: Metadata::new(), graph: Some(graph) });
    }
    Ok(Node { kind, params, text, metadata, graph: None })
}

fn read_edges(ds: &hdf5_pure::Dataset, path: &str) -> Result<Vec<(String, String)>, Error> {
    let (shape, strings) = h5::read_strings(ds, path)?;
    if strings.is_empty() {
        return Ok(Vec::new());
    }
    if shape.len() != 2 || shape[1] != 2 {
        return Err(Error::format(path, format!("expected an (E, 2) array of node names, found shape {shape:?}")));
    }
    Ok(strings.chunks_exact(2).map(|p| (p[0].clone(), p[1].clone())).collect())
}

fn read_metadata(g: &Group, path: &str) -> Result<Metadata, Error> {
    let mut m = Metadata::new();
    for name in g.datasets().map_err(|e| Error::format(path, e.to_string()))? {
        let p = join(path, &name);
        let ds = g.dataset(&name).map_err(|e| Error::format(&p, e.to_string()))?;
        let value = if h5::is_text(&ds) {
            let (_, s) = h5::read_strings(&ds, &p)?;
            Meta::Text(s.join("\n"))
        } else {
            Meta::Array(h5::read_array(&ds, &p)?)
        };
        m.insert(name, value);
    }
    for name in g.groups().map_err(|e| Error::format(path, e.to_string()))? {
        let p = join(path, &name);
        let sub = g.group(&name).map_err(|e| Error::format(&p, e.to_string()))?;
        m.insert(name, Meta::Group(read_metadata(&sub, &p)?));
    }
    Ok(m)
}

/// Writes `graph` as a NIR file (version [`NIR_VERSION`]) and returns its bytes.
///
/// Node names must be valid HDF5 link names (not empty, no `/`, not `.`); edges must name
/// nodes of the graph.
pub fn write(graph: &Graph) -> Result<Vec<u8>, Error> {
    check(graph, "")?;
    let mut b = FileBuilder::new();
    b.create_dataset("version").with_vlen_strings(&[NIR_VERSION]).with_shape(&[]);
    let mut node = b.create_group("node");
    write_graph(&mut node, graph);
    b.add_group(node.finish());
    b.finish().map_err(|e| Error::Write(e.to_string()))
}

fn check(graph: &Graph, path: &str) -> Result<(), Error> {
    for (name, node) in &graph.nodes {
        if name.is_empty() || name == "." || name.contains('/') {
            return Err(Error::Write(format!("node name `{name}` in graph `{path}/` is not a valid HDF5 name")));
        }
        if let Some(g) = &node.graph {
            check(g, &format!("{path}/{name}"))?;
        }
    }
    if let Some((a, b)) = graph.edges.iter().find(|(a, b)| !graph.nodes.contains_key(a) || !graph.nodes.contains_key(b))
    {
        return Err(Error::Write(format!("edge {a} -> {b} in graph `{path}/` names a node the graph does not have")));
    }
    Ok(())
}

fn write_graph(g: &mut GroupBuilder, graph: &Graph) {
    h5::write_text(g, "type", "NIRGraph");
    let flat: Vec<&str> = graph.edges.iter().flat_map(|(a, b)| [a.as_str(), b.as_str()]).collect();
    h5::write_strings(g, "edges", &[graph.edges.len(), 2], &flat);
    let mut nodes = g.create_group("nodes");
    for (name, node) in &graph.nodes {
        let mut n = nodes.create_group(name);
        match &node.graph {
            Some(inner) => write_graph(&mut n, inner),
            None => {
                h5::write_text(&mut n, "type", &node.kind);
                for (k, a) in &node.params {
                    h5::write_array(&mut n, k, a);
                }
                for (k, t) in &node.text {
                    h5::write_text(&mut n, k, t);
                }
                write_metadata(&mut n, &node.metadata);
            }
        }
        nodes.add_group(n.finish());
    }
    g.add_group(nodes.finish());
    write_metadata(g, &graph.metadata);
}

/// Writes a `metadata` group, or nothing for empty metadata (as `nir.write` skips it).
fn write_metadata(g: &mut GroupBuilder, m: &Metadata) {
    if m.is_empty() {
        return;
    }
    let mut mg = g.create_group("metadata");
    write_metadata_entries(&mut mg, m);
    g.add_group(mg.finish());
}

fn write_metadata_entries(g: &mut GroupBuilder, m: &Metadata) {
    for (k, v) in m {
        match v {
            Meta::Text(s) => h5::write_text(g, k, s),
            Meta::Array(a) => h5::write_array(g, k, a),
            Meta::Group(inner) => {
                let mut sub = g.create_group(k);
                write_metadata_entries(&mut sub, inner);
                g.add_group(sub.finish());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lif_graph() -> Graph {
        let mut g = Graph::default();
        g.nodes.insert("input".into(), Node::new("Input", [("shape", Array::i64(vec![3]))]));
        g.nodes.insert(
            "fc".into(),
            Node::new(
                "Affine",
                [
                    ("weight", Array::f32_shaped(vec![2, 3], vec![1.0, -2.0, 0.5, 0.0, 3.0, 1.0])),
                    ("bias", Array::f32(vec![0.1, -0.1])),
                ],
            ),
        );
        let mut lif = Node::new(
            "LIF",
            [
                ("tau", Array::f64(vec![0.01; 2])),
                ("r", Array::f64(vec![1.0; 2])),
                ("v_leak", Array::f64(vec![0.0; 2])),
                ("v_threshold", Array::f64(vec![1.0; 2])),
            ],
        );
        lif.metadata.insert("note".into(), Meta::Text("refractory period 2 ms".into()));
        lif.metadata.insert("tau_ref".into(), Meta::Array(Array { shape: vec![], data: Data::F64(vec![0.002]) }));
        g.nodes.insert("lif".into(), lif);
        g.nodes.insert("output".into(), Node::new("Output", [("shape", Array::i64(vec![2]))]));
        g.edges = vec![("input".into(), "fc".into()), ("fc".into(), "lif".into()), ("lif".into(), "output".into())];
        g.metadata.insert("source".into(), Meta::Text("unit test".into()));
        g
    }

    #[test]
    fn a_written_graph_reads_back_equal() {
        let g = lif_graph();
        let bytes = write(&g).expect("writes");
        assert!(is_hdf5(&bytes));
        let back = read(bytes).expect("reads");
        assert_eq!(back.version, NIR_VERSION);
        assert_eq!(back.graph, g);
    }

    #[test]
    fn text_parameters_load_and_round_trip() {
        let mut g = lif_graph();
        let mut conv = Node::new("Conv2d", [("weight", Array::f32_shaped(vec![1, 1], vec![1.0]))]);
        conv.text.insert("padding".into(), "same".into());
        g.nodes.insert("conv".into(), conv);
        let back = read(write(&g).expect("writes")).expect("reads");
        assert_eq!(back.graph.nodes["conv"].text["padding"], "same");
        assert_eq!(back.graph, g);
    }

    #[test]
    fn nested_graphs_round_trip() {
        let mut outer = lif_graph();
        let inner = lif_graph();
        outer.nodes.insert(
            "sub".into(),
            Node {
                kind: "NIRGraph".into(),
                params: BTreeMap::new(),
                text: BTreeMap::new(),
                metadata: Metadata::new(),
                graph: Some(inner),
            },
        );
        outer.edges.push(("lif".into(), "sub".into()));
        let back = read(write(&outer).expect("writes")).expect("reads");
        assert_eq!(back.graph, outer);
    }

    #[test]
    fn bad_graphs_are_refused_before_anything_is_written() {
        let mut g = lif_graph();
        g.edges.push(("lif".into(), "nowhere".into()));
        let e = write(&g).expect_err("a dangling edge");
        assert!(e.to_string().contains("nowhere"), "{e}");
        let mut g = lif_graph();
        let n = g.nodes.remove("fc").expect("node");
        g.nodes.insert("a/b".into(), n);
        assert!(write(&g).expect_err("a slash").to_string().contains("a/b"));
    }

    #[test]
    fn non_hdf5_bytes_and_non_graphs_are_clear_errors() {
        let e = read(b"not hdf5 at all".to_vec()).expect_err("garbage");
        assert!(matches!(e, Error::NotHdf5(_)), "{e}");
        let mut b = FileBuilder::new();
        let mut node = b.create_group("node");
        h5::write_text(&mut node, "type", "LIF");
        b.add_group(node.finish());
        let e = read(b.finish().expect("bytes")).expect_err("a lone LIF");
        assert_eq!(e.to_string(), "/node: the top-level node is a `LIF`, expected a `NIRGraph`");
    }
}
