//! Decoding ONNX `TensorProto`s into IR tensors.
//!
//! Written by hand rather than with onnx-protobuf's `as_value()` helpers, whose unhandled
//! dtypes panic (CRATES.md): every dtype s2act does not carry is an error that names the
//! tensor, and every size is checked before anything is allocated.

use onnx_protobuf::TensorProto;
use onnx_protobuf::tensor_proto::{DataLocation, DataType};
use s2act_ir::{DType, Tensor, TensorData, element_count};

/// Why a tensor could not be decoded.
pub type TensorResult<T> = Result<T, String>;

/// The IR dtype for an ONNX `DataType` code, converting types the IR does not have: 16-bit
/// floats widen to `f32`, unsigned 16/32/64-bit integers to `i64`.
pub fn dtype_for(code: i32) -> TensorResult<DType> {
    let dt = protobuf::Enum::from_i32(code).ok_or_else(|| format!("unknown ONNX data type {code}"))?;
    Ok(match dt {
        DataType::FLOAT | DataType::FLOAT16 | DataType::BFLOAT16 => DType::F32,
        DataType::DOUBLE => DType::F64,
        DataType::INT8 => DType::I8,
        DataType::INT16 => DType::I16,
        DataType::INT32 => DType::I32,
        DataType::INT64 | DataType::UINT16 | DataType::UINT32 | DataType::UINT64 => DType::I64,
        DataType::UINT8 => DType::U8,
        DataType::BOOL => DType::Bool,
        other => return Err(format!("ONNX data type {other:?} is not supported by s2act")),
    })
}

/// Decodes `t` into a tensor.
pub fn decode(t: &TensorProto) -> TensorResult<Tensor> {
    if t.data_location.enum_value() == Ok(DataLocation::EXTERNAL) || !t.external_data.is_empty() {
        return Err("the data is stored outside the model file (external data), which s2act does not read; save the model with its weights inside".into());
    }
    if t.segment.is_some() {
        return Err("segmented tensors are not supported".into());
    }
    let shape: Vec<usize> = t
        .dims
        .iter()
        .map(|&d| usize::try_from(d).map_err(|_| format!("negative dimension {d}")))
        .collect::<TensorResult<_>>()?;
    let n = element_count(&shape).ok_or_else(|| format!("shape {shape:?} is too large"))?;
    let code = t.data_type;
    let dt: DataType = protobuf::Enum::from_i32(code).ok_or_else(|| format!("unknown ONNX data type {code}"))?;
    let data = if t.raw_data.is_empty() { typed_fields(t, dt, n)? } else { raw(&t.raw_data, dt, n)? };
    Tensor::new(shape, data)
}

fn check_len(found: usize, n: usize, what: &str) -> TensorResult<()> {
    if found == n { Ok(()) } else { Err(format!("{found} {what} values, but its shape needs {n} (truncated?)")) }
}

fn raw(bytes: &[u8], dt: DataType, n: usize) -> TensorResult<TensorData> {
    let width = match dt {
        DataType::BOOL | DataType::INT8 | DataType::UINT8 => 1,
        DataType::FLOAT16 | DataType::BFLOAT16 | DataType::INT16 | DataType::UINT16 => 2,
        DataType::FLOAT | DataType::INT32 | DataType::UINT32 => 4,
        DataType::DOUBLE | DataType::INT64 | DataType::UINT64 => 8,
        other => return Err(format!("ONNX data type {other:?} is not supported by s2act")),
    };
    if bytes.len() != n.checked_mul(width).ok_or("is too large")? {
        return Err(format!("{} bytes of raw data, but its shape needs {} ({} × {width})", bytes.len(), n * width, n));
    }
    let chunks = || bytes.chunks_exact(width);
    let arr = |c: &[u8]| -> [u8; 8] {
        let mut a = [0u8; 8];
        a[..c.len()].copy_from_slice(c);
        a
    };
    Ok(match dt {
        DataType::FLOAT => {
            TensorData::F32(chunks().map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect())
        }
        DataType::FLOAT16 => TensorData::F32(chunks().map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]]))).collect()),
        DataType::BFLOAT16 => {
            TensorData::F32(chunks().map(|c| bf16_to_f32(u16::from_le_bytes([c[0], c[1]]))).collect())
        }
        DataType::DOUBLE => TensorData::F64(chunks().map(|c| f64::from_le_bytes(arr(c))).collect()),
        DataType::INT8 => TensorData::I8(bytes.iter().map(|&b| b as i8).collect()),
        DataType::UINT8 => TensorData::U8(bytes.to_vec()),
        DataType::BOOL => TensorData::Bool(bytes.iter().map(|&b| b != 0).collect()),
        DataType::INT16 => TensorData::I16(chunks().map(|c| i16::from_le_bytes([c[0], c[1]])).collect()),
        DataType::UINT16 => TensorData::I64(chunks().map(|c| i64::from(u16::from_le_bytes([c[0], c[1]]))).collect()),
        DataType::INT32 => {
            TensorData::I32(chunks().map(|c| i32::from_le_bytes(c.try_into().expect("4 bytes"))).collect())
        }
        DataType::UINT32 => {
            TensorData::I64(chunks().map(|c| i64::from(u32::from_le_bytes(c.try_into().expect("4 bytes")))).collect())
        }
        DataType::INT64 => TensorData::I64(chunks().map(|c| i64::from_le_bytes(arr(c))).collect()),
        DataType::UINT64 => {
            TensorData::I64(chunks().map(|c| u64_to_i64(u64::from_le_bytes(arr(c)))).collect::<TensorResult<_>>()?)
        }
        _ => unreachable!("widths are defined only for the dtypes above"),
    })
}

