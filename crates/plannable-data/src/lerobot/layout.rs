//! Where the files of a dataset live, durable file replacement (through [`plannable_core::fsutil`]),
//! and loading the committed state of a dataset folder.
//!
//! `meta/info.json` is the commit point: an episode is complete exactly when `total_episodes`
//! counts it. Records in `meta/episodes` with a larger `episode_index`, and data files no
//! complete episode refers to, are leftovers of an interrupted write.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::error::{io_err, DatasetError, Result};
use super::info::{InfoJson, DEFAULT_CHUNK_SIZE};
use super::legacy::{read_v2_episodes, read_v2_tasks};
use super::meta::{read_episodes_file, read_tasks_file, EpisodeMeta};
use super::stats::{parse_stats_json, FeatureStats};
use plannable_core::fsutil::write_atomic_with;

/// How many episode records one `meta/episodes` file holds before the next file is started
/// (each write rewrites the current file, so this bounds the cost of a write).
pub(crate) const EPISODES_PER_META_FILE: u64 = 100;

/// `meta/info.json`.
pub(crate) fn info_path(dir: &Path) -> PathBuf {
    dir.join("meta").join("info.json")
}

/// `meta/plannable.json`: the collection settings, which LeRobot ignores.
pub(crate) fn plannable_path(dir: &Path) -> PathBuf {
    dir.join("meta").join("plannable.json")
}

/// `meta/stats.json`.
pub(crate) fn stats_path(dir: &Path) -> PathBuf {
    dir.join("meta").join("stats.json")
}

/// `meta/tasks.parquet`.
pub(crate) fn tasks_path(dir: &Path) -> PathBuf {
    dir.join("meta").join("tasks.parquet")
}

/// `<dir>/<prefix>/chunk-CCC/file-FFF.parquet` for the `number`-th file of that kind, with its
/// chunk and file numbers.
pub(crate) fn numbered_file(dir: &Path, prefix: &str, number: u64) -> (u64, u64, PathBuf) {
    let (chunk, file) = (number / DEFAULT_CHUNK_SIZE, number % DEFAULT_CHUNK_SIZE);
    (chunk, file, numbered_path(dir, prefix, chunk, file))
}

/// `<dir>/<prefix>/chunk-CCC/file-FFF.parquet`.
pub(crate) fn numbered_path(dir: &Path, prefix: &str, chunk: u64, file: u64) -> PathBuf {
    dir.join(prefix)
        .join(format!("chunk-{chunk:03}"))
        .join(format!("file-{file:03}.parquet"))
}

/// Creates a folder and its parents.
pub(crate) fn create_dir(path: &Path) -> Result<()> {
    fs::create_dir_all(path).map_err(io_err("create the folder", path))
}

/// Whether `name` is the temporary name of a file being written (see
/// [`plannable_core::fsutil::partial_path`]); such a file is never complete.
pub(crate) fn is_partial(name: &str) -> bool {
    name.starts_with('.') && name.ends_with(".partial")
}

/// Writes `path` durably through [`write_atomic_with`]: `fill` writes the content into a
/// temporary sibling, which is fsynced and renamed over `path`.
pub(crate) fn replace_file(
    path: &Path,
    fill: impl FnOnce(&mut fs::File) -> Result<()>,
) -> Result<()> {
    let mut failure = None;
    let written = write_atomic_with(path, |file| {
        fill(file).map_err(|e| {
            let message = e.to_string();
            failure = Some(e);
            std::io::Error::other(message)
        })
    });
    match (written, failure) {
        (_, Some(e)) => Err(e),
        (Err(e), None) => Err(DatasetError::Write(e)),
        (Ok(()), None) => Ok(()),
    }
}

/// Writes JSON the way LeRobot's `write_json` does (4-space indent, UTF-8), durably.
pub(crate) fn replace_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let mut text = Vec::new();
    let formatter = serde_json::ser::PrettyFormatter::with_indent(b"    ");
    let mut serializer = serde_json::Serializer::with_formatter(&mut text, formatter);
    value
        .serialize(&mut serializer)
        .map_err(|source| DatasetError::Json {
            path: path.to_path_buf(),
            source,
        })?;
    replace_file(path, |file| {
        file.write_all(&text).map_err(io_err("write", path))
    })
}

/// Reads a JSON file.
pub(crate) fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text = fs::read_to_string(path).map_err(io_err("read", path))?;
    serde_json::from_str(&text).map_err(|source| DatasetError::Json {
        path: path.to_path_buf(),
        source,
    })
}

/// The `chunk-CCC/file-FFF.parquet` files under `root`, with their chunk and file numbers,
/// sorted; other entries (such as temporary files) are left out.
pub(crate) fn list_numbered_files(root: &Path) -> Result<Vec<(u64, u64, PathBuf)>> {
    let mut found = Vec::new();
    for (chunk_dir, name) in list(root)? {
        let Some(chunk) = number_in(&name, "chunk-", "") else {
            continue;
        };
        for (path, file_name) in list(&chunk_dir)? {
            if let Some(file) = number_in(&file_name, "file-", ".parquet") {
                found.push((chunk, file, path));
            }
        }
    }
    found.sort();
    Ok(found)
}

/// The entries of a folder (none if it does not exist), with their names.
pub(crate) fn list(dir: &Path) -> Result<Vec<(PathBuf, String)>> {
    let entries = match fs::read_dir(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        other => other.map_err(io_err("list", dir))?,
    };
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry.map_err(io_err("list", dir))?;
        out.push((
            entry.path(),
            entry.file_name().to_string_lossy().into_owned(),
        ));
    }
    out.sort();
    Ok(out)
}

