//! Synthetic latent caches for tests and examples of the stages that read
//! latents (the diagnostics, the CLI): no simulator, no encoder. Latents are
//! seeded random walks; action blocks uniform in [-1, 1]. Nothing here is a
//! measurement.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::latents::{
    CacheManifest, EpisodeEntry, LatentCache, LatentCacheWriter, LatentDtype, LatentEpisode,
    LatentError, Split,
};
use plannable_core::protocol::{BLOCK_DIM, ENV_STEPS_PER_BLOCK, HISTORY_FRAMES, STATE_DIM};

/// The manifest of a synthetic cache of `tokens` x `dim` latents (the
/// encoder is named `synthetic`, not pretrained, stored as f32).
pub fn synthetic_manifest(tokens: usize, dim: usize) -> CacheManifest {
    CacheManifest {
        encoder: "synthetic".into(),
        pretrained: false,
        weights_sha256: None,
        tokens: if tokens == 1 {
            "pooled".into()
        } else {
            format!("{tokens} tokens")
        },
        tokens_per_state: tokens,
        dim,
        dtype: LatentDtype::F32,
        dataset: "/synthetic".into(),
        dataset_sha256: "0".into(),
        preprocessing: "none".into(),
        env_steps_per_state: ENV_STEPS_PER_BLOCK,
        action_dim: plannable_core::protocol::ACTION_DIM,
        state_dim: STATE_DIM,
        success_labels: true,
        history_frames: HISTORY_FRAMES,
        plannable_version: env!("CARGO_PKG_VERSION").into(),
    }
}

/// Writes a finished cache of episodes of `lengths` blocks (tasks alternate
/// `task-a`, `task-b`), all of `mode` (`expert` or `random`) and successful,
/// with latents of `tokens` x `dim`; the encoder is named `synthetic`.
pub fn write_random_walk_cache(
    dir: &Path,
    lengths: &[usize],
    mode: &str,
    tokens: usize,
    dim: usize,
) -> Result<LatentCache, LatentError> {
    let manifest = synthetic_manifest(tokens, dim);
    let mut writer = LatentCacheWriter::open(dir, manifest)?;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for (e, &blocks) in lengths.iter().enumerate() {
        let states = blocks + 1;
        let mut z: Vec<f32> = (0..tokens * dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let mut latents = Vec::with_capacity(states * z.len());
        for _ in 0..states {
            latents.extend_from_slice(&z);
            z.iter_mut().for_each(|v| *v += rng.random_range(-0.5..0.5));
        }
        let actions = (0..blocks * BLOCK_DIM)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        writer.write(&LatentEpisode {
            entry: EpisodeEntry {
                episode_index: e as u64,
                task: if e % 2 == 0 { "task-a" } else { "task-b" }.into(),
                mode: mode.into(),
                episode: e as u64,
                split: if e % 5 == 4 {
                    Split::Validation
                } else {
                    Split::Train
                },
                states,
                success: Some(true),
            },
            latents,
            actions,
            state: vec![0.0; states * STATE_DIM],
        })?;
    }
    writer.finish()
}