fn typed_fields(t: &TensorProto, dt: DataType, n: usize) -> TensorResult<TensorData> {
    Ok(match dt {
        DataType::FLOAT => {
            check_len(t.float_data.len(), n, "float")?;
            TensorData::F32(t.float_data.clone())
        }
        DataType::DOUBLE => {
            check_len(t.double_data.len(), n, "double")?;
            TensorData::F64(t.double_data.clone())
        }
        DataType::INT64 => {
            check_len(t.int64_data.len(), n, "int64")?;
            TensorData::I64(t.int64_data.clone())
        }
        DataType::UINT32 | DataType::UINT64 => {
            check_len(t.uint64_data.len(), n, "uint64")?;
            TensorData::I64(t.uint64_data.iter().map(|&u| u64_to_i64(u)).collect::<TensorResult<_>>()?)
        }
        DataType::INT32
        | DataType::INT16
        | DataType::INT8
        | DataType::UINT16
        | DataType::UINT8
        | DataType::BOOL
        | DataType::FLOAT16
        | DataType::BFLOAT16 => {
            check_len(t.int32_data.len(), n, "int32")?;
            let v = &t.int32_data;
            let narrow = |x: i32, lo: i64, hi: i64| -> TensorResult<i64> {
                let x = i64::from(x);
                if (lo..=hi).contains(&x) { Ok(x) } else { Err(format!("value {x} does not fit its {dt:?} type")) }
            };
            match dt {
                DataType::INT32 => TensorData::I32(v.clone()),
                DataType::INT16 => TensorData::I16(
                    v.iter().map(|&x| narrow(x, -32768, 32767).map(|x| x as i16)).collect::<TensorResult<_>>()?,
                ),
                DataType::INT8 => TensorData::I8(
                    v.iter().map(|&x| narrow(x, -128, 127).map(|x| x as i8)).collect::<TensorResult<_>>()?,
                ),
                DataType::UINT8 => {
                    TensorData::U8(v.iter().map(|&x| narrow(x, 0, 255).map(|x| x as u8)).collect::<TensorResult<_>>()?)
                }
                DataType::UINT16 => {
                    TensorData::I64(v.iter().map(|&x| narrow(x, 0, 65535)).collect::<TensorResult<_>>()?)
                }
                DataType::BOOL => TensorData::Bool(v.iter().map(|&x| x != 0).collect()),
                DataType::FLOAT16 => TensorData::F32(v.iter().map(|&x| f16_to_f32(x as u16)).collect()),
                _ => TensorData::F32(v.iter().map(|&x| bf16_to_f32(x as u16)).collect()),
            }
        }
        other => return Err(format!("ONNX data type {other:?} is not supported by s2act")),
    })
}

fn u64_to_i64(u: u64) -> TensorResult<i64> {
    i64::try_from(u).map_err(|_| format!("unsigned value {u} does not fit in int64"))
}

/// IEEE half precision to single, exactly (every half is representable as a single).
pub(crate) fn f16_to_f32(h: u16) -> f32 {
    let sign = u32::from(h >> 15) << 31;
    let exp = u32::from((h >> 10) & 0x1f);
    let mant = u32::from(h & 0x3ff);
    let bits = match (exp, mant) {
        (0, 0) => sign,
        (0, m) => {
            // Subnormal half: normalize into a single's exponent range.
            let shift = m.leading_zeros() - 21;
            let m = (m << shift) & 0x3ff;
            sign | ((127 - 15 + 1 - shift) << 23) | (m << 13)
        }
        (0x1f, m) => sign | (0xff << 23) | (m << 13),
        (e, m) => sign | ((e + 127 - 15) << 23) | (m << 13),
    };
    f32::from_bits(bits)
}

/// bfloat16 to single: the top half of the single's bits.
pub(crate) fn bf16_to_f32(b: u16) -> f32 {
    f32::from_bits(u32::from(b) << 16)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_precision_converts_exactly() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24));
        assert_eq!(f16_to_f32(0x7bff), 65504.0);
        assert!(f16_to_f32(0x7e00).is_nan());
        assert_eq!(f16_to_f32(0x7c00), f32::INFINITY);
        assert_eq!(bf16_to_f32(0x3f80), 1.0);
    }

    #[test]
    fn raw_data_with_the_wrong_length_is_an_error() {
        let mut t = TensorProto::new();
        t.dims = vec![2, 2];
        t.data_type = DataType::FLOAT as i32;
        t.raw_data = vec![0; 12];
        assert!(decode(&t).unwrap_err().contains("12 bytes of raw data, but its shape needs 16"));
        t.raw_data = 1.5f32.to_le_bytes().repeat(4);
        assert_eq!(decode(&t).unwrap().as_f32().unwrap(), &[1.5; 4]);
    }
}
