//! How a diagnostic asks a model for futures: the [`Imaginer`] trait (an
//! oracle stands in for a model in tests) and its implementation for a
//! [`MeasuredModel`], which rolls every window of an episode out in one
//! batch from the real history before each window.

use plannable_model::Standardiser;
use tch::Tensor;

use plannable_data::latents::LatentCache;

use crate::episodes::{expert_episodes, ExpertEpisode};
use crate::error::DiagError;
use crate::measured::{MeasuredModel, ModelInfo};

/// Imagines the futures of candidate block sequences from a window.
pub trait Imaginer {
    /// `candidates` `[B, K, 8]` from the window at block `start` of
    /// `episode` (history: the real states `start - H + 1 ..= start` and the
    /// blocks between them); returns `[B, K, N, D]`.
    fn imagine(&self, episode: &ExpertEpisode, start: usize, candidates: &Tensor) -> Tensor;

    /// [`Imaginer::imagine`] for several windows of one episode at once:
    /// `candidates` `[W, B, K, 8]` for the windows at `starts` (`W` of them);
    /// returns `[W, B, K, N, D]`. By default one window after the other;
    /// a predictor runs them as one batch.
    fn imagine_windows(
        &self,
        episode: &ExpertEpisode,
        starts: &[usize],
        candidates: &Tensor,
    ) -> Tensor {
        let each: Vec<Tensor> = starts
            .iter()
            .enumerate()
            .map(|(w, &t)| self.imagine(episode, t, &candidates.get(w as i64)))
            .collect();
        Tensor::stack(&each, 0)
    }

    /// The history length `H` in states.
    fn history(&self) -> usize;

    /// The demonstrations of `cache` as this model reads them: standardised
    /// with [`Imaginer::standardiser`], actions in the model's own action
    /// space (by default the recorded blocks).
    fn demonstrations(&self, cache: &LatentCache) -> Result<Vec<ExpertEpisode>, DiagError> {
        expert_episodes(cache, self.standardiser())
    }

    /// What the results say about the model.
    fn info(&self) -> &ModelInfo;

    /// The statistics the model's latents are standardised with.
    fn standardiser(&self) -> &Standardiser;
}

impl Imaginer for MeasuredModel {
    fn imagine(&self, episode: &ExpertEpisode, start: usize, candidates: &Tensor) -> Tensor {
        self.imagine_windows(episode, &[start], &candidates.unsqueeze(0))
            .squeeze_dim(0)
    }

    /// All windows' candidates in one rollout batch: each window's history
    /// repeated for its `B` candidates.
    fn imagine_windows(
        &self,
        episode: &ExpertEpisode,
        starts: &[usize],
        candidates: &Tensor,
    ) -> Tensor {
        let predictor = self.predictor();
        let h = predictor.config().history as i64;
        let device = predictor.device();
        let size = candidates.size();
        let (w, b, k) = (size[0], size[1], size[2]);
        let history = |t: &Tensor, len: i64| {
            let windows: Vec<Tensor> = starts
                .iter()
                .map(|&s| t.narrow(0, s as i64 - h + 1, len))
                .collect();
            Tensor::stack(&windows, 0)
                .repeat_interleave_self_int(b, 0, None::<i64>)
                .to_device(device)
        };
        let latents = history(&episode.latents, h);
        let actions = history(&episode.actions, h - 1);
        let flat = candidates.reshape([w * b, k, -1]).to_device(device);
        let imagined = tch::no_grad(|| predictor.rollout(&latents, &actions, &flat));
        let rest = imagined.size()[2..].to_vec();
        imagined.reshape([&[w, b, k][..], &rest].concat())
    }

    fn history(&self) -> usize {
        self.predictor().config().history
    }

    fn info(&self) -> &ModelInfo {
        &self.info
    }

    fn standardiser(&self) -> &Standardiser {
        &self.standardiser
    }
}
