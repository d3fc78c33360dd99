//! A numpy scalar (`np.generic`) as openpi's msgpack-numpy writes it.

use rmpv::Value;

use super::ndarray::{dtype_field, key};
use super::{map_get, CodecError};

const KIND: &str = "__npgeneric__";

/// A numpy scalar such as `np.bool_(True)` or `np.float32(0.5)`: its
/// `dtype.str` and its value as `obj.item()` gives it (a msgpack bool, int,
/// float64 or str).
///
/// On the wire it is `{b"__npgeneric__": true, b"data": value, b"dtype": str}`.
#[derive(Debug, Clone, PartialEq)]
pub struct NpScalar {
    /// numpy's `dtype.str`, e.g. `"|b1"`, `"<f4"`.
    pub dtype: String,
    /// The value, as a native msgpack value.
    pub value: Value,
}

impl NpScalar {
    /// The msgpack map openpi's `pack_array` writes for this scalar.
    pub fn to_value(&self) -> Value {
        Value::Map(vec![
            (key(KIND), Value::Boolean(true)),
            (key("data"), self.value.clone()),
            (key("dtype"), Value::String(self.dtype.as_str().into())),
        ])
    }

    /// `None` when `value` is not an `__npgeneric__` map, otherwise the
    /// scalar or why the map is malformed.
    pub fn from_value(value: &Value) -> Option<Result<NpScalar, CodecError>> {
        map_get(value, KIND)?;
        let bad = |field, expected| CodecError::BadField {
            kind: KIND,
            field,
            expected,
        };
        Some((|| {
            let data = map_get(value, "data").ok_or_else(|| bad("data", "present"))?;
            let dtype = dtype_field(value).ok_or_else(|| bad("dtype", "a string"))?;
            Ok(NpScalar {
                dtype,
                value: data.clone(),
            })
        })())
    }
}
