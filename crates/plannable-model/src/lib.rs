//! The learned half of a world model, on tch (libtorch): the
//! action-conditioned predictor and everything that makes, stores and opens
//! one.
//!
//! - [`Predictor`] (shaped by [`PredictorConfig`]) imagines future latent
//!   states with a KV-cached rollout; [`score`] is the protocol's `J`;
//! - [`Checkpoint`] is a predictor with its variables; [`TrainedModel`] is
//!   **the one contract of a trained checkpoint folder** (weights, the
//!   training record of `config.json`, the statistics, their hashes, and the
//!   untrained `random-init` control of the same shape), opened by every
//!   diagnostic and planner; [`ModelSpec`] is how a user names one;
//! - [`train`] trains a predictor recursively over `H_train` steps on a latent
//!   cache, resumably, taking each linear layer's gradients over all its
//!   uses at once ([`WeightTape`]); [`Standardiser`] applies the training split's
//!   statistics; [`parse_device`] picks the device.

pub mod adamw;
pub mod checkpoint;
pub mod config;
pub mod device;
mod init;
pub mod predictor;
pub mod resume;
pub mod score;
pub mod standardise;
mod tape;
pub mod train;
pub mod trained;
pub mod windows;

pub use checkpoint::{Checkpoint, CheckpointError, CONFIG_FILE, WEIGHTS_FILE};
pub use config::{size_preset, ConfigError, PredictorConfig, SIZE_PRESETS};
pub use device::{parse_device, TorchInfo};
pub use predictor::{Precision, Predictor, WeightTape};
pub use score::{score, step_distances, Distance, RunningScore};
pub use standardise::{Standardiser, StatsError};
pub use train::{
    train, EpochRecord, RunMode, StepProgress, TrainConfig, TrainError, TrainMonitor, TrainSummary,
};
pub use trained::{
    read_training_record, ModelSpec, ModelSpecError, PredictorChoice, TrainedModel,
    TrainedModelError, TrainingRecord, RANDOM_INIT, STATS_FILE, TRAINING_KEY,
};
