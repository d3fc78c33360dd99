//! Predictor checkpoints: a folder holding `model.safetensors` (every
//! variable by its VarStore name, e.g. `blocks.0.qkv.weight`) and
//! `config.json` (the [`PredictorConfig`]; a checkpoint written by training also
//! records its settings there under [`TRAINING_KEY`], which loading ignores;
//! [`crate::trained`] opens such a folder whole).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use tch::{nn, Device, Kind};

use crate::config::{ConfigError, PredictorConfig};
use crate::predictor::Predictor;
use crate::trained::TRAINING_KEY;

/// The weights file of a checkpoint folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// The configuration file of a checkpoint folder.
pub const CONFIG_FILE: &str = "config.json";

/// What can go wrong saving or loading a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file could not be read or written.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// `config.json` is not a predictor configuration.
    #[error("{path} is not a predictor config")]
    Json {
        /// The file.
        path: PathBuf,
        /// The parse error.
        source: serde_json::Error,
    },
    /// `config.json` parses but describes no buildable model.
    #[error("{path}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: ConfigError,
    },
    /// The weights file is far too small for the parameters `config.json`
    /// describes (less than half their bytes: a file short of a few tensors
    /// is reported tensor by tensor instead).
    #[error("{path} holds {bytes} bytes, not half of what the {parameters} f32 parameters that {config} describes take; are the two files of one checkpoint?")]
    WeightsTooSmall {
        /// The weights file.
        path: PathBuf,
        /// Its size in bytes.
        bytes: u64,
        /// The parameters of the configuration.
        parameters: usize,
        /// The configuration file.
        config: PathBuf,
    },
    /// libtorch could not read or write the weights file.
    #[error("{path} is not a readable safetensors file ({reason})")]
    Weights {
        /// The file.
        path: PathBuf,
        /// libtorch's reason.
        reason: String,
    },
    /// A tensor the configuration needs is absent from the weights file.
    #[error("{path} has no tensor `{name}` (expected shape {expected:?})")]
    MissingTensor {
        /// The weights file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// The shape the configuration implies.
        expected: Vec<i64>,
    },
    /// The weights file holds a tensor the model does not have.
    #[error("{path} has tensor `{name}` {shape:?} that the predictor of {config} does not have")]
    UnexpectedTensor {
        /// The weights file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// Its shape.
        shape: Vec<i64>,
        /// The configuration file it was checked against.
        config: PathBuf,
    },
    /// A tensor's shape disagrees with the configuration.
    #[error("{path}: tensor `{name}` has shape {found:?}, but {config} implies {expected:?}")]
    ShapeMismatch {
        /// The weights file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// The shape the configuration implies.
        expected: Vec<i64>,
        /// The shape in the file.
        found: Vec<i64>,
        /// The configuration file.
        config: PathBuf,
    },
    /// A tensor is not f32.
    #[error("{path}: tensor `{name}` is {found:?}, expected Float (f32)")]
    Dtype {
        /// The weights file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// The dtype in the file.
        found: Kind,
    },
    /// The checkpoint was trained for other latents than the caller's.
    #[error(
        "{path}: the predictor takes {field} = {found}, but the latents have {expected}; \
         was it trained on another encoder or token pooling?"
    )]
    LatentMismatch {
        /// The configuration file.
        path: PathBuf,
        /// `latent_dim` or `tokens_per_state`.
        field: &'static str,
        /// What the caller's latents have.
        expected: usize,
        /// What the checkpoint takes.
        found: usize,
    },
}

impl plannable_core::Classify for CheckpointError {
    /// A folder that is not a usable checkpoint is the user's to fix.
    fn is_input_error(&self) -> bool {
        !matches!(self, CheckpointError::Io { .. })
    }
}

/// A predictor together with the VarStore owning its weights: what is
/// initialised, saved, loaded and (later) trained.
#[derive(Debug)]
pub struct Checkpoint {
    /// The variables (for an optimiser, or to save).
    pub vs: nn::VarStore,
    /// The model reading them.
    pub predictor: Predictor,
}

impl Checkpoint {
    /// A randomly initialised (untrained) predictor: the `random-init`
    /// control, and the start of training. The same `seed` gives the same
    /// weights, whatever runs beside it ([`Predictor::initialise`] draws
    /// from plannable's own streams, not libtorch's global generator).
    pub fn random_init(
        cfg: PredictorConfig,
        seed: i64,
        device: Device,
    ) -> Result<Checkpoint, ConfigError> {
        let vs = nn::VarStore::new(device);
        let predictor = Predictor::new(&vs.root(), cfg)?;
        predictor.initialise(seed as u64);
        Ok(Checkpoint { vs, predictor })
    }

