//! A numpy array as openpi's msgpack-numpy writes it.

use rmpv::Value;

use super::{map_get, CodecError};

const KIND: &str = "__ndarray__";

/// A numpy array: its `dtype.str`, its shape and its C-order bytes.
///
/// On the wire it is the map `{b"__ndarray__": true, b"data": bin,
/// b"dtype": str, b"shape": [ints]}` with **binary** keys, in that order
/// (openpi's `pack_array`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NdArray {
    /// numpy's `dtype.str`, e.g. `"<f4"`, `"<f8"`, `"|u1"`.
    pub dtype: String,
    /// The shape; empty for a 0-d array.
    pub shape: Vec<usize>,
    /// The elements' bytes in C order (little-endian for `<` dtypes).
    pub data: Vec<u8>,
}

impl NdArray {
    /// An array from its parts, checked: `data.len()` must equal
    /// `prod(shape) * itemsize(dtype)`.
    pub fn new(dtype: &str, shape: Vec<usize>, data: Vec<u8>) -> Result<NdArray, CodecError> {
        let array = NdArray {
            dtype: dtype.to_string(),
            shape,
            data,
        };
        array.check_len()?;
        Ok(array)
    }

    /// A `<f4` array of `shape` holding `values` (little-endian, C order).
    pub fn from_f32(shape: Vec<usize>, values: &[f32]) -> Result<NdArray, CodecError> {
        let data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        NdArray::new("<f4", shape, data)
    }

    /// A `|u1` (uint8) array of `shape` holding `values`, e.g. an HWC image.
    pub fn from_u8(shape: Vec<usize>, values: Vec<u8>) -> Result<NdArray, CodecError> {
        NdArray::new("|u1", shape, values)
    }

    /// The number of elements, `prod(shape)` (1 for a 0-d array).
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    /// Whether the array has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The bytes per element of the dtype, as numpy's `dtype.itemsize`.
    pub fn itemsize(&self) -> Result<usize, CodecError> {
        itemsize(&self.dtype)
    }

    /// The elements as f32, from a `<f4` array or (rounding) a `<f8` one.
    pub fn to_f32(&self) -> Result<Vec<f32>, CodecError> {
        self.check_len()?;
        match self.dtype.as_str() {
            "<f4" => Ok(self
                .data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()),
            "<f8" => Ok(self
                .data
                .chunks_exact(8)
                .map(|c| {
                    f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32
                })
                .collect()),
            _ => Err(CodecError::WrongDtype {
                dtype: self.dtype.clone(),
                expected: "\"<f4\" or \"<f8\"",
            }),
        }
    }

    /// The elements of a `|u1` array.
    pub fn to_u8(&self) -> Result<&[u8], CodecError> {
        self.check_len()?;
        if self.dtype != "|u1" {
            return Err(CodecError::WrongDtype {
                dtype: self.dtype.clone(),
                expected: "\"|u1\"",
            });
        }
        Ok(&self.data)
    }

    /// The msgpack map openpi's `pack_array` writes for this array.
    pub fn to_value(&self) -> Value {
        Value::Map(vec![
            (key("__ndarray__"), Value::Boolean(true)),
            (key("data"), Value::Binary(self.data.clone())),
            (key("dtype"), Value::String(self.dtype.as_str().into())),
            (
                key("shape"),
                Value::Array(self.shape.iter().map(|&d| Value::from(d as u64)).collect()),
            ),
        ])
    }

    /// `None` when `value` is not an `__ndarray__` map (openpi's test is the
    /// key's presence; keys may be `bin` or `str` here), otherwise the array
    /// or why the map is malformed. `dtype` may be `str` or `bin`.
    pub fn from_value(value: &Value) -> Option<Result<NdArray, CodecError>> {
        map_get(value, KIND)?;
        Some(Self::parse(value))
    }

    fn parse(value: &Value) -> Result<NdArray, CodecError> {
        let bad = |field, expected| CodecError::BadField {
            kind: KIND,
            field,
            expected,
        };
        let data = match map_get(value, "data") {
            Some(Value::Binary(b)) => b.clone(),
            _ => return Err(bad("data", "binary")),
        };
        let dtype = dtype_field(value).ok_or_else(|| bad("dtype", "a string"))?;
        let shape = map_get(value, "shape")
            .and_then(Value::as_array)
            .and_then(|dims| {
                dims.iter()
                    .map(|d| d.as_u64().and_then(|d| usize::try_from(d).ok()))
                    .collect::<Option<Vec<usize>>>()
            })
            .ok_or_else(|| bad("shape", "an array of non-negative integers"))?;
        NdArray::new(&dtype, shape, data)
    }

    fn check_len(&self) -> Result<(), CodecError> {
        let expected = self
            .shape
            .iter()
            .try_fold(self.itemsize()?, |acc, &d| acc.checked_mul(d));
        if expected != Some(self.data.len()) {
            return Err(CodecError::DataLength {
                shape: self.shape.clone(),
                dtype: self.dtype.clone(),
                expected: expected.unwrap_or(usize::MAX),
                actual: self.data.len(),
            });
        }
        Ok(())
    }
}

/// A binary map key, as openpi writes `b"..."`.
pub(super) fn key(name: &str) -> Value {
    Value::Binary(name.as_bytes().to_vec())
}

/// The `dtype` field of an `__ndarray__` or `__npgeneric__` map, as `str` or `bin`.
pub(super) fn dtype_field(value: &Value) -> Option<String> {
    let raw = map_get(value, "dtype")?;
    match raw {
        Value::String(_) | Value::Binary(_) => std::str::from_utf8(raw.as_slice()?)
            .ok()
            .map(str::to_string),
        _ => None,
    }
}

/// numpy's `itemsize` for a `dtype.str`: a byte-order character (`<`, `>`,
/// `|`, `=`), a kind letter and a count; `U` counts 4-byte code points.
fn itemsize(dtype: &str) -> Result<usize, CodecError> {
    let unknown = || CodecError::UnknownDtype {
        dtype: dtype.to_string(),
    };
    let mut chars = dtype.chars();
    let order = chars.next().ok_or_else(unknown)?;
    let kind = chars.next().ok_or_else(unknown)?;
    let count: usize = chars.as_str().parse().map_err(|_| unknown())?;
    if !matches!(order, '<' | '>' | '|' | '=') {
        return Err(unknown());
    }
    match kind {
        'b' | 'i' | 'u' | 'f' | 'S' | 'm' | 'M' => Ok(count),
        'U' => Ok(count * 4),
        _ => Err(unknown()),
    }
}
