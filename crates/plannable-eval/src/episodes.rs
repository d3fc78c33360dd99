//! The expert episodes a diagnostic measures at: the successful expert
//! episodes of the evaluated cache, standardised for one model.

use plannable_core::protocol::EPISODE_BLOCKS;
use plannable_data::latents::{EpisodeEntry, LatentCache, Split};
use plannable_model::Standardiser;
use plannable_results::diagnostics::range::Demonstrations;
use tch::Tensor;

use crate::error::DiagError;

/// One demonstration of the evaluated cache (a successful expert episode,
/// or any episode of a dataset without success labels), standardised for
/// one model: latents `[S, N, D]`, action blocks `[S - 1, block_dim]` and
/// the low-dimensional state `[S, state_dim]` (for Meta-World: hand,
/// gripper, object).
#[derive(Debug)]
pub struct ExpertEpisode {
    /// The task.
    pub task: String,
    /// The dataset's episode index.
    pub episode_index: u64,
    /// Latent states, standardised.
    pub latents: Tensor,
    /// Action blocks.
    pub actions: Tensor,
    /// Low-dimensional states, row-major `[S, state_dim]`.
    pub state: Vec<f32>,
    /// Whether the episode is in the training split.
    pub split: Split,
}

impl ExpertEpisode {
    /// Control steps (action blocks) `n`; the episode has `n + 1` states.
    pub fn blocks(&self) -> usize {
        self.actions.size()[0] as usize
    }

    /// Values in one action block.
    pub fn block_dim(&self) -> usize {
        self.actions.size()[1] as usize
    }
}

/// Which episodes of `cache` the diagnostics measure: the successful expert
/// episodes, or, where the dataset records no success (real-robot
/// demonstrations), every episode.
pub fn demonstrations(cache: &LatentCache) -> Demonstrations {
    if cache.manifest.success_labels {
        Demonstrations::SuccessfulExperts
    } else {
        Demonstrations::AllNoSuccessFilter
    }
}

/// Whether `entry` is a demonstration the diagnostics measure (see
/// [`demonstrations`]). An expert episode whose success is not recorded
/// counts as successful only if it ended before the 100-control-step limit
/// (episodes end at success).
fn is_demonstration(entry: &EpisodeEntry, which: &Demonstrations) -> bool {
    match which {
        Demonstrations::AllNoSuccessFilter => true,
        Demonstrations::SuccessfulExperts => {
            entry.mode == "expert" && entry.success.unwrap_or(entry.states <= EPISODE_BLOCKS)
        }
    }
}

/// The demonstrations of `cache` (all splits; see [`demonstrations`]),
/// standardised with `standardiser`. Refuses a cache without one.
pub fn expert_episodes(
    cache: &LatentCache,
    standardiser: &Standardiser,
) -> Result<Vec<ExpertEpisode>, DiagError> {
    let which = demonstrations(cache);
    let mut episodes = Vec::new();
    for entry in &cache.index {
        if !is_demonstration(entry, &which) {
            continue;
        }
        let ep = cache.read_episode(entry)?;
        let (latents, actions) = standardiser.episode_tensors(&ep);
        episodes.push(ExpertEpisode {
            task: entry.task.clone(),
            episode_index: entry.episode_index,
            latents,
            actions,
            state: ep.state,
            split: entry.split,
        });
    }
    if episodes.is_empty() {
        return Err(DiagError::Input(format!(
            "{}: the latent cache has no successful expert episode; \
             collect expert episodes (mode expert) and encode them",
            cache.dir.display()
        )));
    }
    Ok(episodes)
}
