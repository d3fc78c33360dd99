//! The learned world model a planner runs: a checkpoint folder opened through
//! [`TrainedModel`] (the trained predictor, or the untrained `random-init`
//! control of its shape, and the training cache's statistics) plus the
//! frozen encoder its training cache was made with (found through the cache
//! manifest of the training record, its weights checked by hash), with that
//! cache's token pooling and precision ([`LiveEncoder`]).

use crate::live_encoder::LiveEncoder;
use plannable_core::protocol::{ACTION_DIM, BLOCK_DIM, ENV_STEPS_PER_BLOCK, HISTORY_FRAMES};
use plannable_core::Classify;
use plannable_data::latents::{CacheManifest, LatentDtype};
use plannable_encoders::zoo::{self, ZooError, AVAILABLE};
use plannable_encoders::{PrivilegedState, TokenSpec};
use plannable_model::{
    Checkpoint, Precision, PredictorChoice, PredictorConfig, Standardiser, TrainedModel,
    TrainedModelError, CONFIG_FILE,
};
use serde::Serialize;
use std::path::{Path, PathBuf};
use tch::Device;

/// Histories per encoder call when encoding a demonstration.
pub const ENCODE_BATCH: usize = 16;

/// What to load.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldModelSpec {
    /// The checkpoint folder (`model.safetensors`, `config.json` with its
    /// training record, `stats.safetensors`).
    pub checkpoint: PathBuf,
    /// Trained or random-init.
    pub predictor: PredictorChoice,
    /// The encoder's weights folder, for an encoder that has weights.
    pub encoder_weights: Option<PathBuf>,
    /// Where the encoder and the predictor run.
    pub device: Device,
    /// The arithmetic of the predictor's rollouts.
    pub precision: Precision,
}

/// What identifies a world model in a condition: the encoder and its
/// latents, and the predictor.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WorldModelIdentity {
    /// The encoder, as the cache manifest names it (e.g. `pixels`, `vjepa2-vitl16-256`).
    pub encoder: String,
    /// SHA-256 of the encoder's weights file, if it has weights.
    pub encoder_weights_sha256: Option<String>,
    /// The token reduction, `pooled` or `TxHxW`.
    pub tokens: String,
    /// The encoder's preprocessing, in words.
    pub preprocessing: String,
    /// The cache's storage precision (live latents are rounded alike).
    pub latent_dtype: LatentDtype,
    /// Trained or random-init.
    pub predictor: PredictorChoice,
    /// The predictor's shape.
    pub predictor_config: PredictorConfig,
    /// SHA-256 of the checkpoint's `model.safetensors`.
    pub checkpoint_sha256: String,
    /// SHA-256 of the checkpoint's `stats.safetensors`.
    pub stats_sha256: String,
    /// The arithmetic of the predictor's rollouts (absent: fp32, so fp32
    /// conditions keep the hash they had before precision was a setting).
    #[serde(skip_serializing_if = "Precision::is_fp32")]
    pub predictor_precision: Precision,
}

impl WorldModelIdentity {
    /// Whether the latents are the simulator's privileged state (the
    /// perfect-perception control), which needs no rendering.
    pub fn is_privileged_state(&self) -> bool {
        PrivilegedState::from_manifest_name(&self.encoder).is_some()
    }
}

