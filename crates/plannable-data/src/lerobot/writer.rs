//! The dataset writer: creates a dataset or resumes one, and appends complete episodes durably.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

use super::data::{write_data_file, FrameIndices};
use super::episode::{ColumnData, Episode, ExtraValue};
use super::error::{io_err, DatasetError, Result};
use super::info::{default_features, DatasetInfo, Dtype, FeatureSpec, InfoJson};
use super::layout::{
    create_dir, info_path, is_partial, list, list_numbered_files, load_committed, numbered_file,
    numbered_path, plannable_path, replace_json, stats_path, tasks_path, Committed, MetaFile,
    EPISODES_PER_META_FILE,
};
use super::meta::{write_episodes_file, write_tasks_file, EpisodeMeta};
use super::stats::{aggregate_episodes, column_stats, stats_json};

/// Appends episodes to a LeRobot v3.0 dataset folder, one complete episode at a time.
///
/// Each [`LeRobotWriter::write_episode`] writes the episode's data file, then rewrites
/// `meta/episodes`, `meta/tasks.parquet`, `meta/stats.json` and finally `meta/info.json`, each
/// through a temporary file that is fsynced and renamed into place. `meta/info.json` is the
/// commit point, so a crash at any moment leaves the dataset with every episode either fully
/// present or absent; [`LeRobotWriter::open`] removes the leftovers of an interrupted write.
/// One writer per folder at a time.
#[derive(Debug)]
pub struct LeRobotWriter {
    dir: PathBuf,
    info: DatasetInfo,
    tasks: Vec<String>,
    episodes: Vec<EpisodeMeta>,
}

