//! The decoder's fitting rows (PROTOCOL.md section 4, "Prediction error"):
//! states of the training split only (expert and random episodes alike),
//! each a latent state with the object position it shows; at most
//! `max_rows` of them, drawn without replacement from a stream named by the
//! seed, so the same cache and seed give the same rows.

use plannable_core::protocol::STATE_DIM;
use plannable_core::seeding::rng_for;
use plannable_data::latents::{LatentCache, Split};
use tch::{Kind, Tensor};

use crate::error::DiagError;

/// Where the object position sits in the 7-d state (hand xyz, gripper, object xyz).
pub const OBJECT: std::ops::Range<usize> = 4..7;

/// The object position (metres) at state `s` of a row-major `[S, 7]` state.
pub fn object_position(state: &[f32], s: usize) -> [f64; 3] {
    let row = &state[s * STATE_DIM..(s + 1) * STATE_DIM];
    [
        row[OBJECT.start],
        row[OBJECT.start + 1],
        row[OBJECT.start + 2],
    ]
    .map(f64::from)
}

/// The sampled training states: raw latents and object positions.
#[derive(Debug)]
pub struct TrainingRows {
    /// Raw (not standardised) latents `[R, N, D]`, f32.
    pub latents: Tensor,
    /// Object positions `[R, 3]` in metres, f64.
    pub positions: Tensor,
    /// How many training states there were to draw from.
    pub available: usize,
}

impl TrainingRows {
    /// The number of rows drawn.
    pub fn count(&self) -> usize {
        self.latents.size()[0] as usize
    }

    /// The mean object position of the rows (the predict-the-mean baseline).
    pub fn mean_position(&self) -> [f64; 3] {
        let mean: Vec<f64> =
            Vec::try_from(self.positions.mean_dim(0, false, Kind::Double)).expect("f64 mean");
        [mean[0], mean[1], mean[2]]
    }
}

/// Draws at most `max_rows` states of the training split of `cache`.
pub fn training_rows(
    cache: &LatentCache,
    max_rows: usize,
    seed: u64,
) -> Result<TrainingRows, DiagError> {
    let entries: Vec<_> = cache
        .index
        .iter()
        .filter(|e| e.split == Split::Train)
        .collect();
    let available: usize = entries.iter().map(|e| e.states).sum();
    if available == 0 {
        return Err(DiagError::NoTrainingState {
            cache: cache.dir.clone(),
        });
    }
    let mut chosen: Vec<usize> = if available > max_rows {
        let mut rng = rng_for(seed, &["probe-decoder-rows"]);
        rand::seq::index::sample(&mut rng, available, max_rows).into_vec()
    } else {
        (0..available).collect()
    };
    chosen.sort_unstable();
    let (n, d) = (cache.manifest.tokens_per_state, cache.manifest.dim);
    let width = n * d;
    let mut latents: Vec<f32> = Vec::with_capacity(chosen.len() * width);
    let mut positions: Vec<f64> = Vec::with_capacity(chosen.len() * 3);
    let (mut next, mut first) = (0usize, 0usize);
    for entry in entries {
        let last = first + entry.states;
        if chosen.get(next).is_some_and(|&i| i < last) {
            let ep = cache.read_episode(entry)?;
            while let Some(&i) = chosen.get(next).filter(|&&i| i < last) {
                let s = i - first;
                latents.extend_from_slice(&ep.latents[s * width..(s + 1) * width]);
                positions.extend(object_position(&ep.state, s));
                next += 1;
            }
        }
        first = last;
    }
    let rows = chosen.len() as i64;
    Ok(TrainingRows {
        latents: Tensor::from_slice(&latents).reshape([rows, n as i64, d as i64]),
        positions: Tensor::from_slice(&positions).reshape([rows, 3]),
        available,
    })
}
