//! The dataset reader: metadata, tasks, episode records and one episode's columns.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::data::read_episode_rows;
use super::episode::ColumnData;
use super::error::{DatasetError, Result};
use super::info::{DatasetInfo, InfoJson};
use super::layout::load_committed;
use super::meta::EpisodeMeta;
use super::stats::FeatureStats;

/// A LeRobot v3.0 dataset opened for reading (written here or by LeRobot).
///
/// Only complete episodes (those `meta/info.json` counts) are visible.
#[derive(Debug)]
pub struct LeRobotDataset {
    dir: PathBuf,
    info_json: InfoJson,
    info: DatasetInfo,
    tasks: Vec<String>,
    episodes: Vec<EpisodeMeta>,
    stats: Option<BTreeMap<String, FeatureStats>>,
}

/// One episode read back: its record and every stored column, including LeRobot's
/// bookkeeping columns (`timestamp`, `frame_index`, `episode_index`, `index`, `task_index`).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeData {
    /// The episode's record from `meta/episodes`.
    pub meta: EpisodeMeta,
    /// Columns by feature name (video features, stored in MP4 files, are not included).
    pub columns: BTreeMap<String, ColumnData>,
}

impl EpisodeData {
    /// The column of feature `name`.
    pub fn column(&self, name: &str) -> Option<&ColumnData> {
        self.columns.get(name)
    }
}

impl LeRobotDataset {
    /// Opens the dataset in `dir`, reading and cross-checking its metadata.
    pub fn open(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        let committed = load_committed(&dir)?;
        let plannable = committed.plannable.unwrap_or(serde_json::Value::Null);
        Ok(LeRobotDataset {
            info: committed.info.dataset_info(plannable),
            info_json: committed.info,
            tasks: committed.tasks,
            episodes: committed.episodes,
            stats: committed.stats,
            dir,
        })
    }

    /// The dataset folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The dataset's features (without the bookkeeping columns) and settings.
    pub fn info(&self) -> &DatasetInfo {
        &self.info
    }

    /// The number of frames over all episodes.
    pub fn total_frames(&self) -> u64 {
        self.info_json.total_frames
    }

    /// Task strings by task index.
    pub fn tasks(&self) -> &[String] {
        &self.tasks
    }

    /// The episode records, by episode index.
    pub fn episodes(&self) -> &[EpisodeMeta] {
        &self.episodes
    }

    /// The aggregated statistics of `meta/stats.json` by feature, if the file exists.
    pub fn stats(&self) -> Option<&BTreeMap<String, FeatureStats>> {
        self.stats.as_ref()
    }

    /// Reads every stored column of episode `episode_index`.
    pub fn read_episode(&self, episode_index: u64) -> Result<EpisodeData> {
        let meta = self.episodes.get(episode_index as usize).ok_or_else(|| {
            DatasetError::EpisodeNotFound {
                dir: self.dir.clone(),
                index: episode_index,
                total: self.episodes.len() as u64,
            }
        })?;
        let path = self.dir.join(
            self.info_json
                .data_file(meta.data_chunk_index, meta.data_file_index),
        );
        // The template stays inside (checked when info.json was read); a
        // symlink on the way must too.
        if let (Ok(root), Ok(file)) = (self.dir.canonicalize(), path.canonicalize()) {
            if !file.starts_with(&root) {
                return Err(DatasetError::PathOutside {
                    path: self.dir.join("meta/info.json"),
                    field: "data_path",
                    value: file.display().to_string(),
                });
            }
        }
        let columns = read_episode_rows(
            &path,
            &self.info_json.all_features(),
            episode_index,
            meta.length,
        )?;
        Ok(EpisodeData {
            meta: meta.clone(),
            columns,
        })
    }
}
