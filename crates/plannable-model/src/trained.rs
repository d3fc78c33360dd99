//! A checkpoint folder written by `plannable train`, opened whole: the one
//! contract between training and every consumer of a trained model (the
//! diagnostics, the planner, the benchmarks).
//!
//! The folder holds [`WEIGHTS_FILE`], [`CONFIG_FILE`] (the
//! [`PredictorConfig`] with the [`TrainingRecord`] under
//! [`TRAINING_KEY`], written by [`write_config`] and read by
//! [`read_training_record`]) and [`STATS_FILE`] (the statistics of the
//! training cache, which standardise every latent the model sees).
//! [`TrainedModel::open`] loads all three, hashes the weights and the
//! statistics, and builds the predictor the caller chose: the trained one,
//! or the untrained `random-init` control of the same shape.

use std::path::{Path, PathBuf};

use plannable_core::fsutil::{sha256_file, write_atomic};
use plannable_core::Classify;
use plannable_data::latents::CacheManifest;
use serde::{Deserialize, Serialize};
use tch::Device;

use crate::checkpoint::{read_config_json, Checkpoint, CheckpointError, CONFIG_FILE, WEIGHTS_FILE};
use crate::config::{ConfigError, PredictorConfig};
use crate::standardise::{Standardiser, StatsError};
use crate::train::TrainConfig;

/// The copy of the training cache's statistics in a checkpoint folder (the
/// same file name as in the cache).
pub use plannable_data::latents::STATS_FILE;

/// The key of `config.json` under which training records its settings
/// (ignored when loading the predictor).
pub const TRAINING_KEY: &str = "training";

/// Which predictor runs: the checkpoint's, or an untrained one of its shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum PredictorChoice {
    /// The trained weights of [`WEIGHTS_FILE`].
    Trained,
    /// The untrained control: the checkpoint's configuration, weights drawn
    /// from `seed` ([`Checkpoint::random_init`]).
    RandomInit {
        /// The initialisation seed.
        seed: u64,
    },
}

/// The name of the untrained control wherever a model is named: `random-init`
/// alone, or `random-init:DIR` for the shape, statistics and encoder of the
/// checkpoint in `DIR`.
pub const RANDOM_INIT: &str = "random-init";

/// A model as the user names it: a checkpoint folder, or the untrained
/// control ([`RANDOM_INIT`]) in the shape of one.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ModelSpec {
    /// The trained predictor of this checkpoint folder.
    Trained(PathBuf),
    /// The untrained control, shaped like the checkpoint in `shape_of` (or,
    /// where the caller allows it, like another model of the same run).
    RandomInit {
        /// The checkpoint folder to copy the shape from, if named.
        shape_of: Option<PathBuf>,
    },
}

/// A model name that is neither a folder nor `random-init[:DIR]`.
#[derive(Debug, thiserror::Error)]
#[error("`{0}` names no model: give a checkpoint folder, `random-init` or `random-init:DIR`")]
pub struct ModelSpecError(pub String);

impl std::str::FromStr for ModelSpec {
    type Err = ModelSpecError;

    fn from_str(text: &str) -> Result<ModelSpec, ModelSpecError> {
        match text.strip_prefix(RANDOM_INIT) {
            Some("") => Ok(ModelSpec::RandomInit { shape_of: None }),
            Some(rest) => match rest.strip_prefix(':') {
                Some(dir) if !dir.is_empty() => Ok(ModelSpec::RandomInit {
                    shape_of: Some(PathBuf::from(dir)),
                }),
                _ => Err(ModelSpecError(text.to_string())),
            },
            None if text.is_empty() => Err(ModelSpecError(text.to_string())),
            None => Ok(ModelSpec::Trained(PathBuf::from(text))),
        }
    }
}

impl ModelSpec {
    /// The checkpoint folder and the predictor to run from it; `None` for a
    /// `random-init` that names no folder.
    pub fn resolve(&self, init_seed: u64) -> Option<(&Path, PredictorChoice)> {
        match self {
            ModelSpec::Trained(dir) => Some((dir, PredictorChoice::Trained)),
            ModelSpec::RandomInit { shape_of } => shape_of
                .as_deref()
                .map(|dir| (dir, PredictorChoice::RandomInit { seed: init_seed })),
        }
    }
}