/// Why a world model could not be loaded; every message names the folder
/// or flag and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum WorldModelError {
    /// The checkpoint folder could not be opened.
    #[error(transparent)]
    Model(#[from] TrainedModelError),
    /// The training record describes latents the live loop cannot make.
    #[error("{path}: {reason}")]
    Record {
        /// The config file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The checkpoint's encoder is not in this build.
    #[error("checkpoint {dir} was trained on latents of the encoder `{encoder}`, which this build does not have (available: {})", AVAILABLE.join(", "))]
    EncoderUnavailable {
        /// The checkpoint folder.
        dir: PathBuf,
        /// The encoder the manifest names.
        encoder: String,
    },
    /// The encoder needs weights and none were given.
    #[error("checkpoint {dir} was trained on latents of `{encoder}` (weights SHA-256 {sha256}); give that encoder's weights folder")]
    NeedsWeights {
        /// The checkpoint folder.
        dir: PathBuf,
        /// The encoder.
        encoder: String,
        /// The hash of the weights the cache was encoded with.
        sha256: String,
    },
    /// Weights were given for the weight-free encoder.
    #[error("encoder weights do not apply: checkpoint {dir} was trained on latents of the weight-free `{encoder}` encoder")]
    NoWeights {
        /// The checkpoint folder.
        dir: PathBuf,
        /// The encoder.
        encoder: String,
    },
    /// The encoder could not be loaded from the given weights.
    #[error("cannot load the encoder weights")]
    Encoder(#[source] ZooError),
    /// The loaded encoder is not the one the latents came from.
    #[error("checkpoint {dir} was trained on `{expected}` latents, but {weights} loads `{found}`; give the weights of `{expected}`")]
    EncoderMismatch {
        /// The checkpoint folder.
        dir: PathBuf,
        /// The weights folder.
        weights: String,
        /// The encoder the manifest names.
        expected: String,
        /// The encoder the weights make.
        found: String,
    },
    /// The weights are not the ones the cache was encoded with.
    #[error("the encoder weights {weights} hash to {found}, but checkpoint {dir} was trained on latents encoded with weights {expected}")]
    WeightsMismatch {
        /// The checkpoint folder.
        dir: PathBuf,
        /// The weights folder.
        weights: PathBuf,
        /// The hash the manifest records.
        expected: String,
        /// The hash of the given weights.
        found: String,
    },
    /// This build preprocesses frames differently from the training cache.
    #[error("checkpoint {dir} was trained on `{encoder}` latents preprocessed as \"{trained}\", but this build preprocesses \"{now}\"; re-encode the dataset and retrain")]
    Preprocessing {
        /// The checkpoint folder.
        dir: PathBuf,
        /// The encoder.
        encoder: String,
        /// The preprocessing of the training cache.
        trained: String,
        /// The preprocessing of this build.
        now: String,
    },
}

impl Classify for WorldModelError {
    fn is_input_error(&self) -> bool {
        match self {
            WorldModelError::Model(e) => e.is_input_error(),
            WorldModelError::Encoder(e) => !matches!(e, ZooError::Hash { .. }),
            _ => true,
        }
    }
}

/// A world model ready to plan: the live encoder and the predictor.
pub struct LiveWorldModel {
    /// The encoder with the training cache's pooling and statistics.
    pub encoder: LiveEncoder,
    /// The predictor and its weights.
    pub checkpoint: Checkpoint,
}

/// The zoo name (`--encoder` of `plannable encode`) of the encoder a cache
/// manifest names: the zoo's names are prefixes of the encoders' own
/// (`dinov2` makes `dinov2-vitl14` and `dinov2-reg-vitl14`).
fn zoo_name(manifest_encoder: &str) -> Option<&'static str> {
    AVAILABLE
        .iter()
        .copied()
        .find(|name| manifest_encoder == *name || manifest_encoder.starts_with(&format!("{name}-")))
}

/// Refuses latents that the live loop does not make: other env steps per
/// state or another history length than the encode stage writes.
fn check_live_latents(dir: &Path, manifest: &CacheManifest) -> Result<(), WorldModelError> {
    if manifest.block_dim() != BLOCK_DIM {
        return Err(WorldModelError::Record {
            path: dir.join(CONFIG_FILE),
            reason: format!(
                "the model was trained on {}-d actions ({} per block); the Meta-World planner acts with {ACTION_DIM}-d actions, {ENV_STEPS_PER_BLOCK} per block",
                manifest.action_dim, manifest.env_steps_per_state
            ),
        });
    }
    if manifest.env_steps_per_state != ENV_STEPS_PER_BLOCK
        || manifest.history_frames != HISTORY_FRAMES
    {
        return Err(WorldModelError::Record {
            path: dir.join(CONFIG_FILE),
            reason: format!(
                "the latents were encoded with {} env steps per state and {}-frame histories; the planner makes {ENV_STEPS_PER_BLOCK} and {HISTORY_FRAMES}",
                manifest.env_steps_per_state, manifest.history_frames
            ),
        });
    }
    Ok(())
}

impl LiveWorldModel {
    /// Opens the checkpoint `spec` names ([`TrainedModel::open`]), loads and
    /// checks the encoder its latents came from (see [`WorldModelError`]);
    /// returns the model and what identifies it in a condition.
    pub fn load(
        spec: &WorldModelSpec,
    ) -> Result<(LiveWorldModel, WorldModelIdentity), WorldModelError> {
        let dir = &spec.checkpoint;
        let mut model = TrainedModel::open(dir, spec.predictor, spec.device)?;
        model.checkpoint.predictor.set_precision(spec.precision);
        let manifest = model.trained_on().clone();
        check_live_latents(dir, &manifest)?;
        let identity = WorldModelIdentity {
            encoder: manifest.encoder.clone(),
            encoder_weights_sha256: manifest.weights_sha256.clone(),
            tokens: manifest.tokens.clone(),
            preprocessing: manifest.preprocessing.clone(),
            latent_dtype: manifest.dtype,
            predictor: spec.predictor,
            predictor_config: model.checkpoint.predictor.config().clone(),
            checkpoint_sha256: model.weights_sha256.clone(),
            stats_sha256: model.stats_sha256.clone(),
            predictor_precision: spec.precision,
        };
        let encoder = live_encoder(spec, &manifest, model.standardiser)?;
        Ok((
            LiveWorldModel {
                encoder,
                checkpoint: model.checkpoint,
            },
            identity,
        ))
    }
}

/// The live encoder of the latents `manifest` describes: privileged state
/// read from observations, or the frozen encoder it names (checked to be the
/// one the training cache was encoded with), with the cache's token
/// reduction, precision and the checkpoint's statistics.
fn live_encoder(
    spec: &WorldModelSpec,
    manifest: &CacheManifest,
    standardiser: Standardiser,
) -> Result<LiveEncoder, WorldModelError> {
    let dir = &spec.checkpoint;
    let record = |reason: String| WorldModelError::Record {
        path: dir.join(CONFIG_FILE),
        reason,
    };
    if let Some(state) = PrivilegedState::from_manifest_name(&manifest.encoder) {
        if spec.encoder_weights.is_some() {
            return Err(WorldModelError::NoWeights {
                dir: dir.clone(),
                encoder: manifest.encoder.clone(),
            });
        }
        if manifest.tokens_per_state != 1 || manifest.dim != state.dim() {
            return Err(record(format!(
                "the latents are {} tokens of width {}, but `{}` latents are one token of width {}",
                manifest.tokens_per_state,
                manifest.dim,
                manifest.encoder,
                state.dim()
            )));
        }
        return Ok(LiveEncoder::state(
            state,
            manifest.dtype,
            standardiser,
            spec.device,
        ));
    }
    let encoder = frame_encoder(spec, manifest)?;
    let tokens: TokenSpec = manifest
        .tokens
        .parse()
        .map_err(|e: plannable_encoders::TokenSpecError| record(e.to_string()))?;
    let (grid, dim) = encoder.encoder.output_shape();
    if tokens.check(grid).is_err()
        || tokens.tokens() != manifest.tokens_per_state
        || dim != manifest.dim
    {
        return Err(record(format!(
            "the latents are {} tokens ({}) of width {}, which `{}` ({}x{}x{} tokens of width {dim}) does not make",
            manifest.tokens_per_state, manifest.tokens, manifest.dim, manifest.encoder,
            grid[0], grid[1], grid[2]
        )));
    }
    Ok(LiveEncoder::new(
        encoder.encoder,
        tokens,
        manifest.dtype,
        standardiser,
        spec.device,
        ENCODE_BATCH,
    ))
}

/// Loads the encoder `manifest` names and checks that it is the one (same
/// weights, same preprocessing) the training cache was encoded with.
fn frame_encoder(
    spec: &WorldModelSpec,
    manifest: &CacheManifest,
) -> Result<zoo::Loaded, WorldModelError> {
    let dir = spec.checkpoint.clone();
    let encoder = manifest.encoder.clone();
    let name = zoo_name(&encoder).ok_or_else(|| WorldModelError::EncoderUnavailable {
        dir: dir.clone(),
        encoder: encoder.clone(),
    })?;
    match (&manifest.weights_sha256, &spec.encoder_weights) {
        (Some(sha256), None) => {
            return Err(WorldModelError::NeedsWeights {
                dir,
                encoder,
                sha256: sha256.clone(),
            })
        }
        (None, Some(_)) => return Err(WorldModelError::NoWeights { dir, encoder }),
        _ => {}
    }
    let loaded = zoo::load(name, spec.encoder_weights.as_deref(), spec.device)
        .map_err(WorldModelError::Encoder)?;
    let weights = spec.encoder_weights.clone().unwrap_or_default();
    if loaded.encoder.name() != encoder {
        return Err(WorldModelError::EncoderMismatch {
            dir,
            weights: weights.display().to_string(),
            expected: encoder,
            found: loaded.encoder.name().to_string(),
        });
    }
    if loaded.weights_sha256 != manifest.weights_sha256 {
        return Err(WorldModelError::WeightsMismatch {
            dir,
            weights,
            expected: manifest.weights_sha256.clone().unwrap_or_default(),
            found: loaded.weights_sha256.clone().unwrap_or_default(),
        });
    }
    if loaded.preprocessing != manifest.preprocessing {
        return Err(WorldModelError::Preprocessing {
            dir,
            encoder,
            trained: manifest.preprocessing.clone(),
            now: loaded.preprocessing.to_string(),
        });
    }
    Ok(loaded)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manifest_encoder_names_map_to_the_zoo() {
        assert_eq!(zoo_name("pixels"), Some("pixels"));
        assert_eq!(zoo_name("dinov2-vitl14"), Some("dinov2"));
        assert_eq!(zoo_name("dinov2-reg-vitl14"), Some("dinov2"));
        assert_eq!(zoo_name("vjepa2-vitl16-256"), Some("vjepa2"));
        assert_ne!(zoo_name("vjepa2.1-vitl16-384"), Some("vjepa2"));
        assert_eq!(zoo_name("clip-vitl14"), None);
        assert_eq!(zoo_name("pixelsx"), None);
    }

    #[test]
    fn a_folder_that_is_not_a_checkpoint_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let spec = WorldModelSpec {
            checkpoint: dir.path().to_path_buf(),
            predictor: PredictorChoice::Trained,
            encoder_weights: None,
            device: Device::Cpu,
            precision: Default::default(),
        };
        let err = LiveWorldModel::load(&spec).err().unwrap();
        assert!(
            matches!(
                err,
                WorldModelError::Model(TrainedModelError::NotACheckpoint { .. })
            ),
            "{err}"
        );
        assert!(err.to_string().contains(&dir.path().display().to_string()));
    }
}
