//! Shared by the "parsers survive any bytes" property tests of every crate
//! that reads bytes from outside (included with `#[path]`): the case count,
//! arbitrary bytes, and edits of a valid file (flips, insertions, deletions,
//! overwrites, truncation). See docs/architecture.md, "Parsers of outside bytes".
#![allow(dead_code)]

use proptest::prelude::*;
use proptest::test_runner::Config as ProptestConfig;

/// Cases per parser when `PROPTEST_CASES` is not set; a longer run sets it
/// (`PROPTEST_CASES=200000 cargo test --release --test ...`).
pub const DEFAULT_CASES: u32 = 2000;

/// The property-test settings: [`DEFAULT_CASES`] cases unless
/// `PROPTEST_CASES` says otherwise, and no regression files written into
/// the source tree (a failure prints its minimal input; keep it as a named test).
pub fn config() -> ProptestConfig {
    let mut config = ProptestConfig::default();
    if std::env::var_os("PROPTEST_CASES").is_none() {
        config.cases = DEFAULT_CASES;
    }
    config.failure_persistence = None;
    config
}

/// A scratch folder for the files of the cases: in memory (`/dev/shm`)
/// where there is one, since writers' locks and appends are synced to disk.
pub fn scratch_dir() -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix("parsers-")
        .tempdir_in("/dev/shm")
        .or_else(|_| tempfile::tempdir())
        .expect("a scratch folder")
}

/// One edit of a byte string; positions are taken modulo its length.
#[derive(Clone, Debug)]
pub enum Edit {
    /// XOR the byte at a position with a non-zero mask.
    Flip(usize, u8),
    /// Insert a byte before a position.
    Insert(usize, u8),
    /// Delete the byte at a position.
    Delete(usize),
    /// Overwrite bytes from a position on.
    Overwrite(usize, Vec<u8>),
    /// Keep only the bytes before a position.
    Truncate(usize),
    /// Repeat a slice (start, length) in place.
    Repeat(usize, usize),
}

/// One to eight edits.
pub fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let edit = prop_oneof![
        4 => (any::<usize>(), 1..=255u8).prop_map(|(i, m)| Edit::Flip(i, m)),
        2 => (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
        2 => any::<usize>().prop_map(Edit::Delete),
        2 => (any::<usize>(), interesting_bytes()).prop_map(|(i, b)| Edit::Overwrite(i, b)),
        1 => any::<usize>().prop_map(Edit::Truncate),
        1 => (any::<usize>(), 1..64usize).prop_map(|(i, n)| Edit::Repeat(i, n)),
    ];
    proptest::collection::vec(edit, 1..8)
}

/// Bytes likely to matter to a parser: little-endian huge lengths, digits,
/// JSON punctuation, or anything.
fn interesting_bytes() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        Just(u32::MAX.to_le_bytes().to_vec()),
        Just(u64::MAX.to_le_bytes().to_vec()),
        Just((1u64 << 40).to_le_bytes().to_vec()),
        Just(b"99999999999999999999".to_vec()),
        Just(b"-1".to_vec()),
        Just(b"{\"\":".to_vec()),
        Just(b"[[[[[[[[".to_vec()),
        Just(b"\"\\ud800\"".to_vec()),
        Just(vec![0xff, 0xfe, 0x00]),
        proptest::collection::vec(any::<u8>(), 1..16),
    ]
}

/// `bytes` with `edits` applied in order.
pub fn apply(bytes: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    for edit in edits {
        let at = |i: usize, len: usize| if len == 0 { 0 } else { i % len };
        match edit {
            Edit::Flip(i, m) => {
                if !out.is_empty() {
                    let i = at(*i, out.len());
                    out[i] ^= m;
                }
            }
            Edit::Insert(i, b) => {
                let i = at(*i, out.len() + 1);
                out.insert(i, *b);
            }
            Edit::Delete(i) => {
                if !out.is_empty() {
                    let i = at(*i, out.len());
                    out.remove(i);
                }
            }
            Edit::Overwrite(i, b) => {
                let i = at(*i, out.len() + 1);
                for (k, byte) in b.iter().enumerate() {
                    match out.get_mut(i + k) {
                        Some(slot) => *slot = *byte,
                        None => out.push(*byte),
                    }
                }
            }
            Edit::Truncate(i) => {
                let i = at(*i, out.len() + 1);
                out.truncate(i);
            }
            Edit::Repeat(i, n) => {
                if !out.is_empty() {
                    let start = at(*i, out.len());
                    let end = (start + n).min(out.len());
                    let slice = out[start..end].to_vec();
                    out.splice(start..start, slice);
                }
            }
        }
    }
    out
}

/// Arbitrary bytes (up to `max` long).
pub fn any_bytes(max: usize) -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(any::<u8>(), 0..max)
}

/// Bytes from outside, around a valid example: anything, the example
/// truncated anywhere, or the example with a few edits.
pub fn around(valid: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    let truncated = valid.clone();
    let edited = valid;
    prop_oneof![
        1 => any_bytes(512),
        1 => any::<usize>().prop_map(move |i| {
            let cut = i % (truncated.len() + 1);
            truncated[..cut].to_vec()
        }),
        4 => edits().prop_map(move |e| apply(&edited, &e)),
    ]
}
