//! The released V-JEPA 2-AC world model, measured zero-shot (PROTOCOL.md
//! section 7): its own encoder made the cache (`plannable encode --encoder
//! vjepa2-ac --tokens 1x16x16`, every patch token, layer-normed), and its
//! own action-conditioned predictor imagines the futures
//! ([`Vjepa2AcPredictor::imagine`], the whole trajectory re-run at every
//! step as the reference's CEM does).
//!
//! It is given the conventions it was trained with, not plannable's:
//!
//! - **Latents** as the encoder leaves them (layer-normed, not
//!   standardised: [`Standardiser::identity`]).
//! - **State** `[x, y, z, roll, pitch, yaw, gripper]`: a 7-d recorded state
//!   as it is, an 8-d one in the layout of BridgeData V2's LeRobot port
//!   (`[x, y, z, roll, pitch, yaw, pad, gripper]`) without its pad.
//! - **Actions** from recorded state differences
//!   ([`actions_from_states`]: position delta, `euler_xyz(R_{t+1} R_tᵀ)`,
//!   gripper delta), not the dataset's action column: the expert's blocks
//!   are these, and `gaussian-matched` alternatives take their scale.
//! - **Context**: [`CONTEXT_FRAMES`] encoded frame(s) before the window, as
//!   the reference plans from the current observation.
//!
//! Scores are plannable's `J` on these latents: `--distance cosine` beside
//! `--distance l1`, the mean absolute difference the reference's energy
//! uses (the reference scores only the last imagined frame; `J` takes the
//! best step of the rollout).

use std::path::Path;

use plannable_core::fsutil::sha256_file;
use plannable_data::latents::LatentCache;
use plannable_encoders::vjepa2_ac::{actions_from_states, Vjepa2AcPredictor};
use plannable_model::{PredictorConfig, Standardiser};
use tch::{Device, Kind, Tensor};

use crate::episodes::{expert_episodes, ExpertEpisode};
use crate::error::DiagError;
use crate::imagine::Imaginer;
use crate::measured::ModelInfo;

/// Encoded frames the predictor is given before a window's first
/// candidate action.
pub const CONTEXT_FRAMES: usize = 1;

/// The released predictor, labelled, ready to imagine a V-JEPA 2-AC cache.
pub struct ReleasedModel {
    info: ModelInfo,
    predictor: Vjepa2AcPredictor,
    standardiser: Standardiser,
}

impl ReleasedModel {
    /// Loads the predictor of the converted folder `dir` onto `device` for
    /// `cache`, which must hold this model's own encoder's full token grid.
    pub fn open(
        label: String,
        dir: &Path,
        cache: &LatentCache,
        device: Device,
    ) -> Result<ReleasedModel, DiagError> {
        let predictor = Vjepa2AcPredictor::load(dir, device)
            .map_err(|e| DiagError::Input(format!("{}: {e}", dir.display())))?;
        let c = predictor.config().clone();
        let m = &cache.manifest;
        let tokens = (c.grid_height * c.grid_width) as usize;
        let refuse = |what: String| {
            Err(DiagError::Input(format!(
                "{}: the V-JEPA 2-AC predictor of {} reads {what}; encode the dataset with \
                 `plannable encode --encoder vjepa2-ac --weights {} --tokens 1x{}x{}`",
                cache.dir.display(),
                dir.display(),
                dir.display(),
                c.grid_height,
                c.grid_width
            )))
        };
        if !m.encoder.starts_with("vjepa2-ac") {
            return refuse(format!("its own encoder's latents, not {}", m.encoder));
        }
        if m.tokens_per_state != tokens || m.dim != c.embed_dim as usize {
            return refuse(format!(
                "{tokens} tokens x {} per frame, the cache has {} x {}",
                c.embed_dim, m.tokens_per_state, m.dim
            ));
        }
        let encoder_hash = sha256_file(&dir.join("model.safetensors")).ok();
        if m.weights_sha256.is_some() && m.weights_sha256 != encoder_hash {
            return refuse(
                "latents of the encoder in the same folder, the cache's encoder weights differ"
                    .into(),
            );
        }
        if !matches!(m.state_dim, 7 | 8) {
            return Err(DiagError::Input(format!(
                "{}: V-JEPA 2-AC needs the 7-d state [x, y, z, roll, pitch, yaw, gripper] \
                 (or BridgeData V2's 8-d one with a pad), the dataset records {}-d states",
                cache.dir.display(),
                m.state_dim
            )));
        }
        let weights = dir.join("predictor.safetensors");
        let info = ModelInfo {
            label,
            checkpoint: Some(dir.to_path_buf()),
            weights_sha256: sha256_file(&weights).ok(),
            config: PredictorConfig {
                latent_dim: c.embed_dim as usize,
                tokens_per_state: tokens,
                width: c.predictor_embed_dim as usize,
                depth: c.depth as usize,
                heads: c.num_heads as usize,
                mlp_ratio: (c.mlp_hidden_dim / c.predictor_embed_dim) as usize,
                history: CONTEXT_FRAMES,
                action_dim: c.action_dim as usize,
            },
            parameters: c.parameter_count(),
        };
        Ok(ReleasedModel {
            info,
            predictor,
            standardiser: Standardiser::identity(tokens, c.embed_dim as usize),
        })
    }
}

