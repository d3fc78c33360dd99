//! The metadata of LeRobot v2.0 / v2.1 datasets: `meta/episodes.jsonl` and `meta/tasks.jsonl`.
//!
//! In v2.x every episode has its own data file
//! (`data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet`) and its own video per
//! camera (`videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4`,
//! starting at t = 0), with `episode_chunk = episode_index / chunks_size`; the episode records
//! are JSON lines `{"episode_index", "tasks": [...], "length"}` and the tasks JSON lines
//! `{"task_index", "task"}` (LeRobot's `legacy` `load_episodes` / `load_tasks`, and
//! `convert_dataset_v21_to_v30.py`). v2.1's `meta/episodes_stats.jsonl` is not read: the
//! records get empty statistics.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use serde::Deserialize;

use super::error::{io_err, DatasetError, Result};
use super::info::InfoJson;
use super::meta::EpisodeMeta;

/// One line of `meta/episodes.jsonl`.
#[derive(Deserialize)]
struct EpisodeLine {
    episode_index: u64,
    #[serde(default)]
    tasks: Vec<String>,
    length: u64,
}

/// One line of `meta/tasks.jsonl`.
#[derive(Deserialize)]
struct TaskLine {
    task_index: u64,
    task: String,
}

/// The non-empty lines of a JSON-lines file, parsed; a missing file names itself.
fn read_lines<T: for<'de> Deserialize<'de>>(path: &Path, what: &str) -> Result<Vec<T>> {
    if !path.is_file() {
        return Err(DatasetError::MissingFile {
            what: what.to_string(),
            path: path.to_path_buf(),
        });
    }
    let text = fs::read_to_string(path).map_err(io_err("read", path))?;
    text.lines()
        .filter(|line| !line.trim().is_empty())
        .map(|line| {
            serde_json::from_str(line).map_err(|source| DatasetError::Json {
                path: path.to_path_buf(),
                source,
            })
        })
        .collect()
}

/// Reads `meta/tasks.jsonl` into a list indexed by `task_index`.
pub(crate) fn read_v2_tasks(path: &Path) -> Result<Vec<String>> {
    let lines: Vec<TaskLine> = read_lines(path, "the task table of this v2.x dataset,")?;
    let tasks: BTreeMap<u64, String> = lines.into_iter().map(|t| (t.task_index, t.task)).collect();
    if tasks.keys().copied().ne(0..tasks.len() as u64) {
        return Err(DatasetError::Inconsistent {
            path: path.to_path_buf(),
            reason: "task_index values are not 0, 1, 2, ... without gaps".into(),
        });
    }
    Ok(tasks.into_values().collect())
}

/// Reads `meta/episodes.jsonl` into episode records, sorted by index, with the data file
/// location derived (`data_chunk_index = episode_index / chunks_size`, `data_file_index =
/// episode_index`), the global frame range accumulated from the lengths, and no statistics.
pub(crate) fn read_v2_episodes(path: &Path, info: &InfoJson) -> Result<Vec<EpisodeMeta>> {
    let mut lines: Vec<EpisodeLine> =
        read_lines(path, "the episode records of this v2.x dataset,")?;
    lines.sort_by_key(|e| e.episode_index);
    let chunks_size = info.chunks_size.max(1);
    let mut next = 0;
    Ok(lines
        .into_iter()
        .map(|e| {
            let from = next;
            next += e.length;
            EpisodeMeta {
                episode_index: e.episode_index,
                tasks: e.tasks,
                length: e.length,
                data_chunk_index: e.episode_index / chunks_size,
                data_file_index: e.episode_index,
                dataset_from_index: from,
                dataset_to_index: from + e.length,
                meta_chunk_index: 0,
                meta_file_index: 0,
                stats: BTreeMap::new(),
                extras: BTreeMap::new(),
            }
        })
        .collect())
}
