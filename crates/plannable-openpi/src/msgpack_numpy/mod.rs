//! openpi's msgpack-numpy encoding (`openpi_client/msgpack_numpy.py`).
//!
//! Ordinary values are plain msgpack ([`rmpv::Value`]); a numpy array is a
//! 4-entry map with **binary** keys (see [`NdArray::to_value`]) and a numpy
//! scalar a 3-entry map (see [`NpScalar`]). [`pack`] and [`unpack`] turn a
//! [`Value`] into the bytes of one websocket frame and back.

mod error;
mod lookup;
mod ndarray;
mod scalar;

pub use error::CodecError;
pub use lookup::map_get;
pub use ndarray::NdArray;
pub use scalar::NpScalar;

use rmpv::Value;

/// Encodes `value` as msgpack, the way Python's `msgpack.packb` (≥ 1.0) does
/// for the equivalent object: floats as float64 (`0xcb`) when they are
/// [`Value::F64`], integers in their smallest form, strings as `str` and
/// [`Value::Binary`] as `bin`.
pub fn pack(value: &Value) -> Vec<u8> {
    let mut out = Vec::new();
    // Writing into a Vec cannot fail: its io::Write never returns an error.
    rmpv::encode::write_value(&mut out, value).expect("writing msgpack into a Vec cannot fail");
    out
}

/// Decodes one msgpack value that must fill `bytes` exactly; trailing bytes
/// are an error, as they are for Python's `msgpack.unpackb`.
///
/// One leniency Python lacks: rmpv reads the reserved marker `0xc1` as nil
/// where Python's msgpack refuses it.
pub fn unpack(bytes: &[u8]) -> Result<Value, CodecError> {
    let mut rest = bytes;
    let value = rmpv::decode::read_value(&mut rest).map_err(|e| CodecError::Msgpack {
        reason: e.to_string(),
    })?;
    if !rest.is_empty() {
        return Err(CodecError::TrailingBytes {
            used: bytes.len() - rest.len(),
            total: bytes.len(),
        });
    }
    Ok(value)
}

#[cfg(test)]
mod tests;