    /// Writes `dir/model.safetensors` and `dir/config.json`, creating `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        std::fs::create_dir_all(dir).map_err(|source| CheckpointError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let weights = dir.join(WEIGHTS_FILE);
        self.vs
            .save(&weights)
            .map_err(|e| CheckpointError::Weights {
                path: weights.clone(),
                reason: e.to_string(),
            })?;
        let config = dir.join(CONFIG_FILE);
        let text = serde_json::to_string_pretty(self.predictor.config())
            .expect("a config always serialises");
        std::fs::write(&config, text + "\n").map_err(|source| CheckpointError::Io {
            path: config,
            source,
        })
    }

    /// Loads a checkpoint folder onto `device`, checking every tensor's name,
    /// shape and dtype against `config.json`.
    pub fn load(dir: &Path, device: Device) -> Result<Checkpoint, CheckpointError> {
        let (config_path, mut value) = read_config_json(dir)?;
        let json_error = |source| CheckpointError::Json {
            path: config_path.clone(),
            source,
        };
        if let Some(object) = value.as_object_mut() {
            object.remove(TRAINING_KEY);
        }
        let cfg: PredictorConfig = serde_json::from_value(value).map_err(json_error)?;
        let config_error = |source| CheckpointError::Config {
            path: config_path.clone(),
            source,
        };
        cfg.validate().map_err(config_error)?;
        // The model is built (and its memory taken) before the weights are
        // read: a config.json asking for far more parameters than the
        // weights file holds is refused first, so the memory taken stays
        // within twice the file's size (plus 1 MiB).
        let weights = dir.join(WEIGHTS_FILE);
        let bytes = std::fs::metadata(&weights)
            .map_err(|source| CheckpointError::Io {
                path: weights.clone(),
                source,
            })?
            .len();
        let parameters = cfg.parameter_count();
        if (parameters as u128) * 4 > u128::from(bytes) * 2 + (1 << 20) {
            return Err(CheckpointError::WeightsTooSmall {
                path: weights,
                bytes,
                parameters,
                config: config_path,
            });
        }
        let vs = nn::VarStore::new(device);
        let predictor = Predictor::new(&vs.root(), cfg).map_err(config_error)?;
        let mut stored: BTreeMap<String, tch::Tensor> = tch::Tensor::read_safetensors(&weights)
            .map_err(|e| CheckpointError::Weights {
                path: weights.clone(),
                reason: e.to_string(),
            })?
            .into_iter()
            .collect();
        let variables: BTreeMap<String, tch::Tensor> = vs.variables().into_iter().collect();
        for (name, var) in &variables {
            let expected = var.size();
            let found = stored
                .remove(name)
                .ok_or_else(|| CheckpointError::MissingTensor {
                    path: weights.clone(),
                    name: name.clone(),
                    expected: expected.clone(),
                })?;
            if found.size() != expected {
                return Err(CheckpointError::ShapeMismatch {
                    path: weights.clone(),
                    name: name.clone(),
                    expected,
                    found: found.size(),
                    config: config_path.clone(),
                });
            }
            if found.kind() != Kind::Float {
                return Err(CheckpointError::Dtype {
                    path: weights.clone(),
                    name: name.clone(),
                    found: found.kind(),
                });
            }
            tch::no_grad(|| var.shallow_clone().copy_(&found));
        }
        if let Some((name, t)) = stored.into_iter().next() {
            return Err(CheckpointError::UnexpectedTensor {
                path: weights,
                name,
                shape: t.size(),
                config: config_path,
            });
        }
        Ok(Checkpoint { vs, predictor })
    }

    /// [`Checkpoint::load`], for latents of `latent_dim` with
    /// `tokens_per_state` tokens (the encoder's and the pooling's): a
    /// checkpoint trained for other latents is refused, naming its
    /// `config.json`.
    pub fn load_for_latents(
        dir: &Path,
        device: Device,
        latent_dim: usize,
        tokens_per_state: usize,
    ) -> Result<Checkpoint, CheckpointError> {
        let checkpoint = Checkpoint::load(dir, device)?;
        let cfg = checkpoint.predictor.config();
        for (field, expected, found) in [
            ("latent_dim", latent_dim, cfg.latent_dim),
            ("tokens_per_state", tokens_per_state, cfg.tokens_per_state),
        ] {
            if expected != found {
                return Err(CheckpointError::LatentMismatch {
                    path: dir.join(CONFIG_FILE),
                    field,
                    expected,
                    found,
                });
            }
        }
        Ok(checkpoint)
    }
}

/// The path of `dir/config.json` and its JSON (the configuration, with the
/// training record if it has one).
pub(crate) fn read_config_json(
    dir: &Path,
) -> Result<(PathBuf, serde_json::Value), CheckpointError> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(|source| CheckpointError::Io {
        path: path.clone(),
        source,
    })?;
    match serde_json::from_str(&text) {
        Ok(value) => Ok((path, value)),
        Err(source) => Err(CheckpointError::Json { path, source }),
    }
}