/// What `plannable train` records about a run in the checkpoint's
/// `config.json`, under [`TRAINING_KEY`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingRecord {
    /// Every setting of the run.
    pub settings: TrainConfig,
    /// The manifest of the latent cache it trained on: the encoder, its
    /// weights, the token reduction and the preprocessing.
    pub latents: CacheManifest,
    /// The cache's statistics file.
    pub stats: PathBuf,
    /// The copy of those statistics in the checkpoint folder.
    pub stats_copy: String,
    /// The run's seed.
    pub seed: u64,
    /// The epoch whose weights were kept (lowest validation loss).
    pub best_epoch: usize,
    /// Its validation loss.
    pub best_val_loss: f64,
    /// The validation loss of predicting no motion.
    pub no_motion_val_loss: f64,
    /// Training windows.
    pub train_windows: usize,
    /// Validation windows.
    pub val_windows: usize,
}

/// Writes `dir/config.json`: the predictor's configuration with `record`
/// under [`TRAINING_KEY`], atomically.
pub fn write_config(
    dir: &Path,
    config: &PredictorConfig,
    record: &TrainingRecord,
) -> std::io::Result<()> {
    let mut value = serde_json::to_value(config).expect("a config serialises");
    value
        .as_object_mut()
        .expect("a config is an object")
        .insert(
            TRAINING_KEY.to_string(),
            serde_json::to_value(record).expect("a record serialises"),
        );
    let text = serde_json::to_string_pretty(&value).expect("serialises") + "\n";
    write_atomic(&dir.join(CONFIG_FILE), text.as_bytes())
}

/// The training record of the checkpoint in `dir`; `None` for a
/// `config.json` that has none (a bare [`Checkpoint::save`]).
pub fn read_training_record(dir: &Path) -> Result<Option<TrainingRecord>, CheckpointError> {
    let (path, value) = read_config_json(dir)?;
    value
        .get(TRAINING_KEY)
        .map(|record| {
            serde_json::from_value(record.clone())
                .map_err(|source| CheckpointError::Json { path, source })
        })
        .transpose()
}

