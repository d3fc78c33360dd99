//! LeRobot datasets: a durable, resumable v3.0 episode writer and a reader of v2.0, v2.1 and v3.0.
//!
//! Episodes collected by plannable are stored as LeRobot v3.0 datasets so that LeRobot can
//! train on them, and LeRobot datasets written by others (v2.0/v2.1/v3.0, image features in
//! parquet or video features in MP4 files, see [`LeRobotDataset::read_frames`]) can be read.
//! [`LeRobotWriter`] appends complete episodes; [`LeRobotDataset`] reads them.
//!
//! # On-disk layout
//!
//! ```text
//! <dir>/
//!   meta/info.json                          schema, fps, totals (the commit point)
//!   meta/stats.json                         aggregated per-feature statistics
//!   meta/tasks.parquet                      task strings and their task_index
//!   meta/episodes/chunk-000/file-000.parquet  one record per episode (100 per file)
//!   meta/plannable.json                     plannable's collection settings (LeRobot ignores it)
//!   data/chunk-000/file-000.parquet         frames of episode 0, file-001 of episode 1, ...
//! ```
//!
//! What was matched, and where it comes from in the `huggingface/lerobot` repository:
//!
//! - **`meta/info.json`** — keys and their order from `create_empty_dataset_info`
//!   (`src/lerobot/datasets/utils.py`, later `feature_utils.py`): `codebase_version` `"v3.0"`
//!   (`CODEBASE_VERSION`, `lerobot_dataset.py` / `dataset_metadata.py`), `robot_type`,
//!   `total_episodes`, `total_frames`, `total_tasks`, `chunks_size` (1000),
//!   `data_files_size_in_mb` (100), `video_files_size_in_mb`, `fps` (an integer), `splits`
//!   (`{"train": "0:N"}` as `save_episode` sets it), `data_path`
//!   `"data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"`, `video_path` (null: no
//!   videos), and `features` — the dataset's own features followed by `DEFAULT_FEATURES`
//!   (`timestamp` float32, `frame_index`, `episode_index`, `index`, `task_index` int64, all
//!   shape `[1]`), each `{dtype, shape, names}`. Images have shape `[h, w, 3]` and names
//!   `["height", "width", "channels"]` (`hw_to_dataset_features`), which
//!   `dataset_to_policy_features` needs to read the shape as HWC. Written with a 4-space indent
//!   like `write_json`.
//! - **Collection settings** live in `meta/plannable.json`, not in `info.json`: LeRobot main
//!   parses `info.json` into a typed `DatasetInfo` dataclass (PR #3472) whose `from_dict`
//!   silently drops unknown keys, so an extra key would be lost the first time LeRobot rewrites
//!   the file; LeRobot never looks at other files in `meta/`.
//! - **Data files** — columns and Arrow types as `datasets` writes them for the features
//!   returned by `get_hf_features_from_features`: shape `[1]` → scalar (`Value`), shape `[n]` →
//!   `fixed_size_list<item>[n]` (`Sequence(length=n)`), `image` →
//!   `struct<bytes: binary, path: string>` (`Image()` with the PNG bytes embedded, path null),
//!   plus the `huggingface` schema metadata `{"info": {"features": ...}}` (`Features.arrow_schema`
//!   in `datasets`); snappy compression as in `_save_episode_data`. LeRobot packs episodes into
//!   ~100 MB files and starts a new file on resume; here each episode gets its own file
//!   (`data/chunk-{i / 1000}/file-{i % 1000}`), which LeRobot reads the same way since every
//!   episode record names its file. `timestamp = frame_index / fps`, `index` is global.
//! - **`meta/episodes`** — the record columns of `LeRobotDatasetMetadata.save_episode` /
//!   `_save_episode_metadata`, see [`EpisodeMeta`]; `load_episodes` (`io_utils.py`) drops the
//!   `stats/` columns and keeps any extra columns, so the `plannable/...` extras travel along.
//! - **`meta/tasks.parquet`** — a pandas frame indexed by task string (`write_tasks`,
//!   `load_tasks`), written with `pandas` metadata so `pd.read_parquet` restores the index.
//! - **Statistics** — `compute_episode_stats` / `aggregate_stats` (`compute_stats.py`): every
//!   feature including the bookkeeping columns gets `min`, `max`, `mean`, `std`, `count` and
//!   the quantiles `q01`..`q99`; images per channel on `[0, 1]` with shape `[3, 1, 1]`
//!   (`_assert_type_and_shape` requires that shape for features whose name contains "image").
//!   See [`stats`] for where the numbers differ slightly from LeRobot's estimates.
//!
//! # Durability
//!
//! Every file is written through [`plannable_core::fsutil::write_atomic_with`]: into a `.name.partial`
//! sibling, fsynced, then renamed into place. `meta/info.json` is written last and is the
//! commit point: an episode is complete exactly when its `total_episodes` counts it, so a
//! crash never leaves a data file that the metadata counts as complete.
//! [`LeRobotWriter::open`] deletes `.partial` files, data files no complete episode refers to
//! and records of incomplete episodes, and rewrites `meta/stats.json`. A task added by an
//! interrupted write stays in `meta/tasks.parquet` (task indices never change). Each
//! `meta/episodes` file holds 100 records, so a write rewrites at most 100 records.
//! One writer per folder at a time (collect shards into separate folders).

mod data;
mod episode;
mod error;
mod image;
mod info;
mod layout;
mod legacy;
mod meta;
mod parquet_io;
mod reader;
pub mod stats;
mod video;
mod writer;

pub use episode::{ColumnData, Episode, EpisodeBuffer, ExtraValue};
pub use error::{DatasetError, Result};
pub use image::{decode_image_rgb, decode_jpeg_rgb, decode_png_rgb, encode_png_rgb, RgbImage};
pub use info::{
    DatasetInfo, Dtype, FeatureSpec, VideoInfo, CODEBASE_VERSION, DEFAULT_FEATURE_NAMES,
    IMAGE_AXIS_NAMES, READ_VERSIONS,
};
pub use meta::EpisodeMeta;
pub use reader::{EpisodeData, LeRobotDataset};
pub use stats::FeatureStats;
pub use video::TOLERANCE_S;
pub use writer::LeRobotWriter;
