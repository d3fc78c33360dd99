//! Deterministic random streams: every random draw in plannable comes from a
//! generator built here from an explicit seed and a label, never from a global
//! RNG, so the same command with the same seed gives the same bytes.

use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sha2::{Digest, Sha256};

/// A seed derived from a base seed and a list of labels (e.g. the stream's
/// purpose, the task and the episode), stable across platforms and versions.
pub fn derive_seed(base: u64, labels: &[&str]) -> u64 {
    let mut h = Sha256::new();
    h.update(base.to_le_bytes());
    for l in labels {
        h.update((l.len() as u64).to_le_bytes());
        h.update(l.as_bytes());
    }
    u64::from_le_bytes(h.finalize()[..8].try_into().expect("8 bytes"))
}

/// A generator for the stream named by `labels` under `base`.
pub fn rng_for(base: u64, labels: &[&str]) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive_seed(base, labels))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_stable_and_distinct() {
        assert_eq!(derive_seed(0, &["a", "b"]), derive_seed(0, &["a", "b"]));
        assert_ne!(derive_seed(0, &["a", "b"]), derive_seed(1, &["a", "b"]));
        // Length-prefixing keeps ("ab", "") apart from ("a", "b").
        assert_ne!(derive_seed(0, &["ab", ""]), derive_seed(0, &["a", "b"]));
        let x: f64 = rng_for(7, &["x"]).random();
        let y: f64 = rng_for(7, &["x"]).random();
        assert_eq!(x, y);
    }
}
