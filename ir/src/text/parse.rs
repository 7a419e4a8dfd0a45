//! The `.s2ir` parser: recursive descent over the streaming lexer, with errors at
//! `line:column` that say what was expected.

use std::collections::HashMap;
use std::fmt;

use crate::attr::{Attr, AttrValue};
use crate::graph::{Graph, Node};
use crate::id::{NodeId, Outlet};
use crate::op::{OP_NAMES, Op};
use crate::phase::Phase;
use crate::tensor::{Tensor, TensorData, element_count};
use crate::text::lex::{Lexer, Pos, Tok};
use crate::text::num::{parse_f32, parse_f64};
use crate::types::{DType, Dim, TensorType};

/// A syntax error in a `.s2ir` file.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{}:{}: {message}", pos.line, pos.col)]
pub struct ParseError {
    /// Where the problem is.
    pub pos: Pos,
    /// What was expected and what was found.
    pub message: String,
}

/// Parses the text format (full form) into a graph.
///
/// Nodes are numbered in the order they appear; references may point forward (so a cycle can
/// be written down and then reported by the verifier), but every referenced node must be
/// defined. The graph is not verified here: call [`verify`](crate::verify).
pub fn parse(src: &str) -> Result<Graph, ParseError> {
    Parser { lex: Lexer::new(src) }.graph()
}

struct Parser<'a> {
    lex: Lexer<'a>,
}

struct PendingNode {
    text_id: u32,
    node: Node,
    operands: Vec<(Pos, u32, u16)>,
}

type PResult<T> = Result<T, ParseError>;

