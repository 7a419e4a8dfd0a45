//! Generic attribute values: the value model of the text format and of unsupported ONNX
//! operators' attributes.

use crate::tensor::Tensor;

/// A named attribute.
pub type Attr = (String, AttrValue);

/// An attribute value as the text format writes it.
#[derive(Clone, Debug, PartialEq)]
pub enum AttrValue {
    /// An integer, `12` or `-3`.
    Int(i64),
    /// A float, always written with a `.`, an exponent, or as `inf`/`nan`.
    Float(f64),
    /// `true` or `false`.
    Bool(bool),
    /// A quoted string.
    Str(String),
    /// A bare word: an enum value, a dtype, a symbolic dimension.
    Ident(String),
    /// `[a, b, ...]`.
    List(Vec<AttrValue>),
    /// `tensor<f32[2,3]>[...]`.
    Tensor(Tensor),
    /// `name{key=value, ...}`: a small record, such as a rate model inside a LIF layer.
    Struct(String, Vec<Attr>),
}

impl AttrValue {
    /// Equality by bits, as the full text form sees it: floats are equal when their bits
    /// are (so a NaN equals itself and `0.0` differs from `-0.0`), tensors element by element.
    pub fn same_bits(&self, other: &AttrValue) -> bool {
        match (self, other) {
            (AttrValue::Float(a), AttrValue::Float(b)) => a.to_bits() == b.to_bits(),
            (AttrValue::List(a), AttrValue::List(b)) => {
                a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.same_bits(y))
            }
            (AttrValue::Struct(na, a), AttrValue::Struct(nb, b)) => na == nb && attrs_same_bits(a, b),
            _ => self == other,
        }
    }

    /// A short description of the value's kind, for "expected ..., found ..." messages.
    pub fn kind(&self) -> &'static str {
        match self {
            AttrValue::Int(_) => "an integer",
            AttrValue::Float(_) => "a float",
            AttrValue::Bool(_) => "a boolean",
            AttrValue::Str(_) => "a string",
            AttrValue::Ident(_) => "a name",
            AttrValue::List(_) => "a list",
            AttrValue::Tensor(_) => "a tensor",
            AttrValue::Struct(..) => "a record",
        }
    }

    /// The value as a float; integers convert exactly when they fit in 53 bits.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            AttrValue::Float(x) => Some(*x),
            AttrValue::Int(i) if i.unsigned_abs() < (1 << 53) => Some(*i as f64),
            _ => None,
        }
    }

    /// The value as an integer.
    pub fn as_i64(&self) -> Option<i64> {
        match self {
            AttrValue::Int(i) => Some(*i),
            _ => None,
        }
    }
}

/// Reads the attributes of one op, checking names and kinds, so that every op's parser is a
/// short list of `take_*` calls and unknown or missing attributes give the same messages.
pub struct AttrReader {
    op: String,
    attrs: Vec<Attr>,
}

impl AttrReader {
    /// A reader over `attrs` of the op called `op` (used in messages).
    pub fn new(op: &str, attrs: Vec<Attr>) -> AttrReader {
        AttrReader { op: op.to_string(), attrs }
    }

    /// Removes and returns the attribute `name`, if present.
    pub fn take_opt(&mut self, name: &str) -> Option<AttrValue> {
        let i = self.attrs.iter().position(|(k, _)| k == name)?;
        Some(self.attrs.remove(i).1)
    }

    /// Removes and returns the attribute `name`, or an error naming the op.
    pub fn take(&mut self, name: &str) -> Result<AttrValue, String> {
        self.take_opt(name).ok_or_else(|| format!("`{}` requires attribute `{name}`", self.op))
    }

    fn wrong(&self, name: &str, expected: &str, found: &AttrValue) -> String {
        format!("`{}` attribute `{name}`: expected {expected}, found {}", self.op, found.kind())
    }

    /// A required float attribute (integers are accepted).
    pub fn f64(&mut self, name: &str) -> Result<f64, String> {
        let v = self.take(name)?;
        v.as_f64().ok_or_else(|| self.wrong(name, "a number", &v))
    }

