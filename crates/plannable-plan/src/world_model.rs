//! The learned world model a planner runs, loaded from a checkpoint folder
//! written by `plannable train`: the frozen encoder its training cache was
//! made with (found through the cache manifest in the checkpoint's
//! `config.json`, its weights checked by hash), with that cache's token
//! pooling, precision and statistics ([`LiveEncoder`]), and the predictor:
//! the trained one, or the untrained `random-init` control of the same shape.

use crate::live_encoder::LiveEncoder;
use plannable_core::fsutil::sha256_file;
use plannable_core::protocol::{ENV_STEPS_PER_BLOCK, HISTORY_FRAMES};
use plannable_data::latents::{CacheManifest, LatentDtype};
use plannable_encoders::zoo::{self, ZooError, AVAILABLE};
use plannable_encoders::TokenSpec;
use plannable_model::train::STATS_FILE;
use plannable_model::{
    Checkpoint, CheckpointError, PredictorConfig, Standardiser, CONFIG_FILE, TRAINING_KEY,
    WEIGHTS_FILE,
};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use tch::Device;

/// Env steps per latent state the live loop encodes (one control step).
/// Histories per encoder call when encoding a demonstration.
pub const ENCODE_BATCH: usize = 16;

/// Which predictor plans: the checkpoint's, or an untrained one of its shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum PredictorChoice {
    /// The trained weights of `model.safetensors`.
    Trained,
    /// The untrained control: the checkpoint's configuration, weights from
    /// `tch::manual_seed(seed)`.
    RandomInit {
        /// The initialisation seed.
        seed: u64,
    },
}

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
}

/// Why a world model could not be loaded; every message names the folder
/// or flag and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum WorldModelError {
    /// The folder lacks the files of a checkpoint.
    #[error("--checkpoint {dir} is not a predictor checkpoint (it needs {CONFIG_FILE}, {WEIGHTS_FILE} and {STATS_FILE}, as `plannable train` writes them)")]
    NotACheckpoint {
        /// The folder.
        dir: PathBuf,
    },
    /// `config.json` does not say what latents the predictor was trained on.
    #[error("{path} has no `{TRAINING_KEY}.latents` cache manifest, so the encoder the predictor was trained for is unknown; use a checkpoint written by `plannable train`")]
    NoTrainingRecord {
        /// The config file.
        path: PathBuf,
    },
    /// The training record is unreadable or describes latents the live loop cannot make.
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
    #[error("checkpoint {dir} was trained on latents of `{encoder}` (weights SHA-256 {sha256}); give that encoder's weights folder with --encoder-weights DIR")]
    NeedsWeights {
        /// The checkpoint folder.
        dir: PathBuf,
        /// The encoder.
        encoder: String,
        /// The hash of the weights the cache was encoded with.
        sha256: String,
    },
    /// Weights were given for the weight-free encoder.
    #[error("--encoder-weights does not apply: checkpoint {dir} was trained on latents of the weight-free `{encoder}` encoder")]
    NoWeights {
        /// The checkpoint folder.
        dir: PathBuf,
        /// The encoder.
        encoder: String,
    },
    /// The encoder could not be loaded from the given weights.
    #[error("--encoder-weights: {0}")]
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
    #[error("--encoder-weights {weights} hashes to {found}, but checkpoint {dir} was trained on latents encoded with weights {expected}")]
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
    /// The checkpoint itself is unusable.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The statistics file is unusable.
    #[error("{0}")]
    Stats(String),
    /// A file could not be read to hash it.
    #[error("cannot read {path} to hash it: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

impl WorldModelError {
    /// Whether the user can fix this by changing what they asked for.
    pub fn is_input_error(&self) -> bool {
        match self {
            WorldModelError::Io { .. } => false,
            WorldModelError::Encoder(e) => !matches!(e, ZooError::Hash { .. }),
            _ => true,
        }
    }
}

/// A world model ready to plan: the encoder and the predictor.
pub struct WorldModel {
    /// The encoder with the training cache's pooling and statistics.
    pub encoder: LiveEncoder,
    /// The predictor and its weights.
    pub checkpoint: Checkpoint,
}

/// Random initialisation seeds libtorch's global generator: one at a time,
/// so that workers loading in parallel get the same weights for a seed.
static RANDOM_INIT: Mutex<()> = Mutex::new(());

