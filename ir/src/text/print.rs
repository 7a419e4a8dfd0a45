//! The `.s2ir` printer: full form (round-trips exactly) and summary form (for people).

use std::collections::HashMap;
use std::fmt::{self, Write};

use crate::attr::AttrValue;
use crate::graph::Graph;
use crate::id::{NodeId, Outlet};
use crate::tensor::{Tensor, TensorData};
use crate::text::lex::{is_ident, quote};
use crate::text::num::{fmt_f32, fmt_f64, fmt_float_attr, fmt_short};
use crate::types::TensorType;

/// How much of the tensors to print.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Form {
    /// Every element: the output parses back to an equal graph.
    Full,
    /// Tensors of more than [`SUMMARY_MAX_ELEMENTS`] elements shown as shape, hash and
    /// min/max/mean; not parseable when anything was elided.
    Summary,
}

/// Tensors up to this many elements are printed in full even in the summary form.
pub const SUMMARY_MAX_ELEMENTS: usize = 8;

/// Prints `graph` in the given form, numbering nodes canonically (`%0..`), so the same graph
/// always prints the same text whatever its ids.
pub fn print(graph: &Graph, form: Form) -> String {
    let mut out = String::new();
    write_graph(&mut out, graph, form, &HashMap::new()).expect("writing to a String cannot fail");
    out
}

/// Prints `graph` in summary form with notes under some nodes (`// error: ...`), keyed by the
/// graph's own ids. Used to show verifier diagnostics inline.
pub fn print_annotated(graph: &Graph, notes: &HashMap<NodeId, Vec<String>>) -> String {
    let mut out = String::new();
    write_graph(&mut out, graph, Form::Summary, notes).expect("writing to a String cannot fail");
    out
}

/// The canonical number each node gets when printed.
pub fn canonical_numbers(graph: &Graph) -> HashMap<NodeId, u32> {
    graph.canonical_order().into_iter().enumerate().map(|(i, n)| (n, i as u32)).collect()
}

impl fmt::Display for Graph {
    /// The full form, which [`parse`](crate::parse) reads back to an equal graph.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut out = String::new();
        write_graph(&mut out, self, Form::Full, &HashMap::new())?;
        f.write_str(&out)
    }
}

fn write_graph(out: &mut String, g: &Graph, form: Form, notes: &HashMap<NodeId, Vec<String>>) -> fmt::Result {
    let numbers = canonical_numbers(g);
    let name = if is_ident(&g.name) { g.name.clone() } else { quote(&g.name) };
    writeln!(out, "graph @{name} phase={} {{", g.phase)?;
    for (k, v) in &g.metadata {
        writeln!(out, "  meta {} = {}", quote(k), quote(v))?;
    }
    for n in g.canonical_order() {
        write_node(out, g, n, form, &numbers)?;
        for note in notes.get(&n).into_iter().flatten() {
            writeln!(out, "  // {note}")?;
        }
    }
    out.push_str("}\n");
    Ok(())
}

fn write_node(out: &mut String, g: &Graph, n: NodeId, form: Form, numbers: &HashMap<NodeId, u32>) -> fmt::Result {
    let node = &g[n];
    write!(out, "  %{} = {}", numbers[&n], node.op.name())?;
    let operands = g.operands(n);
    if !operands.is_empty() {
        out.push('(');
        for (i, o) in operands.iter().enumerate() {
            if i > 0 {
                out.push_str(", ");
            }
            write_outlet(out, *o, numbers)?;
        }
        out.push(')');
    }
    let attrs = node.op.attrs();
    if !attrs.is_empty() {
        out.push_str(" {");
        for (i, (k, v)) in attrs.iter().enumerate() {
            if i > 0 {
                out.push_str(", ");
            }
            write!(out, "{k}=")?;
            write_value(out, v, form)?;
        }
        out.push('}');
    }
    out.push_str(" : ");
    write_types(out, &node.outputs)?;
    if let Some(name) = &node.name {
        write!(out, " @{}", quote(name))?;
    }
    out.push('\n');
    Ok(())
}

fn write_outlet(out: &mut String, o: Outlet, numbers: &HashMap<NodeId, u32>) -> fmt::Result {
    // A dangling operand has no canonical number; print its raw id so the problem is visible.
    let num = numbers.get(&o.node).copied().unwrap_or(o.node.0);
    if o.port == 0 { write!(out, "%{num}") } else { write!(out, "%{num}.{}", o.port) }
}

fn write_types(out: &mut String, types: &[TensorType]) -> fmt::Result {
    match types {
        [one] => write!(out, "{one}"),
        many => {
            out.push('(');
            for (i, t) in many.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                write!(out, "{t}")?;
            }
            out.push(')');
            Ok(())
        }
    }
}

/// Writes one attribute value.
pub(crate) fn write_value(out: &mut String, v: &AttrValue, form: Form) -> fmt::Result {
    match v {
        AttrValue::Int(i) => write!(out, "{i}"),
        AttrValue::Float(x) => out.write_str(&fmt_float_attr(*x)),
        AttrValue::Bool(b) => write!(out, "{b}"),
        AttrValue::Str(s) => out.write_str(&quote(s)),
        AttrValue::Ident(s) => out.write_str(s),
        AttrValue::List(items) => {
            out.push('[');
            for (i, item) in items.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                write_value(out, item, form)?;
            }
            out.push(']');
            Ok(())
        }
        AttrValue::Tensor(t) => write_tensor(out, t, form),
        AttrValue::Struct(name, fields) => {
            write!(out, "{name}{{")?;
            for (i, (k, v)) in fields.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                write!(out, "{k}=")?;
                write_value(out, v, form)?;
            }
            out.push('}');
            Ok(())
        }
    }
}

fn write_tensor(out: &mut String, t: &Tensor, form: Form) -> fmt::Result {
    write!(out, "tensor<{}>", t.tensor_type())?;
    if form == Form::Summary && t.len() > SUMMARY_MAX_ELEMENTS {
        write!(out, "{{#{:016x}", t.fingerprint())?;
        if let Some(s) = t.stats() {
            write!(out, " min={} max={} mean={}", fmt_short(s.min), fmt_short(s.max), fmt_short(s.mean))?;
            if s.non_finite > 0 {
                write!(out, " non_finite={}", s.non_finite)?;
            }
        }
        out.push('}');
        return Ok(());
    }
    out.push('[');
    macro_rules! elems {
        ($v:expr, $f:expr) => {
            for (i, x) in $v.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                out.push_str(&$f(*x));
            }
        };
    }
    match t.data() {
        TensorData::F32(v) => elems!(v, fmt_f32),
        TensorData::F64(v) => elems!(v, fmt_f64),
        TensorData::I8(v) => elems!(v, |x: i8| x.to_string()),
        TensorData::I16(v) => elems!(v, |x: i16| x.to_string()),
        TensorData::I32(v) => elems!(v, |x: i32| x.to_string()),
        TensorData::I64(v) => elems!(v, |x: i64| x.to_string()),
        TensorData::U8(v) => elems!(v, |x: u8| x.to_string()),
        TensorData::Bool(v) => elems!(v, |x: bool| x.to_string()),
    }
    out.push(']');
    Ok(())
}
