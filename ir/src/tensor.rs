//! Constant tensors: weights, biases, initializers and chip mantissas.
//!
//! Equality is bit-exact (so `-0.0 != 0.0` and a NaN equals the same NaN), because the text
//! format promises to round-trip every weight bit.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::types::{DType, Dim, TensorType};

/// The elements of a tensor, in row-major order.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "dtype", content = "values", rename_all = "lowercase")]
pub enum TensorData {
    /// `f32` elements.
    F32(#[serde(with = "f32_exact")] Vec<f32>),
    /// `f64` elements.
    F64(#[serde(with = "f64_exact")] Vec<f64>),
    /// `i8` elements.
    I8(Vec<i8>),
    /// `i16` elements.
    I16(Vec<i16>),
    /// `i32` elements.
    I32(Vec<i32>),
    /// `i64` elements.
    I64(Vec<i64>),
    /// `u8` elements.
    U8(Vec<u8>),
    /// Booleans.
    Bool(Vec<bool>),
}

impl TensorData {
    /// The element type.
    pub fn dtype(&self) -> DType {
        match self {
            TensorData::F32(_) => DType::F32,
            TensorData::F64(_) => DType::F64,
            TensorData::I8(_) => DType::I8,
            TensorData::I16(_) => DType::I16,
            TensorData::I32(_) => DType::I32,
            TensorData::I64(_) => DType::I64,
            TensorData::U8(_) => DType::U8,
            TensorData::Bool(_) => DType::Bool,
        }
    }

    /// The number of elements.
    pub fn len(&self) -> usize {
        match self {
            TensorData::F32(v) => v.len(),
            TensorData::F64(v) => v.len(),
            TensorData::I8(v) => v.len(),
            TensorData::I16(v) => v.len(),
            TensorData::I32(v) => v.len(),
            TensorData::I64(v) => v.len(),
            TensorData::U8(v) => v.len(),
            TensorData::Bool(v) => v.len(),
        }
    }

    /// Whether there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Element `i` widened to `f64` (booleans as 0 and 1). Integers beyond 2^53 lose bits.
    pub fn get_f64(&self, i: usize) -> f64 {
        match self {
            TensorData::F32(v) => f64::from(v[i]),
            TensorData::F64(v) => v[i],
            TensorData::I8(v) => f64::from(v[i]),
            TensorData::I16(v) => f64::from(v[i]),
            TensorData::I32(v) => f64::from(v[i]),
            TensorData::I64(v) => v[i] as f64,
            TensorData::U8(v) => f64::from(v[i]),
            TensorData::Bool(v) => f64::from(u8::from(v[i])),
        }
    }

    /// Element `i` as raw bits, for hashing and exact comparison.
    fn bits(&self, i: usize) -> u64 {
        match self {
            TensorData::F32(v) => u64::from(v[i].to_bits()),
            TensorData::F64(v) => v[i].to_bits(),
            TensorData::I8(v) => v[i] as u8 as u64,
            TensorData::I16(v) => v[i] as u16 as u64,
            TensorData::I32(v) => v[i] as u32 as u64,
            TensorData::I64(v) => v[i] as u64,
            TensorData::U8(v) => u64::from(v[i]),
            TensorData::Bool(v) => u64::from(v[i]),
        }
    }
}

/// A constant tensor: a shape and its elements.
///
/// **Invariant:** the number of elements equals the product of the shape (1 for a scalar);
/// every constructor checks it, so code that holds a `Tensor` may index without checking.
#[derive(Clone, Debug, Serialize)]
pub struct Tensor {
    shape: Vec<usize>,
    data: TensorData,
}

impl<'de> Deserialize<'de> for Tensor {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Tensor, D::Error> {
        #[derive(Deserialize)]
        struct Raw {
            shape: Vec<usize>,
            data: TensorData,
        }
        let raw = Raw::deserialize(d)?;
        Tensor::new(raw.shape, raw.data).map_err(serde::de::Error::custom)
    }
}

impl Tensor {
    /// A tensor, or an error when the element count does not match the shape.
    pub fn new(shape: Vec<usize>, data: TensorData) -> Result<Tensor, String> {
        let expected = element_count(&shape)
            .ok_or_else(|| format!("tensor shape {shape:?} has more elements than fit in memory"))?;
        if expected != data.len() {
            return Err(format!("tensor of shape {shape:?} needs {expected} elements, found {}", data.len()));
        }
        Ok(Tensor { shape, data })
    }

    /// An `f32` tensor; panics if the sizes disagree (for tests and literal construction).
    pub fn from_f32(shape: Vec<usize>, values: Vec<f32>) -> Tensor {
        Tensor::new(shape, TensorData::F32(values)).expect("tensor size matches its shape")
    }

    /// An `i32` tensor; panics if the sizes disagree.
    pub fn from_i32(shape: Vec<usize>, values: Vec<i32>) -> Tensor {
        Tensor::new(shape, TensorData::I32(values)).expect("tensor size matches its shape")
    }

    /// An `i64` tensor; panics if the sizes disagree.
    pub fn from_i64(shape: Vec<usize>, values: Vec<i64>) -> Tensor {
        Tensor::new(shape, TensorData::I64(values)).expect("tensor size matches its shape")
    }

    /// A scalar `f32` tensor.
    pub fn scalar_f32(value: f32) -> Tensor {
        Tensor::from_f32(vec![], vec![value])
    }

    /// The shape.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// The elements.
    pub fn data(&self) -> &TensorData {
        &self.data
    }

    /// The element type.
    pub fn dtype(&self) -> DType {
        self.data.dtype()
    }

    /// The number of elements.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the tensor has no elements.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The tensor's type.
    pub fn tensor_type(&self) -> TensorType {
        TensorType { dtype: self.dtype(), shape: self.shape.iter().map(|&n| Dim::Fixed(n)).collect() }
    }

    /// Every element widened to `f64`.
    pub fn to_f64_vec(&self) -> Vec<f64> {
        (0..self.len()).map(|i| self.data.get_f64(i)).collect()
    }

    /// The `f32` elements, if this is an `f32` tensor.
    pub fn as_f32(&self) -> Option<&[f32]> {
        match &self.data {
            TensorData::F32(v) => Some(v),
            _ => None,
        }
    }

    /// The `i32` elements, if this is an `i32` tensor.
    pub fn as_i32(&self) -> Option<&[i32]> {
        match &self.data {
            TensorData::I32(v) => Some(v),
            _ => None,
        }
    }

    /// The `i64` elements, if this is an `i64` tensor.
    pub fn as_i64(&self) -> Option<&[i64]> {
        match &self.data {
            TensorData::I64(v) => Some(v),
            _ => None,
        }
    }

    /// The single element as `f64`, if the tensor holds exactly one element.
    pub fn scalar_value(&self) -> Option<f64> {
        (self.len() == 1).then(|| self.data.get_f64(0))
    }

    /// The same elements under another shape with the same element count.
    pub fn reshaped(&self, shape: Vec<usize>) -> Result<Tensor, String> {
        Tensor::new(shape, self.data.clone())
    }

    /// A 64-bit FNV-1a hash of dtype, shape and element bits: a stable fingerprint for
    /// summaries and snapshots (the same bits always give the same hash, on every platform).
    pub fn fingerprint(&self) -> u64 {
        let mut h = Fnv::new();
        h.write(self.dtype().name().as_bytes());
        for &d in &self.shape {
            h.write(&(d as u64).to_le_bytes());
        }
        for i in 0..self.len() {
            h.write(&self.data.bits(i).to_le_bytes());
        }
        h.finish()
    }

    /// Minimum, maximum and mean over the finite elements (`None` if there are none).
    pub fn stats(&self) -> Option<TensorStats> {
        let mut min = f64::INFINITY;
        let mut max = f64::NEG_INFINITY;
        let mut sum = 0.0;
        let mut n = 0usize;
        for i in 0..self.len() {
            let x = self.data.get_f64(i);
            if x.is_finite() {
                min = min.min(x);
                max = max.max(x);
                sum += x;
                n += 1;
            }
        }
        (n > 0).then(|| TensorStats { min, max, mean: sum / n as f64, non_finite: self.len() - n })
    }

    /// Compares two tensors element by element: how many elements differ (by bits) and the
    /// largest absolute difference between them. `None` when dtype or shape differ.
    pub fn compare(&self, other: &Tensor) -> Option<TensorDelta> {
        if self.dtype() != other.dtype() || self.shape != other.shape {
            return None;
        }
        let mut delta = TensorDelta { n_changed: 0, max_abs_diff: 0.0 };
        for i in 0..self.len() {
            if self.data.bits(i) != other.data.bits(i) {
                delta.n_changed += 1;
                let d = (self.data.get_f64(i) - other.data.get_f64(i)).abs();
                if d > delta.max_abs_diff || d.is_nan() {
                    delta.max_abs_diff = d;
                }
            }
        }
        Some(delta)
    }
}

impl PartialEq for Tensor {
    fn eq(&self, other: &Tensor) -> bool {
        self.compare(other).is_some_and(|d| d.n_changed == 0)
    }
}

/// Summary statistics of a tensor, for the human-readable summary form.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TensorStats {
    /// Smallest finite element.
    pub min: f64,
    /// Largest finite element.
    pub max: f64,
    /// Mean of the finite elements.
    pub mean: f64,
    /// How many elements are NaN or infinite.
    pub non_finite: usize,
}

/// How two tensors of equal type differ.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TensorDelta {
    /// Number of elements whose bits differ.
    pub n_changed: usize,
    /// Largest absolute difference between differing elements.
    pub max_abs_diff: f64,
}

