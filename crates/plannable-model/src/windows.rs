//! Training windows cut from the episodes of one split of a latent cache.
//!
//! A window is `history` real states `z_{t-H+1..=t}` with the `H - 1` action
//! blocks between them, then the `h_train` blocks `a_t..a_{t+K-1}` taken from
//! `z_t` onwards and the `h_train` target states `z_{t+1..=t+K}`. Windows start
//! once the history is full (`t >= history - 1`; the episode's first states
//! are never predicted from a padded history), stay inside one episode, and
//! every window of an episode is taken (stride 1). Latents are standardised
//! with the cache's per-dimension training mean and std.
//!
//! The episodes of the split are held in memory as f32 tensors on the CPU
//! (`states x tokens x dim` floats each); batches are gathered from them and
//! moved to the training device.

use plannable_data::latents::{LatentCache, LatentError, Split};
use tch::{Device, Kind, Tensor};

use crate::standardise::Standardiser;

/// One episode's standardised latents `[S, N, D]` and action blocks `[S - 1, 8]`.
#[derive(Debug)]
struct EpisodeTensors {
    latents: Tensor,
    actions: Tensor,
}

/// A batch of windows, every tensor on the training device.
#[derive(Debug)]
pub struct WindowBatch {
    /// The history states `z_{t-H+1..=t}`, `[B, H, N, D]`.
    pub history_latents: Tensor,
    /// The blocks between the history states, `[B, H - 1, 8]`.
    pub history_actions: Tensor,
    /// The blocks `a_t..a_{t+K-1}`, `[B, K, 8]`.
    pub future_actions: Tensor,
    /// The target states `z_{t+1..=t+K}`, `[B, K, N, D]`.
    pub targets: Tensor,
}

/// Every window of one split.
#[derive(Debug)]
pub struct Windows {
    episodes: Vec<EpisodeTensors>,
    /// `(episode, first history state)` per window.
    starts: Vec<(usize, i64)>,
    history: i64,
    h_train: i64,
    longest_episode: usize,
}

impl Windows {
    /// Reads the episodes of `split` from `cache` and cuts their windows of
    /// `history` states plus `h_train` future states.
    pub fn load(
        cache: &LatentCache,
        split: Split,
        history: usize,
        h_train: usize,
    ) -> Result<Windows, LatentError> {
        let standardiser = Standardiser::of_cache(cache);
        let span = history + h_train;
        let mut episodes = Vec::new();
        let mut starts = Vec::new();
        let mut longest_episode = 0;
        for entry in cache.index.iter().filter(|e| e.split == split) {
            longest_episode = longest_episode.max(entry.states);
            if entry.states < span {
                continue;
            }
            let (latents, actions) = standardiser.episode_tensors(&cache.read_episode(entry)?);
            let index = episodes.len();
            starts.extend((0..=(entry.states - span) as i64).map(|start| (index, start)));
            episodes.push(EpisodeTensors { latents, actions });
        }
        Ok(Windows {
            episodes,
            starts,
            history: history as i64,
            h_train: h_train as i64,
            longest_episode,
        })
    }

    /// The number of windows.
    pub fn len(&self) -> usize {
        self.starts.len()
    }

    /// Whether the split yields no window.
    pub fn is_empty(&self) -> bool {
        self.starts.is_empty()
    }

    /// The most states any episode of the split has (0 for an empty split).
    pub fn longest_episode(&self) -> usize {
        self.longest_episode
    }

    /// Gathers the windows at `indices` (into `0..len()`) onto `device`.
    ///
    /// # Panics
    /// If an index is out of range.
    pub fn batch(&self, indices: &[usize], device: Device) -> WindowBatch {
        let (h, k) = (self.history, self.h_train);
        let mut parts: [Vec<Tensor>; 4] = Default::default();
        for &i in indices {
            let (episode, start) = self.starts[i];
            let ep = &self.episodes[episode];
            parts[0].push(ep.latents.narrow(0, start, h));
            parts[1].push(ep.actions.narrow(0, start, h - 1));
            parts[2].push(ep.actions.narrow(0, start + h - 1, k));
            parts[3].push(ep.latents.narrow(0, start + h, k));
        }
        let [history_latents, history_actions, future_actions, targets] =
            parts.map(|p| Tensor::stack(&p, 0).to_kind(Kind::Float).to_device(device));
        WindowBatch {
            history_latents,
            history_actions,
            future_actions,
            targets,
        }
    }
}