/// The 7-d `[x, y, z, roll, pitch, yaw, gripper]` of recorded states of
/// `width` 7 (as they are) or 8 (BridgeData V2's LeRobot layout, pad at 6).
fn pose_states(state: &[f32], width: usize) -> Vec<f32> {
    state
        .chunks_exact(width)
        .flat_map(|s| match width {
            8 => [&s[..6], &s[7..8]].concat(),
            _ => s.to_vec(),
        })
        .collect()
}

impl Imaginer for ReleasedModel {
    /// One window (the default [`Imaginer::imagine_windows`] runs them one
    /// after the other: the predictor re-runs each trajectory anyway).
    fn imagine(&self, episode: &ExpertEpisode, start: usize, candidates: &Tensor) -> Tensor {
        let c = CONTEXT_FRAMES as i64;
        let first = start as i64 - c + 1;
        let device = self.predictor.device();
        let on = |x: Tensor| x.to_kind(Kind::Float).to_device(device);
        let states = Tensor::from_slice(&episode.state).reshape([-1, 7]);
        tch::no_grad(|| {
            self.predictor.imagine(
                &on(episode.latents.narrow(0, first, c)),
                &on(states.narrow(0, first, c)),
                &on(episode.actions.narrow(0, first, c - 1)),
                &on(candidates.shallow_clone()),
            )
        })
        .expect("shapes checked when the model was opened")
    }

    fn history(&self) -> usize {
        CONTEXT_FRAMES
    }

    fn info(&self) -> &ModelInfo {
        &self.info
    }

    fn standardiser(&self) -> &Standardiser {
        &self.standardiser
    }

    /// The demonstrations with 7-d pose states and actions from their
    /// differences (see the module docs).
    fn demonstrations(&self, cache: &LatentCache) -> Result<Vec<ExpertEpisode>, DiagError> {
        let width = cache.manifest.state_dim;
        let mut episodes = expert_episodes(cache, &self.standardiser)?;
        for ep in &mut episodes {
            ep.state = pose_states(&ep.state, width);
            let poses = Tensor::from_slice(&ep.state).reshape([-1, 7]);
            ep.actions = actions_from_states(&poses).to_kind(Kind::Float);
        }
        Ok(episodes)
    }
}

#[cfg(test)]
mod tests {
    use super::pose_states;

    #[test]
    fn the_bridge_pad_is_dropped_and_seven_d_states_kept() {
        let eight: Vec<f32> = (0..16).map(|v| v as f32).collect();
        assert_eq!(
            pose_states(&eight, 8),
            vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 15.0]
        );
        let seven: Vec<f32> = (0..7).map(|v| v as f32).collect();
        assert_eq!(pose_states(&seven, 7), seven);
    }
}