impl LeRobotWriter {
    /// Starts a new, empty dataset in `dir` (created if needed); fails if `dir` already holds
    /// one. Leftovers of an earlier attempt without `meta/info.json` are removed.
    pub fn create(dir: impl AsRef<Path>, info: DatasetInfo) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        let info = info.normalized();
        info.validate()?;
        if info_path(&dir).exists() {
            return Err(DatasetError::AlreadyExists { dir });
        }
        let writer = LeRobotWriter {
            dir,
            info,
            tasks: Vec::new(),
            episodes: Vec::new(),
        };
        create_dir(&writer.dir.join("meta"))?;
        let stale_records: Vec<MetaFile> =
            list_numbered_files(&writer.dir.join("meta").join("episodes"))?
                .into_iter()
                .map(|(chunk, file, path)| MetaFile {
                    path,
                    chunk,
                    file,
                    records: 0,
                    complete: 0,
                })
                .collect();
        writer.remove_leftovers(&stale_records)?;
        for stale in [tasks_path(&writer.dir), stats_path(&writer.dir)] {
            remove_if_present(&stale)?;
        }
        replace_json(&plannable_path(&writer.dir), &writer.info.plannable)?;
        replace_json(&info_path(&writer.dir), &writer.info_json())?;
        Ok(writer)
    }

    /// Resumes the dataset in `dir`, which must have been written with exactly `expected`'s
    /// fps, robot type, features and plannable settings; the leftovers of an interrupted write
    /// (temporary files, data files and records of episodes `meta/info.json` does not count)
    /// are removed. [`LeRobotWriter::completed_episodes`] then lists the episodes to skip.
    pub fn open(dir: impl AsRef<Path>, expected: DatasetInfo) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        let expected = expected.normalized();
        let committed = load_committed(&dir)?;
        if committed.info.is_v2() {
            return Err(DatasetError::AppendVersion {
                path: info_path(&dir),
                found: committed.info.codebase_version().to_string(),
            });
        }
        check_settings(&dir, &committed, &expected)?;
        let Committed {
            tasks,
            episodes,
            meta_files,
            ..
        } = committed;
        let writer = LeRobotWriter {
            dir,
            info: expected,
            tasks,
            episodes,
        };
        writer.remove_leftovers(&meta_files)?;
        if !writer.episodes.is_empty() {
            writer.write_stats()?;
        }
        Ok(writer)
    }

    /// The dataset folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The dataset's features and settings.
    pub fn info(&self) -> &DatasetInfo {
        &self.info
    }

    /// The complete episodes, by episode index.
    pub fn completed_episodes(&self) -> &[EpisodeMeta] {
        &self.episodes
    }

    /// Task strings by task index.
    pub fn tasks(&self) -> &[String] {
        &self.tasks
    }

    /// The number of frames in the complete episodes.
    pub fn total_frames(&self) -> u64 {
        self.episodes.last().map_or(0, |e| e.dataset_to_index)
    }

    /// Appends one complete episode and makes it durable; returns its metadata.
    ///
    /// Its `episode_index` is the number of complete episodes before it, its global `index`
    /// continues from the previous total, and `timestamp = frame_index / fps`. If writing
    /// fails, the episode is not part of the dataset and the writer can go on.
    pub fn write_episode(&mut self, episode: &Episode) -> Result<EpisodeMeta> {
        episode.check(&self.info)?;
        check_extra_types(&self.episodes, &episode.extras)?;
        let episode_index = self.episodes.len() as u64;
        let known_task = self.tasks.iter().position(|t| *t == episode.task);
        let indices = FrameIndices {
            episode_index,
            task_index: known_task.unwrap_or(self.tasks.len()) as u64,
            first_index: self.total_frames(),
            fps: self.info.fps,
        };
        let defaults = indices.columns(episode.length);
        let features = self.all_features();
        let columns: Vec<(&FeatureSpec, &ColumnData)> = features
            .iter()
            .zip(
                self.info
                    .features
                    .iter()
                    .map(|f| &episode.columns[&f.name])
                    .chain(&defaults),
            )
            .collect();
        let stats = columns
            .iter()
            .map(|(f, c)| Ok((f.name.clone(), column_stats(f, c)?)))
            .collect::<Result<_>>()?;
        let (data_chunk_index, data_file_index, data_path) =
            numbered_file(&self.dir, "data", episode_index);
        write_data_file(&data_path, &columns)?;
        let (meta_chunk_index, meta_file_index, _) = meta_file(&self.dir, episode_index);
        let meta = EpisodeMeta {
            episode_index,
            tasks: vec![episode.task.clone()],
            length: episode.length as u64,
            data_chunk_index,
            data_file_index,
            dataset_from_index: indices.first_index,
            dataset_to_index: indices.first_index + episode.length as u64,
            meta_chunk_index,
            meta_file_index,
            stats,
            extras: episode.extras.clone(),
        };
        self.commit(meta, known_task.is_none().then(|| episode.task.clone()))
    }

    /// Adds `meta` (and `new_task`, if any) to the dataset by rewriting the metadata: the
    /// episode's records file, the task table, `meta/stats.json`, and last `meta/info.json`,
    /// which commits. On failure the in-memory state is left as it was.
    fn commit(&mut self, meta: EpisodeMeta, new_task: Option<String>) -> Result<EpisodeMeta> {
        let write_tasks = new_task.is_some() || self.episodes.is_empty();
        self.tasks.extend(new_task.clone());
        self.episodes.push(meta);
        let written = self.write_metadata(write_tasks);
        let meta = self.episodes.last().expect("just pushed").clone();
        if written.is_err() {
            self.episodes.pop();
            if new_task.is_some() {
                self.tasks.pop();
            }
        }
        written.map(|()| meta)
    }

    /// Rewrites the last episode's records file, the task table (if `write_tasks`),
    /// `meta/stats.json` and `meta/info.json`, in that order.
    fn write_metadata(&self, write_tasks: bool) -> Result<()> {
        let last = self.episodes.last().expect("called with an episode");
        let (chunk, file, _) = meta_file(&self.dir, last.episode_index);
        self.write_meta_file(chunk, file)?;
        if write_tasks {
            write_tasks_file(&tasks_path(&self.dir), &self.tasks)?;
        }
        self.write_stats()?;
        replace_json(&info_path(&self.dir), &self.info_json())
    }

    /// Rewrites the `meta/episodes` file `chunk-CCC/file-FFF.parquet` with the records of
    /// `episodes` that belong in it.
    fn write_meta_file(&self, chunk: u64, file: u64) -> Result<()> {
        let path = numbered_path(&self.dir.join("meta"), "episodes", chunk, file);
        let records: Vec<EpisodeMeta> = self
            .episodes
            .iter()
            .filter(|e| (e.meta_chunk_index, e.meta_file_index) == (chunk, file))
            .cloned()
            .collect();
        let order: Vec<(String, bool)> = self
            .all_features()
            .into_iter()
            .map(|f| (f.name, f.dtype == Dtype::Image))
            .collect();
        write_episodes_file(&path, &records, &order)
    }

    /// Rewrites `meta/stats.json` from the episodes' statistics.
    fn write_stats(&self) -> Result<()> {
        let features = self.all_features();
        let aggregated = aggregate_episodes(&features, self.episodes.iter().map(|e| &e.stats));
        let is_image = |name: &str| {
            self.info
                .feature(name)
                .is_some_and(|f| f.dtype == Dtype::Image)
        };
        replace_json(&stats_path(&self.dir), &stats_json(&aggregated, is_image))
    }

    /// The `meta/info.json` content for the episodes and tasks held.
    fn info_json(&self) -> InfoJson {
        let (episodes, tasks) = (self.episodes.len() as u64, self.tasks.len() as u64);
        InfoJson::new(&self.info, episodes, self.total_frames(), tasks)
    }

    /// The dataset's features followed by LeRobot's bookkeeping columns.
    fn all_features(&self) -> Vec<FeatureSpec> {
        self.info
            .features
            .iter()
            .cloned()
            .chain(default_features())
            .collect()
    }

    /// Removes what an interrupted write left behind: temporary files, data files of no
    /// complete episode, and records of incomplete episodes in `meta_files`.
    fn remove_leftovers(&self, meta_files: &[MetaFile]) -> Result<()> {
        remove_temp_files(&self.dir)?;
        self.remove_unreferenced_data_files()?;
        for meta_file in meta_files {
            if meta_file.complete == 0 {
                remove_if_present(&meta_file.path)?;
            } else if meta_file.complete < meta_file.records {
                self.write_meta_file(meta_file.chunk, meta_file.file)?;
            }
        }
        Ok(())
    }

    /// Deletes data files that no complete episode refers to.
    fn remove_unreferenced_data_files(&self) -> Result<()> {
        let referenced: BTreeSet<(u64, u64)> = self
            .episodes
            .iter()
            .map(|e| (e.data_chunk_index, e.data_file_index))
            .collect();
        for (chunk, file, path) in list_numbered_files(&self.dir.join("data"))? {
            if !referenced.contains(&(chunk, file)) {
                remove_if_present(&path)?;
            }
        }
        Ok(())
    }
}

