//! The model room of plannable, on tch (libtorch): choosing a device and
//! reporting the linked libtorch; the action-conditioned predictor with its
//! KV-cached rollout; checkpoints; timing one CEM decision's predictor work;
//! training it on a latent cache; the score `J` of imagined futures and the
//! feature standardisation shared by every consumer of latents.

pub mod adamw;
pub mod checkpoint;
pub mod config;
pub mod device;
pub mod predictor;
pub mod resume;
pub mod score;
pub mod standardise;
pub mod train;
pub mod trained;
pub mod windows;

pub use checkpoint::{Checkpoint, CheckpointError, CONFIG_FILE, WEIGHTS_FILE};
pub use config::{ConfigError, PredictorConfig};
pub use device::{parse_device, TorchInfo};
pub use predictor::Predictor;
pub use score::{score, step_distances, Distance};
pub use standardise::{Standardiser, StatsError};
pub use train::{
    train, EpochRecord, RunMode, StepProgress, TrainConfig, TrainError, TrainMonitor, TrainSummary,
};
pub use trained::{
    read_training_record, ModelSpec, ModelSpecError, PredictorChoice, TrainedModel,
    TrainedModelError, TrainingRecord, RANDOM_INIT, STATS_FILE, TRAINING_KEY,
};