/// The number in `name` between `prefix` and `suffix`, if `name` has that form.
fn number_in(name: &str, prefix: &str, suffix: &str) -> Option<u64> {
    let digits = name.strip_prefix(prefix)?.strip_suffix(suffix)?;
    digits
        .bytes()
        .all(|b| b.is_ascii_digit())
        .then(|| digits.parse().ok())?
}

/// One `meta/episodes` file and how many of its records belong to complete episodes.
pub(crate) struct MetaFile {
    /// The file.
    pub path: PathBuf,
    /// Its chunk number.
    pub chunk: u64,
    /// Its file number within the chunk.
    pub file: u64,
    /// Records in the file.
    pub records: usize,
    /// Records of complete episodes.
    pub complete: usize,
}

/// The committed state of a dataset folder.
pub(crate) struct Committed {
    /// The parsed `meta/info.json`.
    pub info: InfoJson,
    /// The content of `meta/plannable.json`, if the file exists.
    pub plannable: Option<serde_json::Value>,
    /// Task strings by `task_index`.
    pub tasks: Vec<String>,
    /// The complete episodes, by `episode_index`.
    pub episodes: Vec<EpisodeMeta>,
    /// Every `meta/episodes` file.
    pub meta_files: Vec<MetaFile>,
    /// The aggregated statistics of `meta/stats.json`, if present and in LeRobot's form.
    pub stats: Option<std::collections::BTreeMap<String, FeatureStats>>,
}

/// Loads the complete episodes of the dataset in `dir`, checking that the metadata agrees.
pub(crate) fn load_committed(dir: &Path) -> Result<Committed> {
    let info_file = info_path(dir);
    if !info_file.is_file() {
        return Err(DatasetError::MissingInfo { path: info_file });
    }
    let text = fs::read_to_string(&info_file).map_err(io_err("read", &info_file))?;
    let info = InfoJson::parse(&info_file, &text)?;
    let plannable = optional(&plannable_path(dir), read_json)?;
    let stats = optional(&stats_path(dir), read_json)?.and_then(|v| parse_stats_json(&v));
    if info.is_v2() {
        let tasks = read_v2_tasks(&dir.join("meta").join("tasks.jsonl"))?;
        let mut episodes = read_v2_episodes(&dir.join("meta").join("episodes.jsonl"), &info)?;
        episodes.retain(|e| e.episode_index < info.total_episodes);
        episodes.sort_by_key(|e| e.episode_index);
        check_committed(dir, &info, &tasks, &episodes)?;
        return Ok(Committed {
            info,
            plannable,
            tasks,
            episodes,
            meta_files: Vec::new(),
            stats,
        });
    }
    let tasks = optional(&tasks_path(dir), read_tasks_file)?.unwrap_or_default();
    let mut episodes = Vec::new();
    let mut meta_files = Vec::new();
    for (chunk, file, path) in list_numbered_files(&dir.join("meta").join("episodes"))? {
        let records = read_episodes_file(&path, chunk, file)?;
        let count = records.len();
        let before = episodes.len();
        let is_complete = |e: &EpisodeMeta| e.episode_index < info.total_episodes;
        episodes.extend(records.into_iter().filter(is_complete));
        meta_files.push(MetaFile {
            path,
            chunk,
            file,
            records: count,
            complete: episodes.len() - before,
        });
    }
    episodes.sort_by_key(|e| e.episode_index);
    check_committed(dir, &info, &tasks, &episodes)?;
    Ok(Committed {
        info,
        plannable,
        tasks,
        episodes,
        meta_files,
        stats,
    })
}

/// Reads `path` with `read` if it exists.
fn optional<T>(path: &Path, read: impl FnOnce(&Path) -> Result<T>) -> Result<Option<T>> {
    match path.exists() {
        true => read(path).map(Some),
        false => Ok(None),
    }
}

/// Checks that the episode records are exactly episodes `0..total_episodes`, that their frame
/// ranges tile `0..total_frames`, and that their tasks are in the task table.
fn check_committed(
    dir: &Path,
    info: &InfoJson,
    tasks: &[String],
    episodes: &[EpisodeMeta],
) -> Result<()> {
    let inconsistent = |reason: String| DatasetError::Inconsistent {
        path: dir.join("meta").join("episodes"),
        reason,
    };
    let mismatch = (0..info.total_episodes)
        .find(|&i| episodes.get(i as usize).map(|e| e.episode_index) != Some(i));
    if let Some(i) =
        mismatch.or((episodes.len() as u64 > info.total_episodes).then_some(info.total_episodes))
    {
        return Err(inconsistent(format!(
            "meta/info.json counts {} episodes, but the record of episode {i} is missing or duplicated",
            info.total_episodes
        )));
    }
    let mut next = 0;
    for e in episodes {
        if e.dataset_from_index != next || e.dataset_to_index != next + e.length {
            return Err(inconsistent(format!(
                "episode {} does not start at frame {next}",
                e.episode_index
            )));
        }
        if let Some(task) = e.tasks.iter().find(|t| !tasks.contains(t)) {
            return Err(inconsistent(format!(
                "episode {} has task {task:?}, which meta/tasks.parquet lacks",
                e.episode_index
            )));
        }
        next += e.length;
    }
    if next != info.total_frames {
        return Err(inconsistent(format!(
            "meta/info.json counts {} frames but the episodes hold {next}",
            info.total_frames
        )));
    }
    Ok(())
}