/// The `meta/episodes` file for episode `episode_index`'s record.
fn meta_file(dir: &Path, episode_index: u64) -> (u64, u64, PathBuf) {
    numbered_file(
        &dir.join("meta"),
        "episodes",
        episode_index / EPISODES_PER_META_FILE,
    )
}

/// Deletes a file if it exists.
fn remove_if_present(path: &Path) -> Result<()> {
    match fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io_err("remove", path)(e)),
        _ => Ok(()),
    }
}

/// Refuses to resume a dataset whose settings differ from `expected`.
fn check_settings(dir: &Path, committed: &Committed, expected: &DatasetInfo) -> Result<()> {
    let mismatch = |what: String| DatasetError::SettingsMismatch {
        dir: dir.to_path_buf(),
        what,
    };
    let Some(plannable) = &committed.plannable else {
        return Err(mismatch(
            "settings (it has no meta/plannable.json, so it was not written by plannable)".into(),
        ));
    };
    let found = committed.info.dataset_info(plannable.clone());
    match found.difference(expected) {
        Some(what) => Err(mismatch(what)),
        None => Ok(()),
    }
}

/// Refuses an extra whose type differs from the same extra in earlier episodes.
fn check_extra_types(
    episodes: &[EpisodeMeta],
    extras: &BTreeMap<String, ExtraValue>,
) -> Result<()> {
    for (name, value) in extras {
        let earlier = episodes.iter().find_map(|e| e.extras.get(name));
        if let Some(earlier) = earlier.filter(|e| e.type_name() != value.type_name()) {
            return Err(DatasetError::EpisodeMismatch {
                reason: format!(
                    "extra {name:?} is {}, but earlier episodes store it as {}",
                    value.type_name(),
                    earlier.type_name()
                ),
            });
        }
    }
    Ok(())
}

/// Deletes temporary files under `data/` and `meta/` (a temporary file is never complete).
fn remove_temp_files(dir: &Path) -> Result<()> {
    let mut folders = vec![dir.join("data"), dir.join("meta")];
    while let Some(folder) = folders.pop() {
        for (path, name) in list(&folder)? {
            if path.is_dir() {
                folders.push(path);
            } else if is_partial(&name) {
                remove_if_present(&path)?;
            }
        }
    }
    Ok(())
}