/// Why a checkpoint folder could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum TrainedModelError {
    /// A file of the checkpoint is missing.
    #[error("{dir} is not a predictor checkpoint: it has no {file} (a folder written by `plannable train` holds {CONFIG_FILE}, {WEIGHTS_FILE} and {STATS_FILE})")]
    NotACheckpoint {
        /// The folder.
        dir: PathBuf,
        /// The first missing file.
        file: &'static str,
    },
    /// `config.json` has no training record, so the latents are unknown.
    #[error("{path} has no `{TRAINING_KEY}` record naming the latents the predictor was trained on; use a checkpoint written by `plannable train`")]
    NoTrainingRecord {
        /// The config file.
        path: PathBuf,
    },
    /// The weights or the configuration are unusable.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The statistics file is unusable.
    #[error(transparent)]
    Stats(#[from] StatsError),
    /// The untrained control cannot be built in the checkpoint's shape.
    #[error("{path}: cannot build the random-init predictor")]
    RandomInit {
        /// The config file.
        path: PathBuf,
        /// Why.
        source: ConfigError,
    },
    /// A file could not be read to hash it.
    #[error("cannot read {path} to hash it")]
    Hash {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
}

impl Classify for TrainedModelError {
    fn is_input_error(&self) -> bool {
        !matches!(self, TrainedModelError::Hash { .. })
    }
}

/// A trained checkpoint folder, opened and checked: the predictor chosen to
/// run, what it was trained on, the statistics it standardises with, and
/// the hashes that identify it.
#[derive(Debug)]
pub struct TrainedModel {
    /// The folder.
    pub dir: PathBuf,
    /// The predictor that runs (trained, or random-init in its shape).
    pub checkpoint: Checkpoint,
    /// Which one it is.
    pub choice: PredictorChoice,
    /// The training record of `config.json`.
    pub record: TrainingRecord,
    /// The training cache's statistics ([`STATS_FILE`]).
    pub standardiser: Standardiser,
    /// SHA-256 of [`WEIGHTS_FILE`] (the trained weights, also for random-init).
    pub weights_sha256: String,
    /// SHA-256 of [`STATS_FILE`].
    pub stats_sha256: String,
}

impl TrainedModel {
    /// Opens the checkpoint in `dir` onto `device`: refuses a folder without
    /// its three files or its training record (naming what is missing),
    /// weights that disagree with the configuration or with the recorded
    /// latents, and statistics of another shape.
    pub fn open(
        dir: &Path,
        choice: PredictorChoice,
        device: Device,
    ) -> Result<TrainedModel, TrainedModelError> {
        if let Some(file) = [CONFIG_FILE, WEIGHTS_FILE, STATS_FILE]
            .into_iter()
            .find(|f| !dir.join(f).is_file())
        {
            return Err(TrainedModelError::NotACheckpoint {
                dir: dir.to_path_buf(),
                file,
            });
        }
        let record =
            read_training_record(dir)?.ok_or_else(|| TrainedModelError::NoTrainingRecord {
                path: dir.join(CONFIG_FILE),
            })?;
        let latents = &record.latents;
        let trained =
            Checkpoint::load_for_latents(dir, device, latents.dim, latents.tokens_per_state)?;
        let checkpoint = match choice {
            PredictorChoice::Trained => trained,
            PredictorChoice::RandomInit { seed } => {
                Checkpoint::random_init(trained.predictor.config().clone(), seed as i64, device)
                    .map_err(|source| TrainedModelError::RandomInit {
                        path: dir.join(CONFIG_FILE),
                        source,
                    })?
            }
        };
        let stats = dir.join(STATS_FILE);
        let standardiser = Standardiser::load(&stats, latents.tokens_per_state, latents.dim)?;
        let hash = |path: PathBuf| {
            sha256_file(&path).map_err(|source| TrainedModelError::Hash { path, source })
        };
        Ok(TrainedModel {
            dir: dir.to_path_buf(),
            weights_sha256: hash(dir.join(WEIGHTS_FILE))?,
            stats_sha256: hash(stats)?,
            checkpoint,
            choice,
            record,
            standardiser,
        })
    }

    /// The manifest of the latent cache the predictor was trained on.
    pub fn trained_on(&self) -> &CacheManifest {
        &self.record.latents
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_names_parse_to_folders_and_the_untrained_control() {
        let parse = |s: &str| s.parse::<ModelSpec>();
        assert_eq!(
            parse("models/a").unwrap(),
            ModelSpec::Trained("models/a".into())
        );
        assert_eq!(
            parse("random-init").unwrap(),
            ModelSpec::RandomInit { shape_of: None }
        );
        assert_eq!(
            parse("random-init:models/a").unwrap(),
            ModelSpec::RandomInit {
                shape_of: Some("models/a".into())
            }
        );
        for bad in ["", "random-init:", "random-initx"] {
            assert!(parse(bad).is_err(), "{bad}");
        }
        let spec = parse("random-init:m").unwrap();
        assert_eq!(
            spec.resolve(3),
            Some((Path::new("m"), PredictorChoice::RandomInit { seed: 3 }))
        );
        assert_eq!(parse("random-init").unwrap().resolve(3), None);
    }

    #[test]
    fn a_folder_without_its_files_is_refused_naming_the_first_missing_file() {
        let dir = tempfile::tempdir().unwrap();
        let err = TrainedModel::open(dir.path(), PredictorChoice::Trained, Device::Cpu)
            .err()
            .unwrap();
        assert!(
            matches!(
                err,
                TrainedModelError::NotACheckpoint {
                    file: CONFIG_FILE,
                    ..
                }
            ),
            "{err}"
        );
        let msg = err.to_string();
        assert!(msg.contains(&dir.path().display().to_string()), "{msg}");
        std::fs::write(dir.path().join(CONFIG_FILE), "{}").unwrap();
        std::fs::write(dir.path().join(WEIGHTS_FILE), "").unwrap();
        let err = TrainedModel::open(dir.path(), PredictorChoice::Trained, Device::Cpu)
            .err()
            .unwrap();
        assert!(err.to_string().contains(STATS_FILE), "{err}");
    }

    #[test]
    fn a_config_without_a_training_record_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = PredictorConfig {
            width: 16,
            depth: 1,
            heads: 2,
            ..PredictorConfig::baseline(4, 1)
        };
        Checkpoint::random_init(cfg, 0, Device::Cpu)
            .unwrap()
            .save(dir.path())
            .unwrap();
        std::fs::write(dir.path().join(STATS_FILE), "").unwrap();
        let err = TrainedModel::open(dir.path(), PredictorChoice::Trained, Device::Cpu)
            .err()
            .unwrap();
        assert!(
            matches!(err, TrainedModelError::NoTrainingRecord { .. }),
            "{err}"
        );
        assert!(read_training_record(dir.path()).unwrap().is_none());
    }
}