impl fmt::Display for TensorDelta {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} elements changed, max |diff| = {:e}", self.n_changed, self.max_abs_diff)
    }
}

/// The element count of a shape, `None` on overflow.
pub fn element_count(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d))
}

/// 64-bit FNV-1a; small, dependency-free and stable across platforms and releases.
pub(crate) struct Fnv(u64);

impl Fnv {
    pub(crate) fn new() -> Fnv {
        Fnv(0xcbf2_9ce4_8422_2325)
    }

    pub(crate) fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    pub(crate) fn finish(&self) -> u64 {
        self.0
    }
}

/// Serde for float vectors that survives NaN, infinities and every bit: finite values are JSON
/// numbers (widened exactly to `f64` so no double rounding can occur on the way back), the
/// others are strings such as `"inf"`, `"-inf"` and `"nan:0x7fc00000"`.
mod float_exact {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(untagged)]
    pub(super) enum Elem {
        Num(f64),
        Special(String),
    }

    pub(super) fn encode(x: f64, bits: u64, width: u32) -> Elem {
        if x.is_finite() {
            Elem::Num(x)
        } else if x.is_nan() {
            Elem::Special(format!("nan:0x{bits:0w$x}", w = (width / 4) as usize))
        } else if x > 0.0 {
            Elem::Special("inf".into())
        } else {
            Elem::Special("-inf".into())
        }
    }

    pub(super) fn decode_special(s: &str) -> Result<u64, String> {
        match s {
            "inf" | "-inf" => Err(s.to_string()),
            _ => s
                .strip_prefix("nan:0x")
                .and_then(|h| u64::from_str_radix(h, 16).ok())
                .ok_or_else(|| format!("invalid float element `{s}`")),
        }
    }

    pub(super) fn serialize_all<S: Serializer>(elems: Vec<Elem>, s: S) -> Result<S::Ok, S::Error> {
        elems.serialize(s)
    }

    pub(super) fn deserialize_all<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Elem>, D::Error> {
        Vec::<Elem>::deserialize(d)
    }
}

