//! The error type of the LeRobot dataset reader and writer.

use super::info::DATA_PATH_TEMPLATE as DATA_PATH_EXAMPLE;
use plannable_core::Classify;
use std::path::PathBuf;

/// Everything that can go wrong while writing or reading a LeRobot v3.0 dataset.
///
/// Each message is one sentence that names the file or folder involved and says what was
/// expected, so a command-line tool can print it as is.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file-system operation failed.
    #[error("could not {action} {}", path.display())]
    Io {
        /// What was being done ("read", "create", "rename into place", ...).
        action: &'static str,
        /// The file or folder involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// A durable write through [`plannable_core::fsutil`] failed; the message names the file.
    #[error(transparent)]
    Write(std::io::Error),

    /// The folder holds no `meta/info.json`, so it is not a LeRobot dataset.
    #[error("{} does not exist; expected a LeRobot v3.0 dataset folder with meta/info.json", path.display())]
    MissingInfo {
        /// The missing `meta/info.json`.
        path: PathBuf,
    },

    /// A JSON metadata file could not be parsed or does not have the expected fields.
    #[error("{} is not valid LeRobot metadata", path.display())]
    Json {
        /// The JSON file.
        path: PathBuf,
        /// The parse error.
        #[source]
        source: serde_json::Error,
    },

    /// A path that data names (a template of `meta/info.json`, or the file
    /// it resolves to through a symlink) leads outside the dataset folder.
    #[error("{} field `{field}` is {value:?}, which leads outside the dataset folder; expected a relative path inside it, such as {DATA_PATH_EXAMPLE:?}", path.display())]
    PathOutside {
        /// The `meta/info.json`.
        path: PathBuf,
        /// The field (`data_path`, `video_path`).
        field: &'static str,
        /// The path it gives (or resolves to).
        value: String,
    },

    /// `meta/info.json` declares a format version this reader does not understand.
    #[error("{} has codebase_version {found:?}, expected \"v3.0\" (convert older datasets with LeRobot's convert_dataset_v21_to_v30)", path.display())]
    WrongVersion {
        /// The `meta/info.json`.
        path: PathBuf,
        /// The version it declares.
        found: String,
    },

    /// A parquet file could not be opened or decoded (for example truncated or corrupt).
    #[error("{} is not a readable parquet file (truncated or corrupt?)", path.display())]
    Parquet {
        /// The parquet file.
        path: PathBuf,
        /// The parquet error.
        #[source]
        source: parquet::errors::ParquetError,
    },

    /// Encoding a parquet file failed.
    #[error("could not encode the parquet file {}", path.display())]
    ParquetWrite {
        /// The parquet file being written.
        path: PathBuf,
        /// The parquet error.
        #[source]
        source: parquet::errors::ParquetError,
    },

    /// Arrow data read from, or about to be written to, a parquet file is malformed.
    #[error("{} holds malformed Arrow data", path.display())]
    Arrow {
        /// The parquet file.
        path: PathBuf,
        /// The Arrow error.
        #[source]
        source: arrow_schema::ArrowError,
    },

    /// A parquet file lacks a column the metadata says it has.
    #[error("{} has no column {column:?}, which the dataset metadata declares", path.display())]
    MissingColumn {
        /// The parquet file.
        path: PathBuf,
        /// The missing column.
        column: String,
    },

    /// A parquet column has a different type than the metadata declares.
    #[error("{} stores column {column:?} as {found}, expected {expected}", path.display())]
    ColumnType {
        /// The parquet file.
        path: PathBuf,
        /// The column.
        column: String,
        /// What the metadata implies.
        expected: String,
        /// What the file holds.
        found: String,
    },

    /// The metadata files of a dataset contradict each other or themselves.
    #[error("{} is inconsistent: {reason}", path.display())]
    Inconsistent {
        /// The file whose content is inconsistent.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },

    /// A feature declaration is not supported or not valid.
    #[error("feature {name:?} is invalid: {reason}")]
    InvalidFeature {
        /// The feature name.
        name: String,
        /// What is wrong with it.
        reason: String,
    },

    /// An episode handed to the writer does not match the dataset's features.
    #[error("the episode does not match the dataset's features: {reason}")]
    EpisodeMismatch {
        /// What does not match.
        reason: String,
    },

    /// `create` was called on a folder that already holds a dataset.
    #[error("{} already holds a LeRobot dataset (meta/info.json exists); resume it with LeRobotWriter::open or choose a new folder", dir.display())]
    AlreadyExists {
        /// The dataset folder.
        dir: PathBuf,
    },

    /// `open` found a dataset collected with different features or settings.
    #[error("the dataset in {} was collected with different {what}; refusing to append to it (use a new folder or the original settings)", dir.display())]
    SettingsMismatch {
        /// The dataset folder.
        dir: PathBuf,
        /// Which settings differ, with both values.
        what: String,
    },

    /// An episode index past the end of the dataset was requested.
    #[error("{} has {total} episodes, so episode {index} does not exist", dir.display())]
    EpisodeNotFound {
        /// The dataset folder.
        dir: PathBuf,
        /// The requested episode index.
        index: u64,
        /// The number of episodes in the dataset.
        total: u64,
    },

    /// Bytes that should be a PNG image could not be decoded or encoded.
    #[error("{what} is not a valid 8-bit PNG image: {reason}")]
    Png {
        /// Which image (feature and frame).
        what: String,
        /// The decoder's complaint.
        reason: String,
    },
}

/// Shorthand for results in this module.
impl Classify for DatasetError {
    fn is_input_error(&self) -> bool {
        !matches!(
            self,
            DatasetError::Io { .. } | DatasetError::Write(_) | DatasetError::ParquetWrite { .. }
        )
    }
}

/// Result alias of the dataset module.
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;

/// Builds a closure that wraps an `io::Error` with the action and path it concerns.
pub(crate) fn io_err(
    action: &'static str,
    path: impl Into<PathBuf>,
) -> impl FnOnce(std::io::Error) -> DatasetError {
    let path = path.into();
    move |source| DatasetError::Io {
        action,
        path,
        source,
    }
}
