//! The worker protocol's wire format: length-prefixed msgpack frames and raw
//! little-endian arrays (`docs/worker-protocol.md`).

use serde::{Deserialize, Serialize};
use std::io::{self, Read, Write};

/// The protocol version this build speaks; the worker announces its own in `hello`.
pub const PROTOCOL_VERSION: u32 = 1;

/// Largest frame accepted from a worker (a 200-frame 256x256 render is ~40 MB).
const MAX_FRAME_BYTES: usize = 1 << 30;

/// Writes one frame: a little-endian u32 length and the payload.
pub fn write_frame(w: &mut impl Write, payload: &[u8]) -> io::Result<()> {
    let len = u32::try_from(payload.len())
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "frame over 4 GiB"))?;
    w.write_all(&len.to_le_bytes())?;
    w.write_all(payload)?;
    w.flush()
}

/// Reads one frame's payload; `UnexpectedEof` when the peer has gone.
pub fn read_frame(r: &mut impl Read) -> io::Result<Vec<u8>> {
    let mut header = [0u8; 4];
    r.read_exact(&mut header)?;
    let len = u32::from_le_bytes(header) as usize;
    if len > MAX_FRAME_BYTES {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("frame of {len} bytes announced, more than the {MAX_FRAME_BYTES}-byte limit"),
        ));
    }
    // Memory grows with the bytes that arrive, not with the length announced:
    // a worker that announces 1 GiB and sends 10 bytes costs 10 bytes.
    let mut payload = Vec::with_capacity(len.min(INITIAL_FRAME_CAPACITY));
    let read = r.take(len as u64).read_to_end(&mut payload)?;
    if read < len {
        return Err(io::Error::new(
            io::ErrorKind::UnexpectedEof,
            format!("frame of {len} bytes announced, the worker's output ended after {read}"),
        ));
    }
    Ok(payload)
}

/// The most a frame's buffer reserves before its bytes arrive.
const INITIAL_FRAME_CAPACITY: usize = 1 << 20;

/// An n-dimensional array on the wire: dtype `f4`, `f8` or `u1`, a shape, and
/// the raw C-order little-endian bytes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NdArray {
    /// `f4` (float32), `f8` (float64) or `u1` (uint8).
    pub dtype: String,
    /// The extent of each axis.
    pub shape: Vec<usize>,
    /// `prod(shape) * itemsize` bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

impl NdArray {
    /// A float32 array of the given shape; `values.len()` must equal its size.
    pub fn from_f32(shape: Vec<usize>, values: &[f32]) -> NdArray {
        debug_assert_eq!(shape.iter().product::<usize>(), values.len());
        let data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        NdArray {
            dtype: "f4".into(),
            shape,
            data,
        }
    }

    /// The number of elements the shape promises (`usize::MAX` for a shape
    /// whose product overflows, which no data matches).
    pub fn len(&self) -> usize {
        if self.shape.contains(&0) {
            return 0;
        }
        self.shape
            .iter()
            .try_fold(1usize, |n, &d| n.checked_mul(d))
            .unwrap_or(usize::MAX)
    }

    /// Whether the array has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Checks dtype and byte count, naming `field` in the error.
    fn check(&self, field: &str, dtype: &str, itemsize: usize) -> Result<(), String> {
        if self.dtype != dtype {
            return Err(format!(
                "field `{field}` has dtype {}, expected {dtype}",
                self.dtype
            ));
        }
        let expected = self.len().checked_mul(itemsize);
        if Some(self.data.len()) != expected {
            return Err(format!(
                "field `{field}` of shape {:?} carries {} bytes, expected {}",
                self.shape,
                self.data.len(),
                expected.map_or_else(|| "more than fit in memory".into(), |n| n.to_string())
            ));
        }
        Ok(())
    }

    /// Checks that the shape is exactly `expected`, naming `field` in the error.
    pub fn expect_shape(&self, field: &str, expected: &[usize]) -> Result<(), String> {
        if self.shape != expected {
            return Err(format!(
                "field `{field}` has shape {:?}, expected {expected:?}",
                self.shape
            ));
        }
        Ok(())
    }

    /// The values of a float64 array.
    pub fn to_f64(&self, field: &str) -> Result<Vec<f64>, String> {
        self.values(field, "f8", f64::from_le_bytes)
    }

    /// The values of a float32 array.
    pub fn to_f32(&self, field: &str) -> Result<Vec<f32>, String> {
        self.values(field, "f4", f32::from_le_bytes)
    }

    /// The values of an array of `dtype`, `N` little-endian bytes each.
    fn values<T, const N: usize>(
        &self,
        field: &str,
        dtype: &str,
        from_le_bytes: fn([u8; N]) -> T,
    ) -> Result<Vec<T>, String> {
        self.check(field, dtype, N)?;
        Ok(self
            .data
            .chunks_exact(N)
            .map(|c| from_le_bytes(c.try_into().expect("chunks of N bytes")))
            .collect())
    }

    /// The bytes of a uint8 array.
    pub fn into_u8(self, field: &str) -> Result<Vec<u8>, String> {
        self.check(field, "u1", 1)?;
        Ok(self.data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip() {
        let mut buf = Vec::new();
        write_frame(&mut buf, b"hello").unwrap();
        write_frame(&mut buf, b"").unwrap();
        assert_eq!(&buf[..4], &5u32.to_le_bytes());
        let mut r = buf.as_slice();
        assert_eq!(read_frame(&mut r).unwrap(), b"hello");
        assert_eq!(read_frame(&mut r).unwrap(), b"");
        assert_eq!(
            read_frame(&mut r).unwrap_err().kind(),
            io::ErrorKind::UnexpectedEof
        );
    }

    #[test]
    fn truncated_frame_is_eof() {
        let mut buf = Vec::new();
        write_frame(&mut buf, b"hello").unwrap();
        buf.truncate(7);
        let err = read_frame(&mut buf.as_slice()).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::UnexpectedEof);
    }

    #[test]
    fn arrays_check_dtype_and_size() {
        let a = NdArray::from_f32(vec![2, 2], &[1.0, 2.0, 3.0, -4.5]);
        assert_eq!(a.to_f32("a").unwrap(), vec![1.0, 2.0, 3.0, -4.5]);
        assert!(a.to_f64("a").unwrap_err().contains("dtype f4, expected f8"));
        let short = NdArray {
            dtype: "f8".into(),
            shape: vec![3],
            data: vec![0; 16],
        };
        assert!(short.to_f64("obs").unwrap_err().contains("expected 24"));
        assert!(a.expect_shape("a", &[4]).is_err());
    }

    #[test]
    fn arrays_encode_as_msgpack_bin() {
        let a = NdArray::from_f32(vec![1], &[1.0]);
        let bytes = rmp_serde::to_vec_named(&a).unwrap();
        let back: NdArray = rmp_serde::from_slice(&bytes).unwrap();
        assert_eq!(a, back);
        // 0xc4 = msgpack bin 8: the data travels as raw bytes, not an int array.
        assert!(bytes.windows(2).any(|w| w == [0xc4, 4]));
    }
}
