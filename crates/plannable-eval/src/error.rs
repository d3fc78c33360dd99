//! What can stop a diagnostic before it measures anything.

use std::path::PathBuf;

use plannable_core::{Classify, InvalidSetting};
use plannable_data::latents::LatentError;
use plannable_model::{CheckpointError, TrainedModelError};

/// What can stop a diagnostic before it measures anything.
#[derive(Debug, thiserror::Error)]
pub enum DiagError {
    /// The latent cache could not be read.
    #[error(transparent)]
    Latents(#[from] LatentError),
    /// A checkpoint folder could not be opened.
    #[error(transparent)]
    Model(#[from] TrainedModelError),
    /// A predictor could not be built.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A setting is unusable, alone or for this cache; it names the setting's
    /// configuration key.
    #[error(transparent)]
    Setting(#[from] InvalidSetting),
    /// A model or the cache is unusable (a model given twice, a checkpoint
    /// trained on other latents, no expert episode); the message says why.
    #[error("{0}")]
    Input(String),
    /// The probe needs validation episodes and the cache has none.
    #[error(
        "{}: the latent cache has no validation episode (every fifth episode of a task \
         validates); collect at least 5 episodes of a task",
        cache.display()
    )]
    NoValidationEpisode {
        /// The cache.
        cache: PathBuf,
    },
    /// The probe's decoder needs training states and the cache has none.
    #[error(
        "{}: the training split holds no state to fit the decoder on",
        cache.display()
    )]
    NoTrainingState {
        /// The cache.
        cache: PathBuf,
    },
    /// No validation transition moves the object enough to be probed.
    #[error(
        "{}: no validation transition moves the object more than {min_displacement_mm} mm \
         within any lookahead; the probe needs validation episodes in which the object moves",
        cache.display()
    )]
    NoMovingObject {
        /// The cache.
        cache: PathBuf,
        /// The displacement a transition must exceed, mm.
        min_displacement_mm: f64,
    },
}

impl Classify for DiagError {
    fn is_input_error(&self) -> bool {
        match self {
            DiagError::Latents(e) => e.is_input_error(),
            DiagError::Model(e) => e.is_input_error(),
            DiagError::Checkpoint(_)
            | DiagError::Setting(_)
            | DiagError::Input(_)
            | DiagError::NoValidationEpisode { .. }
            | DiagError::NoTrainingState { .. }
            | DiagError::NoMovingObject { .. } => true,
        }
    }
}
