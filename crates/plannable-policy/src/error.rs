//! What can go wrong with a built-in policy: training it, storing it,
//! opening it, asking it for proposals.

use std::path::PathBuf;

/// A failure of the built-in policy, one sentence each.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The folder holds no trained policy.
    #[error("{} holds no built-in policy (no {}); train one with `plannable train-policy`", dir.display(), crate::checkpoint::POLICY_RECORD)]
    NotAPolicy {
        /// The folder.
        dir: PathBuf,
    },
    /// The policy record cannot be read.
    #[error("{}: {reason}", path.display())]
    BadRecord {
        /// The record file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The output folder already holds a policy.
    #[error("{} already holds a trained policy; choose another output folder", dir.display())]
    Occupied {
        /// The folder.
        dir: PathBuf,
    },
    /// The policy was not trained on the task.
    #[error("the built-in policy was trained on {}, not on {task}", trained.join(", "))]
    UnknownTask {
        /// The task asked for.
        task: String,
        /// The tasks it knows.
        trained: Vec<String>,
    },
    /// The dataset holds no usable expert demonstration.
    #[error("{} holds no expert episode of at least two frames to clone", dataset.display())]
    NoDemonstrations {
        /// The dataset folder.
        dataset: PathBuf,
    },
    /// A dataset episode lacks a column the policy learns from.
    #[error("episode {episode} of {} has no {column} column of {width} values per frame", dataset.display())]
    MissingColumn {
        /// The dataset folder.
        dataset: PathBuf,
        /// The episode index.
        episode: u64,
        /// The column.
        column: &'static str,
        /// Its expected width.
        width: usize,
    },
    /// A setting cannot be used.
    #[error(transparent)]
    Setting(#[from] plannable_core::InvalidSetting),
    /// The dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] plannable_data::lerobot::DatasetError),
    /// A file could not be read or written.
    #[error("{}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The failure.
        source: std::io::Error,
    },
    /// libtorch failed.
    #[error("libtorch failed with the built-in policy")]
    Torch(#[from] tch::TchError),
}

impl plannable_core::Classify for PolicyError {
    fn is_input_error(&self) -> bool {
        match self {
            PolicyError::Io { .. } | PolicyError::Torch(_) => false,
            PolicyError::Dataset(e) => e.is_input_error(),
            _ => true,
        }
    }
}
