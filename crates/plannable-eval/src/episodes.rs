//! The expert episodes a diagnostic measures at: the successful expert
//! episodes of the evaluated cache, standardised for one model.

use plannable_core::protocol::EPISODE_BLOCKS;
use plannable_data::latents::LatentCache;
use plannable_model::Standardiser;
use tch::Tensor;

use crate::error::DiagError;

/// One successful expert episode of the evaluated cache, standardised for
/// one model: latents `[S, N, D]`, action blocks `[S - 1, 8]` and the
/// low-dimensional state `[S, 7]` (hand, gripper, object).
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
    /// Low-dimensional states, row-major `[S, 7]`.
    pub state: Vec<f32>,
}

impl ExpertEpisode {
    /// Control steps (action blocks) `n`; the episode has `n + 1` states.
    pub fn blocks(&self) -> usize {
        self.actions.size()[0] as usize
    }
}

/// The successful expert episodes of `cache` (all splits), standardised with
/// `standardiser`. An episode whose success is not recorded counts as
/// successful only if it ended before the 100-control-step limit (episodes
/// end at success). Refuses a cache without one.
pub fn expert_episodes(
    cache: &LatentCache,
    standardiser: &Standardiser,
) -> Result<Vec<ExpertEpisode>, DiagError> {
    let mut episodes = Vec::new();
    for entry in &cache.index {
        if entry.mode != "expert" {
            continue;
        }
        let succeeded = entry.success.unwrap_or(entry.states <= EPISODE_BLOCKS);
        if !succeeded {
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
