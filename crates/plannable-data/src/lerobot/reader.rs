//! The dataset reader: metadata, tasks, episode records and one episode's columns.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::data::read_episode_rows;
use super::episode::{ColumnData, ExtraValue};
use super::error::{DatasetError, Result};
use super::image::{decode_image_rgb, RgbImage};
use super::info::{
    default_features, format_template, stays_inside, DatasetInfo, Dtype, FeatureSpec, InfoJson,
    TemplateValue, VideoInfo,
};
use super::layout::load_committed;
use super::meta::EpisodeMeta;
use super::stats::FeatureStats;
use super::video::decode_at;

/// A LeRobot dataset opened for reading (written here or by LeRobot): codebase v3.0, or the
/// older v2.0 / v2.1 layouts (one data file and one video per episode, JSON-lines metadata).
///
/// Only complete episodes (those `meta/info.json` counts) are visible. Image features (PNG or
/// JPEG bytes in the parquet data) and video features (MP4 files, decoded with the system
/// `ffmpeg`) are read with [`LeRobotDataset::read_frames`].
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

    /// The format version `meta/info.json` declares: `"v2.0"`, `"v2.1"` or `"v3.0"`.
    pub fn codebase_version(&self) -> &str {
        self.info_json.codebase_version()
    }

    /// Frames per second (`fps` of `meta/info.json`).
    pub fn fps(&self) -> f64 {
        f64::from(self.info_json.fps())
    }

    /// The image and video features, in `meta/info.json` order.
    pub fn cameras(&self) -> Vec<&FeatureSpec> {
        self.info
            .features
            .iter()
            .filter(|f| matches!(f.dtype, Dtype::Image | Dtype::Video))
            .collect()
    }

    /// What `meta/info.json` records about how video feature `name` is encoded (its `info`, or
    /// v2.0 `video_info`, entry), if anything.
    pub fn video_info(&self, name: &str) -> Option<VideoInfo> {
        self.info_json.video_info(name)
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

    /// The record of episode `episode_index`.
    fn episode(&self, episode_index: u64) -> Result<&EpisodeMeta> {
        self.episodes
            .get(episode_index as usize)
            .ok_or_else(|| DatasetError::EpisodeNotFound {
                dir: self.dir.clone(),
                index: episode_index,
                total: self.episodes.len() as u64,
            })
    }

    /// Fills the `field` template (`data_path` or `video_path`) and checks that the file stays
    /// inside the dataset folder (also through symlinks) and exists.
    fn resolve(
        &self,
        field: &'static str,
        template: &str,
        values: &[(&str, TemplateValue<'_>)],
        what: String,
    ) -> Result<PathBuf> {
        let info_file = self.dir.join("meta").join("info.json");
        let relative =
            format_template(template, values).map_err(|reason| DatasetError::BadTemplate {
                path: info_file.clone(),
                field,
                reason,
            })?;
        let outside = |value: String| DatasetError::PathOutside {
            path: info_file.clone(),
            field,
            value,
        };
        if !stays_inside(&relative) {
            return Err(outside(relative));
        }
        let path = self.dir.join(&relative);
        if !path.is_file() {
            return Err(DatasetError::MissingFile { what, path });
        }
        // The template stays inside (checked when info.json was read); a
        // symlink on the way must too.
        if let (Ok(root), Ok(file)) = (self.dir.canonicalize(), path.canonicalize()) {
            if !file.starts_with(&root) {
                return Err(outside(file.display().to_string()));
            }
        }
        Ok(path)
    }

    /// The data file holding the frames of `meta`'s episode.
    fn data_file(&self, meta: &EpisodeMeta) -> Result<PathBuf> {
        use TemplateValue::Number;
        let what = format!("the data file of episode {}", meta.episode_index);
        let template = &self.info_json.data_path;
        if self.info_json.is_v2() {
            let values = [
                ("episode_chunk", Number(meta.data_chunk_index)),
                ("episode_index", Number(meta.episode_index)),
            ];
            return self.resolve("data_path", template, &values, what);
        }
        let values = [
            ("chunk_index", Number(meta.data_chunk_index)),
            ("file_index", Number(meta.data_file_index)),
        ];
        self.resolve("data_path", template, &values, what)
    }

    /// Reads every stored column of episode `episode_index` (video features, which live in
    /// MP4 files, are left out; see [`LeRobotDataset::read_frames`]).
    ///
    /// 1-D features may be stored as Arrow `fixed_size_list` or `list`, and float features as
    /// float32 or float64 whatever `meta/info.json` declares: the column has the declared type.
    pub fn read_episode(&self, episode_index: u64) -> Result<EpisodeData> {
        let meta = self.episode(episode_index)?;
        let path = self.data_file(meta)?;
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

    /// One decoded RGB frame of `camera` per row of episode `episode_index`, in row order.
    ///
    /// Image features are decoded from the PNG or JPEG bytes in the data file. Video features
    /// are decoded with the system `ffmpeg` (AV1 with `libdav1d`), one call per episode: the
    /// frame of a row is the decoded frame nearest to `from_timestamp + timestamp` (v2.x:
    /// `timestamp`, each episode having its own video), as LeRobot chooses it, and a row whose
    /// nearest frame is [`super::TOLERANCE_S`] or more away is an error.
    pub fn read_frames(&self, episode_index: u64, camera: &str) -> Result<Vec<RgbImage>> {
        let Some(feature) = self.cameras().into_iter().find(|f| f.name == camera) else {
            return Err(DatasetError::UnknownCamera {
                dir: self.dir.clone(),
                camera: camera.to_string(),
                available: self.cameras().iter().map(|f| f.name.clone()).collect(),
            });
        };
        let meta = self.episode(episode_index)?;
        let data_path = self.data_file(meta)?;
        if feature.dtype == Dtype::Image {
            let mut columns = read_episode_rows(
                &data_path,
                std::slice::from_ref(feature),
                episode_index,
                meta.length,
            )?;
            let column = columns
                .remove(camera)
                .unwrap_or(ColumnData::Image(Vec::new()));
            let images = column.as_images().unwrap_or_default();
            return images
                .iter()
                .enumerate()
                .map(|(row, bytes)| {
                    decode_image_rgb(bytes).map_err(|e| match e {
                        DatasetError::Png { reason, .. }
                        | DatasetError::ImageDecode { reason, .. } => DatasetError::ImageDecode {
                            what: format!(
                                "frame {row} of {camera:?} in episode {episode_index} ({})",
                                data_path.display()
                            ),
                            reason,
                        },
                        other => other,
                    })
                })
                .collect();
        }
        let timestamp = default_features()
            .into_iter()
            .find(|f| f.name == "timestamp")
            .expect("a default feature");
        let columns = read_episode_rows(&data_path, &[timestamp], episode_index, meta.length)?;
        let stamps: Vec<f64> = match columns.get("timestamp") {
            Some(ColumnData::Float32 { values, .. }) => {
                values.iter().map(|&t| f64::from(t)).collect()
            }
            Some(ColumnData::Float64 { values, .. }) => values.clone(),
            _ => Vec::new(),
        };
        let (video, from) = self.video_file(meta, camera)?;
        let times: Vec<f64> = stamps.iter().map(|t| from + t).collect();
        decode_at(&video, &times, self.fps())
    }

    /// The video file of `camera` holding episode `meta`, and the time its episode starts at.
    fn video_file(&self, meta: &EpisodeMeta, camera: &str) -> Result<(PathBuf, f64)> {
        use TemplateValue::{Number, Text};
        let info_file = self.dir.join("meta").join("info.json");
        let template = self
            .info_json
            .video_path()
            .ok_or_else(|| DatasetError::Inconsistent {
                path: info_file.clone(),
                reason: format!("{camera:?} is a video feature but video_path is null"),
            })?;
        let what = format!("the {camera:?} video of episode {}", meta.episode_index);
        if self.info_json.is_v2() {
            let values = [
                ("episode_chunk", Number(meta.data_chunk_index)),
                ("episode_index", Number(meta.episode_index)),
                ("video_key", Text(camera)),
            ];
            return Ok((self.resolve("video_path", template, &values, what)?, 0.0));
        }
        let column = |stat: &str| -> Result<&ExtraValue> {
            let column = format!("videos/{camera}/{stat}");
            meta.extras
                .get(&column)
                .ok_or_else(|| DatasetError::MissingVideoLocation {
                    path: self.dir.join("meta").join("episodes"),
                    episode: meta.episode_index,
                    camera: camera.to_string(),
                    column,
                })
        };
        let index = |stat: &str| -> Result<u64> {
            match column(stat)? {
                ExtraValue::Int64(v) if *v >= 0 => Ok(*v as u64),
                other => Err(self.bad_location(meta, camera, stat, other)),
            }
        };
        let from = match column("from_timestamp")? {
            ExtraValue::Float64(v) => *v,
            ExtraValue::Int64(v) => *v as f64,
            other => return Err(self.bad_location(meta, camera, "from_timestamp", other)),
        };
        let values = [
            ("video_key", Text(camera)),
            ("chunk_index", Number(index("chunk_index")?)),
            ("file_index", Number(index("file_index")?)),
        ];
        Ok((self.resolve("video_path", template, &values, what)?, from))
    }

    /// An error for an unusable `videos/<camera>/<stat>` cell of an episode record.
    fn bad_location(
        &self,
        meta: &EpisodeMeta,
        camera: &str,
        stat: &str,
        value: &ExtraValue,
    ) -> DatasetError {
        DatasetError::Inconsistent {
            path: self.dir.join("meta").join("episodes"),
            reason: format!(
                "episode {} has videos/{camera}/{stat} = {value:?}, which is not a valid video location",
                meta.episode_index
            ),
        }
    }
}
