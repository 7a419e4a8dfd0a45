//! Reading an optimized graph as the layer chain the chip runs:
//! `input → [reshape/flatten] → (dense → activation)* → dense → output`.

use s2act_ir::{Dense, Graph, NodeId, Op, RateModel};

use super::QuantizeError;

/// One float layer: a dense transform and the rate activation after it (none for the
/// readout).
#[derive(Clone, Debug)]
pub struct FloatLayer {
    /// The layer's name: the dense node's source name, or its id.
    pub name: String,
    /// The dense node.
    pub dense_node: NodeId,
    /// The layer's weights and bias.
    pub dense: Dense,
    /// The activation node, if any.
    pub act_node: Option<NodeId>,
    /// The activation as a rate model.
    pub act: Option<RateModel>,
}

/// The chain of an optimized single-input, single-output MLP.
#[derive(Clone, Debug)]
pub struct Chain {
    /// The graph input.
    pub input: NodeId,
    /// The input name.
    pub input_name: String,
    /// Observation width (the product of the input's non-batch dimensions).
    pub obs_dim: usize,
    /// The layers, first to last; the last has no activation.
    pub layers: Vec<FloatLayer>,
    /// The graph output.
    pub output: NodeId,
    /// The output name.
    pub output_name: String,
}

fn node_err(g: &Graph, n: NodeId, reason: impl Into<String>) -> QuantizeError {
    QuantizeError::Layer { layer: g.describe(n), reason: reason.into() }
}

/// Reads `g` as a chain, or says which node breaks the pattern and why.
pub fn read_chain(g: &Graph) -> Result<Chain, QuantizeError> {
    let ([input], [output]) = (g.inputs.as_slice(), g.outputs.as_slice()) else {
        return Err(QuantizeError::Structure(format!(
            "s2act compiles networks with one input and one output; this graph has {} and {}",
            g.inputs.len(),
            g.outputs.len()
        )));
    };
    let Op::Input { name: input_name } = &g[*input].op else { unreachable!("graph inputs are input nodes") };
    let Op::Output { name: output_name } = &g[*output].op else { unreachable!("graph outputs are output nodes") };
    let ty = &g[*input].outputs[0];
    let obs_dim = ty.shape.iter().skip(1).map(|d| d.fixed()).product::<Option<usize>>().ok_or_else(|| {
        QuantizeError::Structure(format!("input `{input_name}` has type {ty}; s2act needs [batch, fixed sizes...]"))
    })?;
    let mut cur = *input;
    let mut layers: Vec<FloatLayer> = Vec::new();
    loop {
        let users = g.users(cur);
        let [next] = users.as_slice() else {
            return Err(node_err(
                g,
                cur,
                format!("its value is read by {} nodes; s2act compiles a chain of layers", users.len()),
            ));
        };
        let next = *next;
        match &g[next].op {
            Op::Output { .. } => break,
            Op::Reshape { .. } | Op::Flatten { .. } if layers.is_empty() => {
                // The observation is flattened on the host; the chip reads one vector.
                cur = next;
            }
            Op::Dense(d) => {
                if layers.last().is_some_and(|l| l.act.is_none()) {
                    return Err(node_err(
                        g,
                        next,
                        "two dense layers follow each other without an activation (run the optimization pipeline first)",
                    ));
                }
                let name = g[next].name.clone().unwrap_or_else(|| next.to_string());
                layers.push(FloatLayer { name, dense_node: next, dense: d.clone(), act_node: None, act: None });
                cur = next;
            }
            Op::Relu | Op::SoftRellif(_) => {
                let Some(last) = layers.last_mut().filter(|l| l.act.is_none()) else {
                    return Err(node_err(g, next, "an activation must follow a dense layer"));
                };
                last.act = Some(match &g[next].op {
                    Op::SoftRellif(s) => RateModel::SoftRellif(*s),
                    _ => RateModel::Relu,
                });
                last.act_node = Some(next);
                cur = next;
            }
            op => {
                return Err(node_err(
                    g,
                    next,
                    format!(
                        "`{}` has no spiking equivalent on Loihi; s2act maps dense layers with relu or soft_rellif activations",
                        op.name()
                    ),
                ));
            }
        }
    }
    match layers.last() {
        None => Err(QuantizeError::Structure("the network has no dense layer".into())),
        Some(l) if l.act.is_some() => Err(node_err(
            g,
            l.act_node.expect("has an activation"),
            "the network must end with a linear dense layer, which the chip reads with accumulators (voltage probes)",
        )),
        Some(_) => Ok(Chain {
            input: *input,
            input_name: input_name.clone(),
            obs_dim,
            layers,
            output: *output,
            output_name: output_name.clone(),
        }),
    }
}