mod f32_exact {
    use super::float_exact::{self, Elem};
    use serde::{Deserializer, Serializer};

    pub(super) fn serialize<S: Serializer>(v: &[f32], s: S) -> Result<S::Ok, S::Error> {
        let elems = v.iter().map(|&x| float_exact::encode(f64::from(x), u64::from(x.to_bits()), 32));
        float_exact::serialize_all(elems.collect(), s)
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
        let elems = float_exact::deserialize_all(d)?;
        elems
            .into_iter()
            .map(|e| match e {
                Elem::Num(x) => Ok(x as f32),
                Elem::Special(s) => match float_exact::decode_special(&s) {
                    Ok(bits) => u32::try_from(bits)
                        .map(f32::from_bits)
                        .map_err(|_| serde::de::Error::custom("f32 NaN payload too wide")),
                    Err(t) if t == "inf" => Ok(f32::INFINITY),
                    Err(t) if t == "-inf" => Ok(f32::NEG_INFINITY),
                    Err(msg) => Err(serde::de::Error::custom(msg)),
                },
            })
            .collect()
    }
}

mod f64_exact {
    use super::float_exact::{self, Elem};
    use serde::{Deserializer, Serializer};

    pub(super) fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        let elems = v.iter().map(|&x| float_exact::encode(x, x.to_bits(), 64));
        float_exact::serialize_all(elems.collect(), s)
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        let elems = float_exact::deserialize_all(d)?;
        elems
            .into_iter()
            .map(|e| match e {
                Elem::Num(x) => Ok(x),
                Elem::Special(s) => match float_exact::decode_special(&s) {
                    Ok(bits) => Ok(f64::from_bits(bits)),
                    Err(t) if t == "inf" => Ok(f64::INFINITY),
                    Err(t) if t == "-inf" => Ok(f64::NEG_INFINITY),
                    Err(msg) => Err(serde::de::Error::custom(msg)),
                },
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tensor_rejects_wrong_element_count() {
        let err = Tensor::new(vec![2, 3], TensorData::F32(vec![0.0; 5])).unwrap_err();
        assert_eq!(err, "tensor of shape [2, 3] needs 6 elements, found 5");
    }

    #[test]
    fn tensor_equality_is_bitwise() {
        let a = Tensor::from_f32(vec![2], vec![0.0, f32::NAN]);
        let b = Tensor::from_f32(vec![2], vec![-0.0, f32::NAN]);
        assert_eq!(a, a.clone());
        assert_ne!(a, b);
        assert_eq!(a.compare(&b).unwrap().n_changed, 1);
    }

    #[test]
    fn json_round_trip_keeps_every_bit() {
        let odd_nan = f32::from_bits(0x7fc0_1234);
        let t = Tensor::from_f32(vec![5], vec![0.1, -0.0, f32::INFINITY, odd_nan, 1e-45]);
        let json = serde_json::to_string(&t).unwrap();
        let back: Tensor = serde_json::from_str(&json).unwrap();
        assert_eq!(t, back);
        assert!(json.contains("nan:0x7fc01234"), "{json}");
    }

    #[test]
    fn fingerprint_depends_on_bits_and_shape() {
        let a = Tensor::from_f32(vec![2], vec![1.0, 2.0]);
        let b = Tensor::from_f32(vec![1, 2], vec![1.0, 2.0]);
        assert_ne!(a.fingerprint(), b.fingerprint());
        assert_eq!(a.fingerprint(), a.clone().fingerprint());
    }
}
