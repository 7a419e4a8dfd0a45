//! Element types, dimensions and tensor types, with numpy-style broadcasting.

use std::fmt;

use serde::{Deserialize, Serialize};

/// The element type of a tensor.
///
/// The set covers what ONNX policies carry (float weights, integer shapes, boolean masks) and
/// what the chip stores (integer mantissas).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DType {
    /// 32-bit IEEE float.
    F32,
    /// 64-bit IEEE float.
    F64,
    /// Signed 8-bit integer.
    I8,
    /// Signed 16-bit integer.
    I16,
    /// Signed 32-bit integer.
    I32,
    /// Signed 64-bit integer.
    I64,
    /// Unsigned 8-bit integer.
    U8,
    /// Boolean.
    Bool,
}

impl DType {
    /// Every dtype, in the order of the enum.
    pub const ALL: [DType; 8] =
        [DType::F32, DType::F64, DType::I8, DType::I16, DType::I32, DType::I64, DType::U8, DType::Bool];

    /// The name used in the text format (`f32`, `i64`, `bool`, ...).
    pub fn name(self) -> &'static str {
        match self {
            DType::F32 => "f32",
            DType::F64 => "f64",
            DType::I8 => "i8",
            DType::I16 => "i16",
            DType::I32 => "i32",
            DType::I64 => "i64",
            DType::U8 => "u8",
            DType::Bool => "bool",
        }
    }

    /// Parses a text-format dtype name.
    pub fn from_name(name: &str) -> Option<DType> {
        DType::ALL.into_iter().find(|d| d.name() == name)
    }

    /// Whether this is a floating-point type.
    pub fn is_float(self) -> bool {
        matches!(self, DType::F32 | DType::F64)
    }

    /// Whether this is an integer type (booleans excluded).
    pub fn is_int(self) -> bool {
        matches!(self, DType::I8 | DType::I16 | DType::I32 | DType::I64 | DType::U8)
    }
}

impl fmt::Display for DType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One dimension of a tensor type: a fixed size or a named symbolic size (the batch).
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Dim {
    /// A size known at compile time.
    Fixed(usize),
    /// A size known only at run time, such as `N` for the batch.
    Sym(String),
}

impl Dim {
    /// The fixed size, if this dimension has one.
    pub fn fixed(&self) -> Option<usize> {
        match self {
            Dim::Fixed(n) => Some(*n),
            Dim::Sym(_) => None,
        }
    }
}

impl From<usize> for Dim {
    fn from(n: usize) -> Dim {
        Dim::Fixed(n)
    }
}

impl From<&str> for Dim {
    fn from(s: &str) -> Dim {
        Dim::Sym(s.to_string())
    }
}

impl fmt::Display for Dim {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Dim::Fixed(n) => write!(f, "{n}"),
            Dim::Sym(s) => f.write_str(s),
        }
    }
}

/// The type of a value flowing along an edge: element type and shape.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct TensorType {
    /// Element type.
    pub dtype: DType,
    /// Shape, outermost dimension first; empty for a scalar.
    pub shape: Vec<Dim>,
}

impl TensorType {
    /// A tensor type from a dtype and anything that converts into dimensions.
    pub fn new(dtype: DType, shape: impl IntoIterator<Item = impl Into<Dim>>) -> TensorType {
        TensorType { dtype, shape: shape.into_iter().map(Into::into).collect() }
    }

    /// An `f32` tensor type.
    pub fn f32(shape: impl IntoIterator<Item = impl Into<Dim>>) -> TensorType {
        TensorType::new(DType::F32, shape)
    }

    /// The rank (number of dimensions).
    pub fn rank(&self) -> usize {
        self.shape.len()
    }

    /// The fixed shape, if no dimension is symbolic.
    pub fn fixed_shape(&self) -> Option<Vec<usize>> {
        self.shape.iter().map(Dim::fixed).collect()
    }

    /// The size of the last dimension, if it is fixed (the feature width of an MLP layer).
    pub fn last_fixed(&self) -> Option<usize> {
        self.shape.last().and_then(Dim::fixed)
    }

    /// The same shape with another element type.
    pub fn with_dtype(&self, dtype: DType) -> TensorType {
        TensorType { dtype, shape: self.shape.clone() }
    }
}

impl fmt::Display for TensorType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}[", self.dtype)?;
        for (i, d) in self.shape.iter().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            write!(f, "{d}")?;
        }
        f.write_str("]")
    }
}

/// Broadcasts two shapes with numpy/ONNX multidirectional rules.
///
/// A fixed 1 stretches to the other size; equal symbolic names match; a symbolic dimension
/// against a fixed size other than 1 is a mismatch, because the size is unknown until run time.
pub fn broadcast_shapes(a: &[Dim], b: &[Dim]) -> Result<Vec<Dim>, String> {
    let rank = a.len().max(b.len());
    let mut out = Vec::with_capacity(rank);
    for i in 0..rank {
        let da = dim_from_right(a, rank - 1 - i);
        let db = dim_from_right(b, rank - 1 - i);
        out.push(match (da, db) {
            (x, y) if x == y => x.clone(),
            (Dim::Fixed(1), y) => y.clone(),
            (x, Dim::Fixed(1)) => x.clone(),
            (x, y) => {
                return Err(format!(
                    "shapes [{}] and [{}] do not broadcast (dimension {i}: {x} vs {y})",
                    join_dims(a),
                    join_dims(b)
                ));
            }
        });
    }
    Ok(out)
}

const ONE: Dim = Dim::Fixed(1);

fn dim_from_right(shape: &[Dim], from_right: usize) -> &Dim {
    if from_right < shape.len() { &shape[shape.len() - 1 - from_right] } else { &ONE }
}

/// Formats dimensions as `N,64` for messages.
pub fn join_dims(shape: &[Dim]) -> String {
    shape.iter().map(ToString::to_string).collect::<Vec<_>>().join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broadcast_matches_numpy_rules() {
        let n = Dim::from("N");
        let got = broadcast_shapes(&[n.clone(), 64.into()], &[64.into()]).unwrap();
        assert_eq!(got, vec![n.clone(), Dim::Fixed(64)]);
        let got = broadcast_shapes(&[], &[n.clone(), 1.into()]).unwrap();
        assert_eq!(got, vec![n.clone(), Dim::Fixed(1)]);
        assert!(broadcast_shapes(&[n, 64.into()], &[5.into()]).is_err());
    }

    #[test]
    fn tensor_type_display_is_the_text_format() {
        assert_eq!(TensorType::f32([Dim::from("N"), 6.into()]).to_string(), "f32[N,6]");
        assert_eq!(TensorType::new(DType::Bool, Vec::<Dim>::new()).to_string(), "bool[]");
    }
}