    /// An optional float attribute with a default.
    pub fn f64_or(&mut self, name: &str, default: f64) -> Result<f64, String> {
        match self.take_opt(name) {
            None => Ok(default),
            Some(v) => v.as_f64().ok_or_else(|| self.wrong(name, "a number", &v)),
        }
    }

    /// A required integer attribute within `lo..=hi`.
    pub fn int(&mut self, name: &str, lo: i64, hi: i64) -> Result<i64, String> {
        let v = self.take(name)?;
        let i = v.as_i64().ok_or_else(|| self.wrong(name, "an integer", &v))?;
        if i < lo || i > hi {
            return Err(format!("`{}` attribute `{name}` = {i} is outside {lo}..={hi}", self.op));
        }
        Ok(i)
    }

    /// An optional integer attribute within `lo..=hi`.
    pub fn int_opt(&mut self, name: &str, lo: i64, hi: i64) -> Result<Option<i64>, String> {
        if self.attrs.iter().any(|(k, _)| k == name) { self.int(name, lo, hi).map(Some) } else { Ok(None) }
    }

    /// An optional boolean attribute (also accepts 0 and 1, as ONNX writes them).
    pub fn bool_or(&mut self, name: &str, default: bool) -> Result<bool, String> {
        match self.take_opt(name) {
            None => Ok(default),
            Some(AttrValue::Bool(b)) => Ok(b),
            Some(AttrValue::Int(0)) => Ok(false),
            Some(AttrValue::Int(1)) => Ok(true),
            Some(v) => Err(self.wrong(name, "a boolean", &v)),
        }
    }

    /// A required string attribute.
    pub fn string(&mut self, name: &str) -> Result<String, String> {
        match self.take(name)? {
            AttrValue::Str(s) => Ok(s),
            v => Err(self.wrong(name, "a string", &v)),
        }
    }

    /// A required bare-word attribute.
    pub fn ident(&mut self, name: &str) -> Result<String, String> {
        match self.take(name)? {
            AttrValue::Ident(s) => Ok(s),
            v => Err(self.wrong(name, "a name", &v)),
        }
    }

    /// A required tensor attribute.
    pub fn tensor(&mut self, name: &str) -> Result<Tensor, String> {
        match self.take(name)? {
            AttrValue::Tensor(t) => Ok(t),
            v => Err(self.wrong(name, "a tensor", &v)),
        }
    }

    /// An optional tensor attribute.
    pub fn tensor_opt(&mut self, name: &str) -> Result<Option<Tensor>, String> {
        match self.take_opt(name) {
            None => Ok(None),
            Some(AttrValue::Tensor(t)) => Ok(Some(t)),
            Some(v) => Err(self.wrong(name, "a tensor", &v)),
        }
    }

    /// A required list attribute.
    pub fn list(&mut self, name: &str) -> Result<Vec<AttrValue>, String> {
        match self.take(name)? {
            AttrValue::List(l) => Ok(l),
            v => Err(self.wrong(name, "a list", &v)),
        }
    }

    /// A required record attribute: its type name and fields.
    pub fn record(&mut self, name: &str) -> Result<(String, Vec<Attr>), String> {
        match self.take(name)? {
            AttrValue::Struct(n, fields) => Ok((n, fields)),
            AttrValue::Ident(n) => Ok((n, Vec::new())),
            v => Err(self.wrong(name, "a record", &v)),
        }
    }

    /// Succeeds when every attribute was consumed; otherwise names the first unknown one.
    pub fn finish(self) -> Result<(), String> {
        match self.attrs.first() {
            None => Ok(()),
            Some((k, _)) => Err(format!("`{}` has no attribute `{k}`", self.op)),
        }
    }

    /// The attributes not yet consumed (for ops that keep arbitrary attributes).
    pub fn into_rest(self) -> Vec<Attr> {
        self.attrs
    }
}

/// Whether two attribute lists have the same keys in the same order with values equal by
/// bits ([`AttrValue::same_bits`]).
pub fn attrs_same_bits(a: &[Attr], b: &[Attr]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|((ka, va), (kb, vb))| ka == kb && va.same_bits(vb))
}
