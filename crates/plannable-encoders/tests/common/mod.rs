//! Helpers shared by the fixture-based tests (see make_fixtures.py).

#![allow(dead_code)] // each test binary uses a different subset

use std::collections::HashMap;
use std::path::PathBuf;
use tch::{Kind, Tensor};

/// `tests/fixtures/NAME`.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// The tensors of a fixture safetensors file by name.
pub fn tensors(name: &str) -> HashMap<String, Tensor> {
    let path = fixture(name);
    Tensor::read_safetensors(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .collect()
}

/// The seed make_fixtures.py's `synthetic_histories` uses by default.
pub const HISTORY_SEED: u64 = 7;

/// `uint8 [batch, frames, size, size, 3]` noise: make_fixtures.py's
/// `synthetic_histories`, a 32-bit integer hash of the flat index.
pub fn synthetic_histories(batch: i64, seed: u64, frames: i64, size: i64) -> Tensor {
    const M: u64 = 0xFFFF_FFFF;
    let n = (batch * frames * size * size * 3) as u64;
    let bytes: Vec<u8> = (0..n)
        .map(|i| {
            let mut h = i.wrapping_add(seed.wrapping_mul(0x9E37_79B9)) & M;
            h = h.wrapping_mul(2_654_435_761) & M;
            h ^= h >> 15;
            h = h.wrapping_mul(2_246_822_519) & M;
            h ^= h >> 13;
            (h & 0xFF) as u8
        })
        .collect();
    Tensor::from_slice(&bytes).view([batch, frames, size, size, 3])
}

/// The largest absolute difference of two tensors of the same shape.
pub fn max_abs(got: &Tensor, want: &Tensor) -> f64 {
    assert_eq!(got.size(), want.size(), "shapes differ");
    (got.to_kind(Kind::Double) - want.to_kind(Kind::Double))
        .abs()
        .max()
        .double_value(&[])
}

/// A copy of fixture folder `name` in a temporary directory, with `edit`
/// applied to its tensors (by name) and to its config.json text.
pub fn edited_copy(
    name: &str,
    edit_tensors: impl FnOnce(&mut Vec<(String, Tensor)>),
    edit_config: impl FnOnce(String) -> String,
) -> tempfile::TempDir {
    let src = fixture(name);
    let dir = tempfile::tempdir().unwrap();
    let mut weights = Tensor::read_safetensors(src.join("model.safetensors")).unwrap();
    edit_tensors(&mut weights);
    Tensor::write_safetensors(&weights, dir.path().join("model.safetensors")).unwrap();
    let config = std::fs::read_to_string(src.join("config.json")).unwrap();
    std::fs::write(dir.path().join("config.json"), edit_config(config)).unwrap();
    dir
}
