//! Feature standardisation with per-dimension mean/std of the training split
//! (PROTOCOL.md section 1): the cache's `stats.safetensors`, copied into every
//! checkpoint so that live encodings are standardised exactly as training was.

use std::path::{Path, PathBuf};

use plannable_data::latents::{LatentCache, LatentEpisode};
use tch::{Kind, Tensor};

/// Why a statistics file cannot standardise the latents at hand.
#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    /// The file is missing or not safetensors.
    #[error("{path}: cannot read the statistics ({reason})")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// libtorch's reason.
        reason: String,
    },
    /// A tensor is absent.
    #[error("{path} has no tensor `{name}`; is it a statistics file of `plannable encode`?")]
    Missing {
        /// The file.
        path: PathBuf,
        /// `mean` or `std`.
        name: &'static str,
    },
    /// A tensor has another size than the latents.
    #[error(
        "{path}: tensor `{name}` has {found} values, but the latents are {tokens} tokens x {dim}"
    )]
    Size {
        /// The file.
        path: PathBuf,
        /// `mean` or `std`.
        name: &'static str,
        /// Its number of values.
        found: usize,
        /// Tokens per latent state.
        tokens: usize,
        /// Width of a token.
        dim: usize,
    },
}

impl plannable_core::Classify for StatsError {
    fn is_input_error(&self) -> bool {
        true
    }
}

/// Per-dimension statistics of latent states with `tokens` tokens of width `dim`.
#[derive(Debug)]
pub struct Standardiser {
    mean: Tensor,
    std: Tensor,
}

impl Standardiser {
    /// No standardisation (mean 0, std 1) of states of `tokens` x `dim`: for
    /// a released model that reads its encoder's latents as they are.
    pub fn identity(tokens: usize, dim: usize) -> Standardiser {
        let shape = [tokens as i64, dim as i64];
        Standardiser {
            mean: Tensor::zeros(shape, (Kind::Float, tch::Device::Cpu)),
            std: Tensor::ones(shape, (Kind::Float, tch::Device::Cpu)),
        }
    }

    /// The statistics of a latent cache.
    pub fn of_cache(cache: &LatentCache) -> Standardiser {
        let (n, d) = (
            cache.manifest.tokens_per_state as i64,
            cache.manifest.dim as i64,
        );
        Standardiser {
            mean: Tensor::from_slice(&cache.mean).reshape([n, d]),
            std: Tensor::from_slice(&cache.std).reshape([n, d]),
        }
    }

    /// Reads a `stats.safetensors` (tensors `mean` and `std`) for states of
    /// `tokens` x `dim`; the error names the file and what was wrong.
    pub fn load(path: &Path, tokens: usize, dim: usize) -> Result<Standardiser, StatsError> {
        let tensors = Tensor::read_safetensors(path).map_err(|e| StatsError::Unreadable {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let get = |name: &'static str| {
            let t = tensors
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, t)| t.to_kind(Kind::Float))
                .ok_or_else(|| StatsError::Missing {
                    path: path.to_path_buf(),
                    name,
                })?;
            if t.numel() != tokens * dim {
                return Err(StatsError::Size {
                    path: path.to_path_buf(),
                    name,
                    found: t.numel(),
                    tokens,
                    dim,
                });
            }
            Ok(t.reshape([tokens as i64, dim as i64]))
        };
        Ok(Standardiser {
            mean: get("mean")?,
            std: get("std")?,
        })
    }

    /// `(z - mean) / std` for `z` of shape `[..., tokens, dim]`, on `z`'s device.
    pub fn apply(&self, z: &Tensor) -> Tensor {
        let device = z.device();
        (z.to_kind(Kind::Float) - self.mean.to_device(device)) / self.std.to_device(device)
    }

    /// One cached episode as tensors on the CPU: standardised latents
    /// `[S, tokens, dim]` and action blocks `[S - 1, block_dim]`.
    pub fn episode_tensors(&self, episode: &LatentEpisode) -> (Tensor, Tensor) {
        let s = episode.entry.states as i64;
        let (n, d) = (self.mean.size()[0], self.mean.size()[1]);
        let latents = self.apply(&Tensor::from_slice(&episode.latents).reshape([s, n, d]));
        let blocks = (episode.entry.states - 1) as i64;
        let width = if blocks > 0 {
            episode.actions.len() as i64 / blocks
        } else {
            0
        };
        let actions = Tensor::from_slice(&episode.actions).reshape([blocks, width]);
        (latents, actions)
    }
}
