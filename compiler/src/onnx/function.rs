//! Inlining of model-local `FunctionProto`s, so the converter only ever sees primitive nodes.
//!
//! A call is replaced by the function's body: formal inputs and outputs are bound to the call's
//! values, every internal value gets a name unique to the call, attribute references
//! (`ref_attr_name`) take the call's attribute or the function's default, and node names are
//! prefixed with the calling node's name so diagnostics still point at the user's node.

use std::collections::HashMap;

use s2act_onnx::proto::{AttributeProto, FunctionProto, NodeProto};

use super::ImportError;

/// How deeply functions may call functions.
const MAX_DEPTH: usize = 32;

/// Expands every call of a model-local function in `nodes`, recursively.
pub(crate) fn inline_functions(
    nodes: &[NodeProto],
    functions: &[FunctionProto],
) -> Result<Vec<NodeProto>, ImportError> {
    let table: HashMap<(&str, &str), &FunctionProto> =
        functions.iter().map(|f| ((f.domain.as_str(), f.name.as_str()), f)).collect();
    if table.is_empty() {
        return Ok(nodes.to_vec());
    }
    let mut out = Vec::with_capacity(nodes.len());
    let mut counter = 0usize;
    for n in nodes {
        expand(n, &table, 0, &mut counter, &mut out)?;
    }
    Ok(out)
}

fn expand(
    call: &NodeProto,
    table: &HashMap<(&str, &str), &FunctionProto>,
    depth: usize,
    counter: &mut usize,
    out: &mut Vec<NodeProto>,
) -> Result<(), ImportError> {
    let Some(f) = table.get(&(call.domain.as_str(), call.op_type.as_str())) else {
        out.push(call.clone());
        return Ok(());
    };
    if depth >= MAX_DEPTH {
        return Err(ImportError::FunctionDepth { function: f.name.clone(), depth: MAX_DEPTH });
    }
    *counter += 1;
    let call_name =
        if call.name.is_empty() { call.output.first().cloned().unwrap_or_default() } else { call.name.clone() };
    let prefix = format!("{call_name}#{}", *counter);
    let mut rename: HashMap<&str, String> = HashMap::new();
    for (i, formal) in f.input.iter().enumerate() {
        rename.insert(formal, call.input.get(i).cloned().unwrap_or_default());
    }
    for (i, formal) in f.output.iter().enumerate() {
        if let Some(actual) = call.output.get(i) {
            rename.insert(formal, actual.clone());
        }
    }
    let attrs: HashMap<&str, &AttributeProto> = call.attribute.iter().map(|a| (a.name.as_str(), a)).collect();
    let defaults: HashMap<&str, &AttributeProto> = f.attribute_proto.iter().map(|a| (a.name.as_str(), a)).collect();
    for inner in &f.node {
        let mut n = inner.clone();
        let map = |v: &String| -> String {
            if v.is_empty() {
                return String::new();
            }
            rename.get(v.as_str()).cloned().unwrap_or_else(|| format!("{prefix}/{v}"))
        };
        n.input = inner.input.iter().map(map).collect();
        n.output = inner.output.iter().map(map).collect();
        let inner_name = if inner.name.is_empty() { inner.op_type.clone() } else { inner.name.clone() };
        n.name = format!("{call_name}/{inner_name}");
        n.attribute = inner
            .attribute
            .iter()
            .filter_map(|a| {
                if a.ref_attr_name.is_empty() {
                    return Some(a.clone());
                }
                // An attribute reference takes the caller's value, else the function's default;
                // with neither, the attribute is absent (ONNX semantics).
                let source = attrs.get(a.ref_attr_name.as_str()).or_else(|| defaults.get(a.ref_attr_name.as_str()))?;
                let mut resolved = (*source).clone();
                resolved.name = a.name.clone();
                Some(resolved)
            })
            .collect();
        expand(&n, table, depth + 1, counter, out)?;
    }
    Ok(())
}
