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
    #[error("{} does not exist; expected a LeRobot dataset folder (v2.0, v2.1 or v3.0) with meta/info.json", path.display())]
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
    #[error("{} has codebase_version {found:?}, but only v2.0, v2.1 and v3.0 datasets can be read", path.display())]
    WrongVersion {
        /// The `meta/info.json`.
        path: PathBuf,
        /// The version it declares.
        found: String,
    },

    /// The writer was asked to append to a dataset of an older format version.
    #[error("{} has codebase_version {found:?}; only v3.0 datasets can be appended to (convert it with LeRobot's convert_dataset_v21_to_v30 or use a new folder)", path.display())]
    AppendVersion {
        /// The `meta/info.json`.
        path: PathBuf,
        /// The version it declares.
        found: String,
    },

    /// A file the metadata refers to (a data file, a video) does not exist.
    #[error("{what} {} does not exist", path.display())]
    MissingFile {
        /// What the file is ("the data file of episode 3", ...).
        what: String,
        /// The missing file.
        path: PathBuf,
    },

    /// A path template of `meta/info.json` cannot be filled in.
    #[error("{} field `{field}` cannot be used as a path template: it has {reason}", path.display())]
    BadTemplate {
        /// The `meta/info.json`.
        path: PathBuf,
        /// The field (`data_path`, `video_path`).
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },

    /// A camera that the dataset does not have was requested.
    #[error("the dataset in {} has no camera {camera:?}; its cameras (image and video features) are {available:?}", dir.display())]
    UnknownCamera {
        /// The dataset folder.
        dir: PathBuf,
        /// The requested camera.
        camera: String,
        /// The cameras it has.
        available: Vec<String>,
    },

    /// A video feature's episode has no video file location in its record.
    #[error("{} is inconsistent: the record of episode {episode} lacks the column {column:?} that locates its {camera:?} video", path.display())]
    MissingVideoLocation {
        /// The episodes metadata.
        path: PathBuf,
        /// The episode.
        episode: u64,
        /// The camera.
        camera: String,
        /// The missing column.
        column: String,
    },

    /// The `ffmpeg`/`ffprobe` program needed to decode videos could not be run.
    #[error("could not run `{program}` to decode video features ({reason}); install the Debian package ffmpeg")]
    FfmpegMissing {
        /// `ffmpeg` or `ffprobe`.
        program: &'static str,
        /// Why it could not be started.
        reason: String,
    },

    /// No installed FFmpeg decoder handles a video's codec.
    #[error("{} is encoded with codec {codec:?}, which no installed FFmpeg decoder handles (see `ffmpeg -decoders`); install the Debian package libavcodec-extra for more decoders", path.display())]
    UnsupportedCodec {
        /// The video file.
        path: PathBuf,
        /// The codec `ffprobe` reports.
        codec: String,
    },

    /// `ffmpeg` or `ffprobe` failed on a video file.
    #[error("could not decode the video {}: {reason}", path.display())]
    VideoDecode {
        /// The video file.
        path: PathBuf,
        /// What went wrong (ffmpeg's last message).
        reason: String,
    },

    /// No decoded frame lies within LeRobot's tolerance of a frame's timestamp.
    #[error("the video {} has no frame within {tolerance_s} s of timestamp {timestamp:.6} s (the nearest decoded frame is at {nearest:.6} s)", path.display())]
    FrameTimestamp {
        /// The video file.
        path: PathBuf,
        /// The requested time in the video.
        timestamp: f64,
        /// The time of the nearest decoded frame.
        nearest: f64,
        /// The tolerance (LeRobot's `tolerance_s`).
        tolerance_s: f64,
    },

    /// A frame's timestamp lies outside the frames of a video file.
    #[error("timestamp {timestamp:.6} s is outside the video {}, whose frames span {first:.6} s to {last:.6} s", path.display())]
    TimestampOutsideVideo {
        /// The video file.
        path: PathBuf,
        /// The requested time in the video.
        timestamp: f64,
        /// The time of the first frame (of the decoded span).
        first: f64,
        /// The time of the last frame of the video.
        last: f64,
    },

    /// Bytes that should be a JPEG image (or another image format) could not be decoded.
    #[error("{what} is not a decodable image: {reason}")]
    ImageDecode {
        /// Which image (feature and frame).
        what: String,
        /// The decoder's complaint.
        reason: String,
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
