//! Imagining many windows of one episode when each window needs its own
//! rollout horizon: windows of the same horizon share rollout batches
//! ([`Imaginer::imagine_windows`]), at most `max_windows` per batch.

use std::collections::BTreeMap;

use tch::Tensor;

use crate::episodes::ExpertEpisode;
use crate::imagine::Imaginer;

/// One window to imagine: its start block and rollout horizon.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    /// The start block `t` (the history ends at state `t`).
    pub start: usize,
    /// The rollout horizon `K`.
    pub horizon: usize,
}

/// The imagined futures `[B, K, N, D]` of every window, in the order given;
/// `blocks_of(window)` gives its `B` (= `candidates`) sequences of `K`
/// blocks, candidate-major.
pub fn imagine_windows_by_horizon(
    model: &impl Imaginer,
    episode: &ExpertEpisode,
    windows: &[Window],
    candidates: usize,
    max_windows: usize,
    mut blocks_of: impl FnMut(Window) -> Vec<f32>,
) -> Vec<Tensor> {
    let mut by_horizon: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (i, w) in windows.iter().enumerate() {
        by_horizon.entry(w.horizon).or_default().push(i);
    }
    let mut out: Vec<Option<Tensor>> = windows.iter().map(|_| None).collect();
    for (k, indices) in by_horizon {
        for batch in indices.chunks(max_windows.max(1)) {
            let starts: Vec<usize> = batch.iter().map(|&i| windows[i].start).collect();
            let blocks: Vec<f32> = batch.iter().flat_map(|&i| blocks_of(windows[i])).collect();
            let tensor = Tensor::from_slice(&blocks).reshape([
                batch.len() as i64,
                candidates as i64,
                k as i64,
                episode.block_dim() as i64,
            ]);
            let imagined = model.imagine_windows(episode, &starts, &tensor);
            for (w, &i) in batch.iter().enumerate() {
                out[i] = Some(imagined.get(w as i64));
            }
        }
    }
    out.into_iter()
        .map(|t| t.expect("every window imagined"))
        .collect()
}

/// The recorded blocks `start .. start + horizon - 1` of `episode`, flattened.
pub fn recorded_blocks(episode: &ExpertEpisode, window: Window) -> Vec<f32> {
    Vec::try_from(
        episode
            .actions
            .narrow(0, window.start as i64, window.horizon as i64)
            .reshape([-1])
            .to_kind(tch::Kind::Float),
    )
    .expect("f32 blocks")
}