impl Parser<'_> {
    fn err<T>(&self, pos: Pos, message: impl Into<String>) -> PResult<T> {
        Err(ParseError { pos, message: message.into() })
    }

    fn next(&mut self) -> PResult<(Pos, Tok)> {
        let (pos, tok) = self.lex.next();
        tok.map(|t| (pos, t)).map_err(|message| ParseError { pos, message })
    }

    fn peek_is(&mut self, c: char) -> bool {
        matches!(self.lex.peek().1, Ok(Tok::Punct(p)) if *p == c)
    }

    fn expect(&mut self, c: char, context: &str) -> PResult<Pos> {
        let (pos, tok) = self.next()?;
        match tok {
            Tok::Punct(p) if p == c => Ok(pos),
            other => self.err(pos, format!("expected `{c}` {context}, found {other}")),
        }
    }

    fn ident(&mut self, context: &str) -> PResult<(Pos, String)> {
        match self.next()? {
            (pos, Tok::Ident(s)) => Ok((pos, s)),
            (pos, other) => self.err(pos, format!("expected {context}, found {other}")),
        }
    }

    fn keyword(&mut self, word: &str, context: &str) -> PResult<()> {
        let (pos, got) = self.ident(&format!("`{word}` {context}"))?;
        if got == word { Ok(()) } else { self.err(pos, format!("expected `{word}` {context}, found `{got}`")) }
    }

    fn graph(&mut self) -> PResult<Graph> {
        self.keyword("graph", "at the start of the file")?;
        self.expect('@', "before the graph name")?;
        let name = match self.next()? {
            (_, Tok::Ident(s) | Tok::Str(s)) => s,
            (pos, other) => {
                return self.err(pos, format!("expected the graph name, found {other}"));
            }
        };
        let mut graph = Graph::new(name);
        if matches!(self.lex.peek().1, Ok(Tok::Ident(w)) if w == "phase") {
            self.next()?;
            self.expect('=', "after `phase`")?;
            let (pos, p) = self.ident("a phase name")?;
            graph.phase = match Phase::from_name(&p) {
                Some(phase) => phase,
                None => {
                    return self.err(
                        pos,
                        format!("unknown phase `{p}` (expected imported, optimized, quantized, partitioned or placed)"),
                    );
                }
            };
        }
        self.expect('{', "to open the graph body")?;
        let mut pending = Vec::new();
        let mut defined: HashMap<u32, Pos> = HashMap::new();
        loop {
            let (pos, tok) = self.next()?;
            match tok {
                Tok::Punct('}') => break,
                Tok::Ident(w) if w == "meta" => {
                    let key = self.string("a metadata key")?;
                    self.expect('=', "after the metadata key")?;
                    let value = self.string("a metadata value")?;
                    graph.metadata.insert(key, value);
                }
                Tok::Value(id, None) => {
                    if let Some(first) = defined.insert(id, pos) {
                        return self.err(pos, format!("`%{id}` is already defined at {}:{}", first.line, first.col));
                    }
                    pending.push(self.node_body(id)?);
                }
                Tok::Eof => {
                    return self.err(pos, "unexpected end of input: the graph body is not closed with `}`");
                }
                other => {
                    return self.err(pos, format!("expected a node (`%N = ...`), `meta` or `}}`, found {other}"));
                }
            }
        }
        match self.next()? {
            (_, Tok::Eof) => {}
            (pos, other) => {
                return self.err(pos, format!("expected end of input after the graph, found {other}"));
            }
        }
        self.build(graph, pending)
    }

    fn string(&mut self, what: &str) -> PResult<String> {
        match self.next()? {
            (_, Tok::Str(s)) => Ok(s),
            (pos, other) => self.err(pos, format!("expected {what} (a quoted string), found {other}")),
        }
    }

    fn node_body(&mut self, text_id: u32) -> PResult<PendingNode> {
        self.expect('=', &format!("after `%{text_id}`"))?;
        let (op_pos, op_name) = self.ident("an op name")?;
        let mut operands = Vec::new();
        if self.peek_is('(') {
            self.next()?;
            if !self.peek_is(')') {
                loop {
                    match self.next()? {
                        (pos, Tok::Value(n, port)) => operands.push((pos, n, port.unwrap_or(0))),
                        (pos, other) => {
                            return self.err(pos, format!("expected an operand (`%N` or `%N.P`), found {other}"));
                        }
                    }
                    if self.peek_is(',') {
                        self.next()?;
                    } else {
                        break;
                    }
                }
            }
            self.expect(')', "to close the operand list")?;
        }
        let attrs = if self.peek_is('{') { self.attr_block()? } else { Vec::new() };
        if !OP_NAMES.contains(&op_name.as_str()) {
            return self.err(op_pos, format!("unknown op `{op_name}` (known ops: {})", OP_NAMES.join(", ")));
        }
        let op = Op::from_parts(&op_name, attrs).map_err(|message| ParseError { pos: op_pos, message })?;
        self.expect(':', "before the result types")?;
        let outputs = self.types()?;
        let mut node = Node { op, outputs, name: None };
        if self.peek_is('@') {
            self.next()?;
            node.name = Some(self.string("the node's source name")?);
        }
        Ok(PendingNode { text_id, node, operands })
    }

    fn attr_block(&mut self) -> PResult<Vec<Attr>> {
        self.expect('{', "to open the attributes")?;
        let mut attrs: Vec<Attr> = Vec::new();
        if self.peek_is('}') {
            self.next()?;
            return Ok(attrs);
        }
        loop {
            let (pos, key) = self.ident("an attribute name")?;
            if attrs.iter().any(|(k, _)| *k == key) {
                return self.err(pos, format!("attribute `{key}` is given twice"));
            }
            self.expect('=', &format!("after attribute `{key}`"))?;
            let value = self.value()?;
            attrs.push((key, value));
            match self.next()? {
                (_, Tok::Punct(',')) => {}
                (_, Tok::Punct('}')) => return Ok(attrs),
                (pos, other) => {
                    return self.err(pos, format!("expected `,` or `}}` after an attribute, found {other}"));
                }
            }
        }
    }

    fn value(&mut self) -> PResult<AttrValue> {
        let (pos, tok) = self.next()?;
        match tok {
            Tok::Number(s) => match number_value(&s) {
                Some(v) => Ok(v),
                None => self.err(pos, format!("`{s}` is not a valid number")),
            },
            Tok::Str(s) => Ok(AttrValue::Str(s)),
            Tok::Ident(w) if w == "true" => Ok(AttrValue::Bool(true)),
            Tok::Ident(w) if w == "false" => Ok(AttrValue::Bool(false)),
            Tok::Ident(w) if w == "inf" || w == "nan" => {
                Ok(AttrValue::Float(parse_f64(&w).expect("inf and nan parse")))
            }
            Tok::Ident(w) if w == "tensor" => self.tensor(pos).map(AttrValue::Tensor),
            Tok::Ident(w) if self.peek_is('{') => Ok(AttrValue::Struct(w, self.attr_block()?)),
            Tok::Ident(w) => Ok(AttrValue::Ident(w)),
            Tok::Punct('[') => {
                let mut items = Vec::new();
                if self.peek_is(']') {
                    self.next()?;
                    return Ok(AttrValue::List(items));
                }
                loop {
                    items.push(self.value()?);
                    match self.next()? {
                        (_, Tok::Punct(',')) => {}
                        (_, Tok::Punct(']')) => return Ok(AttrValue::List(items)),
                        (pos, other) => {
                            return self.err(pos, format!("expected `,` or `]` in a list, found {other}"));
                        }
                    }
                }
            }
            other => self.err(pos, format!("expected an attribute value, found {other}")),
        }
    }

    fn tensor(&mut self, start: Pos) -> PResult<Tensor> {
        self.expect('<', "after `tensor`")?;
        let (type_pos, ty) = self.tensor_type()?;
        self.expect('>', "after the tensor type")?;
        let Some(shape) = ty.fixed_shape() else {
            return self.err(type_pos, format!("a tensor literal needs a fixed shape, found {ty}"));
        };
        let count = element_count(&shape).unwrap_or(usize::MAX);
        if self.peek_is('{') {
            return self.err(start, "this tensor is elided (summary form) and cannot be parsed: print the graph in full form (`s2act ir show --full`)");
        }
        self.expect('[', "to open the tensor elements")?;
        let mut texts: Vec<(Pos, String)> = Vec::with_capacity(count.min(1 << 20));
        if !self.peek_is(']') {
            loop {
                match self.next()? {
                    (pos, Tok::Number(s)) => texts.push((pos, s)),
                    (pos, Tok::Ident(w)) if matches!(w.as_str(), "true" | "false" | "inf" | "nan") => {
                        texts.push((pos, w))
                    }
                    (pos, other) => {
                        return self.err(pos, format!("expected a tensor element, found {other}"));
                    }
                }
                match self.next()? {
                    (_, Tok::Punct(',')) => {}
                    (_, Tok::Punct(']')) => break,
                    (pos, other) => {
                        return self.err(pos, format!("expected `,` or `]` in tensor elements, found {other}"));
                    }
                }
            }
        } else {
            self.next()?;
        }
        if texts.len() != count {
            return self.err(start, format!("tensor of type {ty} needs {count} elements, found {}", texts.len()));
        }
        let data = self.elements(ty.dtype, &texts)?;
        Tensor::new(shape, data).map_err(|message| ParseError { pos: start, message })
    }

    fn elements(&self, dtype: DType, texts: &[(Pos, String)]) -> PResult<TensorData> {
        fn each<T>(texts: &[(Pos, String)], dtype: DType, f: impl Fn(&str) -> Option<T>) -> PResult<Vec<T>> {
            texts
                .iter()
                .map(|(pos, s)| {
                    f(s).ok_or_else(|| ParseError {
                        pos: *pos,
                        message: format!("`{s}` is not a valid {dtype} element"),
                    })
                })
                .collect()
        }
        Ok(match dtype {
            DType::F32 => TensorData::F32(each(texts, dtype, parse_f32)?),
            DType::F64 => TensorData::F64(each(texts, dtype, parse_f64)?),
            DType::I8 => TensorData::I8(each(texts, dtype, |s| s.parse().ok())?),
            DType::I16 => TensorData::I16(each(texts, dtype, |s| s.parse().ok())?),
            DType::I32 => TensorData::I32(each(texts, dtype, |s| s.parse().ok())?),
            DType::I64 => TensorData::I64(each(texts, dtype, |s| s.parse().ok())?),
            DType::U8 => TensorData::U8(each(texts, dtype, |s| s.parse().ok())?),
            DType::Bool => TensorData::Bool(each(texts, dtype, |s| match s {
                "true" => Some(true),
                "false" => Some(false),
                _ => None,
            })?),
        })
    }

    fn tensor_type(&mut self) -> PResult<(Pos, TensorType)> {
        let (pos, name) = self.ident("an element type (f32, i64, ...)")?;
        let Some(dtype) = DType::from_name(&name) else {
            return self
                .err(pos, format!("unknown element type `{name}` (expected f32, f64, i8, i16, i32, i64, u8 or bool)"));
        };
        self.expect('[', "to open the shape")?;
        let mut shape = Vec::new();
        if self.peek_is(']') {
            self.next()?;
            return Ok((pos, TensorType { dtype, shape }));
        }
        loop {
            match self.next()? {
                (p, Tok::Number(s)) => match s.parse::<usize>() {
                    Ok(n) => shape.push(Dim::Fixed(n)),
                    Err(_) => return self.err(p, format!("`{s}` is not a dimension size")),
                },
                (_, Tok::Ident(s)) => shape.push(Dim::Sym(s)),
                (p, other) => {
                    return self.err(p, format!("expected a dimension (a size or a name), found {other}"));
                }
            }
            match self.next()? {
                (_, Tok::Punct(',')) => {}
                (_, Tok::Punct(']')) => return Ok((pos, TensorType { dtype, shape })),
                (p, other) => {
                    return self.err(p, format!("expected `,` or `]` in a shape, found {other}"));
                }
            }
        }
    }

    fn types(&mut self) -> PResult<Vec<TensorType>> {
        if !self.peek_is('(') {
            return Ok(vec![self.tensor_type()?.1]);
        }
        self.next()?;
        let mut types = Vec::new();
        if self.peek_is(')') {
            self.next()?;
            return Ok(types);
        }
        loop {
            types.push(self.tensor_type()?.1);
            match self.next()? {
                (_, Tok::Punct(',')) => {}
                (_, Tok::Punct(')')) => return Ok(types),
                (pos, other) => {
                    return self.err(pos, format!("expected `,` or `)` in the result types, found {other}"));
                }
            }
        }
    }

    fn build(&self, mut graph: Graph, pending: Vec<PendingNode>) -> PResult<Graph> {
        let ids: HashMap<u32, NodeId> =
            pending.iter().enumerate().map(|(i, p)| (p.text_id, NodeId(i as u32))).collect();
        for (slot_pos, p) in pending.iter().flat_map(|p| p.operands.iter().map(move |o| (o, p))) {
            let (pos, n, _) = *slot_pos;
            if !ids.contains_key(&n) {
                return self.err(pos, format!("`%{n}` is not defined (used by `%{}`)", p.text_id));
            }
        }
        let mut edges = Vec::new();
        for p in pending {
            let is_input = matches!(p.node.op, Op::Input { .. });
            let is_output = matches!(p.node.op, Op::Output { .. });
            let id = graph.add(p.node, &[]);
            for (slot, (_, n, port)) in p.operands.iter().enumerate() {
                edges.push((Outlet::new(ids[n], *port), id, slot as u16));
            }
            if is_input {
                graph.inputs.push(id);
            }
            if is_output {
                graph.outputs.push(id);
            }
        }
        for (from, to, slot) in edges {
            graph.connect(from, to, slot);
        }
        Ok(graph)
    }
}

/// A number token as an attribute value: integer unless it has a fraction, exponent or is a
/// special float.
fn number_value(s: &str) -> Option<AttrValue> {
    let is_float = s.contains(['.', 'e', 'E']) || s.contains("inf") || s.starts_with("nan");
    if is_float { parse_f64(s).map(AttrValue::Float) } else { s.parse::<i64>().ok().map(AttrValue::Int) }
}

impl fmt::Display for Pos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.col)
    }
}
