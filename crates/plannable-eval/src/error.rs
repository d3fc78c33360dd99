//! What can stop a diagnostic before it measures anything.

use std::path::PathBuf;

use plannable_core::Classify;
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
    /// A setting or an input is unusable; the message names it.
    #[error("{0}")]
    Input(String),
    /// Reading or writing a file failed.
    #[error("cannot {action} {}: {reason}", path.display())]
    Io {
        /// What was being done.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        reason: String,
    },
}

impl Classify for DiagError {
    fn is_input_error(&self) -> bool {
        match self {
            DiagError::Latents(e) => e.is_input_error(),
            DiagError::Model(e) => e.is_input_error(),
            DiagError::Checkpoint(_) | DiagError::Input(_) => true,
            DiagError::Io { .. } => false,
        }
    }
}
