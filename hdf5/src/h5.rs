//! The few HDF5 operations both formats need, over `hdf5-pure`: typed numeric arrays, UTF-8
//! text datasets, and groups, each error naming the object path.

use hdf5_pure::{DType, Dataset, Group, GroupBuilder};

use crate::Error;

/// The element types the formats use. Integers of other widths read as [`Data::I64`].
#[derive(Clone, Debug, PartialEq)]
pub enum Data {
    /// 32-bit floats (weights written by torch-based frameworks).
    F32(Vec<f32>),
    /// 64-bit floats.
    F64(Vec<f64>),
    /// Signed integers (shapes, strides, integer chip parameters).
    I64(Vec<i64>),
}

/// A numeric dataset: its shape (empty for a scalar) and its elements in row-major order.
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    /// Dimensions; `[]` is a scalar.
    pub shape: Vec<usize>,
    /// The elements, `shape.iter().product()` of them.
    pub data: Data,
}

impl Array {
    /// A 1-D `f64` array.
    pub fn f64(values: Vec<f64>) -> Array {
        Array { shape: vec![values.len()], data: Data::F64(values) }
    }

    /// A 1-D `f32` array.
    pub fn f32(values: Vec<f32>) -> Array {
        Array { shape: vec![values.len()], data: Data::F32(values) }
    }

    /// A 1-D `i64` array.
    pub fn i64(values: Vec<i64>) -> Array {
        Array { shape: vec![values.len()], data: Data::I64(values) }
    }

    /// An `f32` array of the given shape (`values` row-major).
    pub fn f32_shaped(shape: Vec<usize>, values: Vec<f32>) -> Array {
        Array { shape, data: Data::F32(values) }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        match &self.data {
            Data::F32(v) => v.len(),
            Data::F64(v) => v.len(),
            Data::I64(v) => v.len(),
        }
    }

    /// Whether the array has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The elements as `f64` (integers beyond 2^53 lose precision, which no shape or chip
    /// parameter reaches).
    pub fn to_f64(&self) -> Vec<f64> {
        match &self.data {
            Data::F32(v) => v.iter().map(|&x| f64::from(x)).collect(),
            Data::F64(v) => v.clone(),
            Data::I64(v) => v.iter().map(|&x| x as f64).collect(),
        }
    }

    /// The element type's name, for messages.
    pub fn dtype_name(&self) -> &'static str {
        match &self.data {
            Data::F32(_) => "float32",
            Data::F64(_) => "float64",
            Data::I64(_) => "int64",
        }
    }
}

pub(crate) fn join(path: &str, name: &str) -> String {
    format!("{path}/{name}")
}

fn lib(path: &str, e: impl std::fmt::Display) -> Error {
    Error::format(path, e.to_string())
}

/// Whether a dataset holds text (fixed or variable length).
pub(crate) fn is_text(ds: &Dataset) -> bool {
    matches!(ds.dtype(), Ok(DType::VariableLengthString | DType::String))
}

/// The strings of a text dataset, with its shape.
pub(crate) fn read_strings(ds: &Dataset, path: &str) -> Result<(Vec<usize>, Vec<String>), Error> {
    if !is_text(ds) {
        return Err(Error::format(path, "expected a text dataset"));
    }
    let shape = ds.shape().map_err(|e| lib(path, e))?.into_iter().map(|d| d as usize).collect();
    let strings = ds.read_string().map_err(|e| lib(path, e))?;
    Ok((shape, strings))
}

/// One string: a scalar (or one-element) text dataset.
pub(crate) fn read_text(g: &Group, name: &str, path: &str) -> Result<String, Error> {
    let p = join(path, name);
    let ds = g.dataset(name).map_err(|_| Error::format(&p, "missing (expected a text dataset)"))?;
    let (_, mut strings) = read_strings(&ds, &p)?;
    if strings.len() != 1 {
        return Err(Error::format(&p, format!("expected one string, found {}", strings.len())));
    }
    Ok(strings.remove(0))
}

/// A numeric dataset.
pub(crate) fn read_array(ds: &Dataset, path: &str) -> Result<Array, Error> {
    let shape: Vec<usize> = ds.shape().map_err(|e| lib(path, e))?.into_iter().map(|d| d as usize).collect();
    let dtype = ds.dtype().map_err(|e| lib(path, e))?;
    let data = match dtype {
        DType::F32 => Data::F32(ds.read_f32().map_err(|e| lib(path, e))?),
        DType::F64 => Data::F64(ds.read_f64().map_err(|e| lib(path, e))?),
        DType::I8 | DType::I16 | DType::I32 | DType::I64 | DType::U8 | DType::U16 | DType::U32 => {
            Data::I64(ds.read_i64().map_err(|e| lib(path, e))?)
        }
        DType::U64 => Data::I64(
            ds.read_u64()
                .map_err(|e| lib(path, e))?
                .into_iter()
                .map(|x| i64::try_from(x).map_err(|_| Error::format(path, format!("value {x} exceeds int64"))))
                .collect::<Result<_, _>>()?,
        ),
        other => return Err(Error::format(path, format!("expected a numeric dataset, found {other}"))),
    };
    let array = Array { shape, data };
    let expected: usize = array.shape.iter().product();
    if array.len() != expected {
        return Err(Error::format(
            path,
            format!("shape {:?} holds {expected} values, found {}", array.shape, array.len()),
        ));
    }
    Ok(array)
}

/// Writes a scalar text dataset.
pub(crate) fn write_text(g: &mut GroupBuilder, name: &str, value: &str) {
    g.create_dataset(name).with_vlen_strings(&[value]).with_shape(&[]);
}

/// Writes a text dataset of the given shape.
pub(crate) fn write_strings(g: &mut GroupBuilder, name: &str, shape: &[usize], values: &[&str]) {
    let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    g.create_dataset(name).with_vlen_strings(values).with_shape(&shape);
}

/// Writes a numeric dataset, deflate-compressed (level 4, h5py's default for `gzip`, as
/// `nir.write` does) unless it is a scalar or empty, which HDF5 cannot chunk.
pub(crate) fn write_array(g: &mut GroupBuilder, name: &str, a: &Array) {
    let shape: Vec<u64> = a.shape.iter().map(|&d| d as u64).collect();
    let ds = g.create_dataset(name);
    match &a.data {
        Data::F32(v) => ds.with_f32_data(v),
        Data::F64(v) => ds.with_f64_data(v),
        Data::I64(v) => ds.with_i64_data(v),
    };
    ds.with_shape(&shape);
    if !a.shape.is_empty() && !a.is_empty() {
        ds.with_chunks(&shape).with_deflate(4);
    }
}