/// A randomly initialised predictor of `cfg` (the same weights for a seed,
/// whatever runs beside it).
pub fn random_predictor(
    cfg: PredictorConfig,
    seed: u64,
    device: Device,
) -> Result<Checkpoint, plannable_model::ConfigError> {
    let _one_at_a_time = RANDOM_INIT.lock().unwrap_or_else(|e| e.into_inner());
    Checkpoint::random_init(cfg, seed as i64, device)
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

/// The cache manifest recorded in a checkpoint's `config.json`.
fn trained_latents(dir: &Path) -> Result<CacheManifest, WorldModelError> {
    let path = dir.join(CONFIG_FILE);
    let record = |reason: String| WorldModelError::Record {
        path: path.clone(),
        reason,
    };
    let manifest = plannable_model::trained_latents(dir)
        .map_err(|e| record(e.to_string()))?
        .ok_or_else(|| WorldModelError::NoTrainingRecord { path: path.clone() })?;
    if manifest.env_steps_per_state != ENV_STEPS_PER_BLOCK
        || manifest.history_frames != HISTORY_FRAMES
    {
        return Err(record(format!(
            "the latents were encoded with {} env steps per state and {}-frame histories; the planner makes {ENV_STEPS_PER_BLOCK} and {HISTORY_FRAMES}",
            manifest.env_steps_per_state, manifest.history_frames
        )));
    }
    Ok(manifest)
}

fn hash(path: &Path) -> Result<String, WorldModelError> {
    sha256_file(path).map_err(|source| WorldModelError::Io {
        path: path.to_path_buf(),
        source,
    })
}

impl WorldModel {
    /// Loads and checks everything `spec` names (see [`WorldModelError`]);
    /// returns the model and what identifies it in a condition.
    pub fn load(
        spec: &WorldModelSpec,
    ) -> Result<(WorldModel, WorldModelIdentity), WorldModelError> {
        let dir = &spec.checkpoint;
        let (weights_file, stats_file) = (dir.join(WEIGHTS_FILE), dir.join(STATS_FILE));
        if ![
            dir.join(CONFIG_FILE),
            weights_file.clone(),
            stats_file.clone(),
        ]
        .iter()
        .all(|f| f.is_file())
        {
            return Err(WorldModelError::NotACheckpoint { dir: dir.clone() });
        }
        let manifest = trained_latents(dir)?;
        let encoder = load_encoder(spec, &manifest)?;
        let tokens: TokenSpec =
            manifest
                .tokens
                .parse()
                .map_err(
                    |e: plannable_encoders::TokenSpecError| WorldModelError::Record {
                        path: dir.join(CONFIG_FILE),
                        reason: e.to_string(),
                    },
                )?;
        let (grid, dim) = encoder.encoder.output_shape();
        if tokens.check(grid).is_err()
            || tokens.tokens() != manifest.tokens_per_state
            || dim != manifest.dim
        {
            return Err(WorldModelError::Record {
                path: dir.join(CONFIG_FILE),
                reason: format!(
                    "the latents are {} tokens ({}) of width {}, which `{}` ({}x{}x{} tokens of width {dim}) does not make",
                    manifest.tokens_per_state, manifest.tokens, manifest.dim, manifest.encoder,
                    grid[0], grid[1], grid[2]
                ),
            });
        }
        let trained = Checkpoint::load_for_latents(
            dir,
            spec.device,
            manifest.dim,
            manifest.tokens_per_state,
        )?;
        let predictor_config = trained.predictor.config().clone();
        let checkpoint = match spec.predictor {
            PredictorChoice::Trained => trained,
            PredictorChoice::RandomInit { seed } => {
                random_predictor(predictor_config.clone(), seed, spec.device).map_err(|e| {
                    WorldModelError::Record {
                        path: dir.join(CONFIG_FILE),
                        reason: e.to_string(),
                    }
                })?
            }
        };
        let standardiser = Standardiser::load(&stats_file, manifest.tokens_per_state, manifest.dim)
            .map_err(WorldModelError::Stats)?;
        let identity = WorldModelIdentity {
            encoder: manifest.encoder.clone(),
            encoder_weights_sha256: manifest.weights_sha256.clone(),
            tokens: manifest.tokens.clone(),
            preprocessing: manifest.preprocessing.clone(),
            latent_dtype: manifest.dtype,
            predictor: spec.predictor,
            predictor_config,
            checkpoint_sha256: hash(&weights_file)?,
            stats_sha256: hash(&stats_file)?,
        };
        let encoder = LiveEncoder::new(
            encoder.encoder,
            tokens,
            manifest.dtype,
            standardiser,
            spec.device,
            ENCODE_BATCH,
        );
        Ok((
            WorldModel {
                encoder,
                checkpoint,
            },
            identity,
        ))
    }
}

/// Loads the encoder `manifest` names and checks that it is the one (same
/// weights, same preprocessing) the training cache was encoded with.
fn load_encoder(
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
    fn random_init_is_the_same_for_a_seed_under_concurrent_loads() {
        let cfg = PredictorConfig {
            width: 16,
            depth: 1,
            heads: 2,
            ..PredictorConfig::baseline(4, 2)
        };
        let weights = |seed| {
            let c = random_predictor(cfg.clone(), seed, Device::Cpu).unwrap();
            let mut vars: Vec<(String, tch::Tensor)> = c.vs.variables().into_iter().collect();
            vars.sort_by(|a, b| a.0.cmp(&b.0));
            vars.into_iter()
                .map(|(_, t)| Vec::<f32>::try_from(t.flatten(0, -1)).unwrap())
                .collect::<Vec<_>>()
        };
        let reference = weights(3);
        let parallel: Vec<_> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..4).map(|_| s.spawn(|| weights(3))).collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert!(parallel.iter().all(|w| *w == reference));
        assert_ne!(weights(4), reference);
    }

    #[test]
    fn a_folder_that_is_not_a_checkpoint_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let spec = WorldModelSpec {
            checkpoint: dir.path().to_path_buf(),
            predictor: PredictorChoice::Trained,
            encoder_weights: None,
            device: Device::Cpu,
        };
        let err = WorldModel::load(&spec).err().unwrap();
        assert!(
            matches!(err, WorldModelError::NotACheckpoint { .. }),
            "{err}"
        );
        assert!(err.to_string().contains(&dir.path().display().to_string()));
    }
}
