//! Small whole-tensor operations shared by the importer, the passes and the interpreter.

use s2act_ir::{DType, Tensor, TensorData};

/// Converts a constant's elements to `to` as ONNX `Cast` does (float to int truncates).
pub fn cast_tensor(t: &Tensor, to: DType) -> Tensor {
    let v = t.to_f64_vec();
    let n = v.len();
    let data = match to {
        DType::F32 => TensorData::F32(match t.data() {
            TensorData::F32(x) => x.clone(),
            _ => v.iter().map(|&x| x as f32).collect(),
        }),
        DType::F64 => TensorData::F64(v),
        DType::I8 => TensorData::I8(v.iter().map(|&x| x as i8).collect()),
        DType::I16 => TensorData::I16(v.iter().map(|&x| x as i16).collect()),
        DType::I32 => TensorData::I32(v.iter().map(|&x| x as i32).collect()),
        DType::I64 => TensorData::I64(match t.data() {
            TensorData::I64(x) => x.clone(),
            _ => v.iter().map(|&x| x as i64).collect(),
        }),
        DType::U8 => TensorData::U8(v.iter().map(|&x| x as u8).collect()),
        DType::Bool => TensorData::Bool(v.iter().map(|&x| x != 0.0).collect()),
    };
    debug_assert_eq!(n, t.len());
    Tensor::new(t.shape().to_vec(), data).expect("same element count")
}

/// Transposes a row-major `rows × cols` matrix.
pub fn transpose(t: &[f64], rows: usize, cols: usize) -> Vec<f64> {
    let mut out = vec![0.0; t.len()];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = t[r * cols + c];
        }
    }
    out
}

/// The elements of `data` at `positions`, in that order (the gathers of `Gather`, `Expand`
/// and friends; every position must be in range).
pub fn select(data: &TensorData, positions: &[usize]) -> TensorData {
    macro_rules! sel {
        ($v:expr, $k:ident) => {
            TensorData::$k(positions.iter().map(|&p| $v[p]).collect())
        };
    }
    match data {
        TensorData::F32(v) => sel!(v, F32),
        TensorData::F64(v) => sel!(v, F64),
        TensorData::I8(v) => sel!(v, I8),
        TensorData::I16(v) => sel!(v, I16),
        TensorData::I32(v) => sel!(v, I32),
        TensorData::I64(v) => sel!(v, I64),
        TensorData::U8(v) => sel!(v, U8),
        TensorData::Bool(v) => sel!(v, Bool),
    }
}
