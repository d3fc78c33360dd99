//! The one error type of the msgpack-numpy codec.

/// Why bytes or a [`rmpv::Value`] are not the msgpack-numpy that was expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CodecError {
    /// The bytes are not one well-formed msgpack value.
    #[error("the bytes are not valid msgpack ({reason})")]
    Msgpack {
        /// What the msgpack decoder reported.
        reason: String,
    },
    /// A complete msgpack value was followed by more bytes.
    #[error("the msgpack value ends at byte {used} but the buffer holds {total} bytes; expected exactly one value")]
    TrailingBytes {
        /// Bytes the value used.
        used: usize,
        /// Bytes in the buffer.
        total: usize,
    },
    /// A `__ndarray__` or `__npgeneric__` map lacks a field or has one of the wrong type.
    #[error("the {kind} map's {field:?} field is missing or is not {expected}")]
    BadField {
        /// `"__ndarray__"` or `"__npgeneric__"`.
        kind: &'static str,
        /// The field's name.
        field: &'static str,
        /// What the field should hold.
        expected: &'static str,
    },
    /// The dtype string is not a numpy `dtype.str` this crate can size.
    #[error("the dtype {dtype:?} is not a supported numpy dtype string; expected one like \"<f4\", \"<f8\", \"|u1\", \"|b1\" or \"<i8\"")]
    UnknownDtype {
        /// The dtype as received.
        dtype: String,
    },
    /// The array's dtype is not one of those a reader accepts.
    #[error("the array has dtype {dtype:?} where {expected} was expected")]
    WrongDtype {
        /// The dtype as received.
        dtype: String,
        /// The dtypes the reader accepts.
        expected: &'static str,
    },
    /// The data length disagrees with `prod(shape) * itemsize`.
    #[error("the array data holds {actual} bytes where shape {shape:?} of dtype {dtype:?} needs {expected}")]
    DataLength {
        /// The array's shape.
        shape: Vec<usize>,
        /// The array's dtype.
        dtype: String,
        /// `prod(shape) * itemsize`.
        expected: usize,
        /// The bytes present.
        actual: usize,
    },
}
