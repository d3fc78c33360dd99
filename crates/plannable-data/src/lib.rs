//! The data room of plannable: LeRobot v3 datasets ([`lerobot`]), episode
//! collection from an env ([`episode`], [`collect`], [`gate`]), durable file
//! writes ([`fsutil`]), latent caches ([`latents`]), deterministic seeding
//! ([`seeding`]) and synthetic caches for tests ([`synthetic`]).

pub mod collect;
pub mod episode;
pub mod fsutil;
pub mod gate;
pub mod latents;
pub mod lerobot;
pub mod seeding;
pub mod synthetic;

/// Any error of this crate, for callers that need to tell input errors
/// (exit status 2) from runtime failures.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A collection failed.
    #[error(transparent)]
    Collect(#[from] collect::CollectError),
    /// A dataset could not be read or written.
    #[error(transparent)]
    Dataset(#[from] lerobot::DatasetError),
}

impl DataError {
    /// Whether the user can fix this by changing what they asked for.
    pub fn is_input_error(&self) -> bool {
        match self {
            DataError::Collect(e) => e.is_input_error(),
            DataError::Dataset(e) => e.is_input_error(),
        }
    }
}
