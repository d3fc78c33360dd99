//! Latent caches: the encoded states of a dataset, one safetensors file per
//! episode, with the train/validation split and the per-dimension feature
//! statistics of the training split.
//!
//! ```text
//! CACHE/manifest.json                 encoder, weights hash, tokens, dataset hash, preprocessing
//! CACHE/episodes/EPISODE.safetensors  latents [S, tokens, dim], actions [S-1, block], state [S, state_dim]
//! CACHE/index.json                    per episode: task, mode, episode, split, states (the commit record)
//! CACHE/stats.safetensors             mean [tokens*dim], std [tokens*dim] over training states
//! ```
//!
//! A state is one control step of `env_steps_per_state` recorded steps (two
//! env steps for Meta-World, one dataset step for datasets plannable did not
//! collect): state `t` encodes the 16-frame observation history ending at
//! frame `t * env_steps_per_state` (the first frame repeated before the
//! episode starts), and action block `t` is the recorded actions of those
//! steps, `block_dim = env_steps_per_state * action_dim` values. A final
//! partial block (and the frame after it) is left out.

use plannable_core::fsutil::write_atomic;
use plannable_core::protocol::{ACTION_DIM, STATE_DIM};
use plannable_core::Classify;
use safetensors::tensor::{Dtype as StDtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The cache's manifest: the encoder, tokens, preprocessing, dataset.
pub const MANIFEST_FILE: &str = "manifest.json";
/// The cache's episode index: one entry per encoded episode.
pub const INDEX_FILE: &str = "index.json";
/// The training split's per-dimension mean and std (`mean`, `std`).
pub const STATS_FILE: &str = "stats.safetensors";
/// A feature's std is floored at this fraction of the mean std over all
/// dimensions before standardising.
pub const STD_FLOOR_FRACTION: f64 = 0.1;
/// Every fifth episode of each task's sorted list is validation.
pub const VALIDATION_EVERY: usize = 5;

/// What went wrong with a latent cache.
#[derive(Debug, thiserror::Error)]
pub enum LatentError {
    /// A file could not be read or written.
    #[error("cannot {action} {path}: {reason}")]
    Io {
        /// What was attempted.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A file is not what a latent cache holds.
    #[error("{path} is not a valid latent-cache file: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The folder holds a cache of other settings.
    #[error("{dir} holds a latent cache made with other settings ({what}); encode into a new folder or rerun with the same settings")]
    OtherSettings {
        /// The cache folder.
        dir: PathBuf,
        /// What differs.
        what: String,
    },
}

impl Classify for LatentError {
    fn is_input_error(&self) -> bool {
        !matches!(self, LatentError::Io { .. })
    }
}

type Result<T> = std::result::Result<T, LatentError>;

/// Storage precision of the latents.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LatentDtype {
    /// 32-bit floats.
    F32,
    /// 16-bit floats (half the disk).
    F16,
}

/// What a cache was made from and how; identical settings are required to
/// resume a cache.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CacheManifest {
    /// The encoder's name (e.g. `pixels`, `dinov2-vitl14`).
    pub encoder: String,
    /// Whether it is a pretrained encoder (`pixels` is not).
    pub pretrained: bool,
    /// SHA-256 of the weights file, if the encoder has weights.
    pub weights_sha256: Option<String>,
    /// The token reduction, `pooled` or `TxHxW`.
    pub tokens: String,
    /// Tokens per state.
    pub tokens_per_state: usize,
    /// Width of a token.
    pub dim: usize,
    /// Storage precision.
    pub dtype: LatentDtype,
    /// The dataset folder.
    pub dataset: PathBuf,
    /// SHA-256 of the dataset's `meta/info.json` and episode records.
    pub dataset_sha256: String,
    /// The encoder's preprocessing, in words.
    pub preprocessing: String,
    /// Env steps per control step.
    pub env_steps_per_state: usize,
    /// Width of one recorded action (4 for Meta-World, 7 for BridgeData V2).
    #[serde(default = "meta_world_action_dim")]
    pub action_dim: usize,
    /// Width of the recorded low-dimensional state (7 for Meta-World's hand,
    /// gripper and object; the dataset's `observation.state` otherwise).
    #[serde(default = "meta_world_state_dim")]
    pub state_dim: usize,
    /// Whether the dataset records task success per episode. Without it
    /// (real-robot demonstrations) every demonstration counts as expert.
    #[serde(default = "recorded")]
    pub success_labels: bool,
    /// Frames in an observation history.
    pub history_frames: usize,
    /// The version of plannable that wrote the cache.
    pub plannable_version: String,
}

fn meta_world_action_dim() -> usize {
    ACTION_DIM
}

fn meta_world_state_dim() -> usize {
    STATE_DIM
}

fn recorded() -> bool {
    true
}

impl CacheManifest {
    /// Values in one action block: `env_steps_per_state * action_dim`.
    pub fn block_dim(&self) -> usize {
        self.env_steps_per_state * self.action_dim
    }
}

/// Whether an episode trains the predictor or validates it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// The training split.
    Train,
    /// The validation split.
    Validation,
}

/// The split of PROTOCOL.md section 1: within each task, episodes sorted by
/// `sort_key` (plannable uses (mode, episode number)); every fifth one
/// (positions 4, 9, ...) is validation. Returns one split per input, in
/// input order.
pub fn split_episodes<K: Ord + Clone>(episodes: &[(String, K)]) -> Vec<Split> {
    let mut by_task: BTreeMap<&str, Vec<(K, usize)>> = BTreeMap::new();
    for (i, (task, key)) in episodes.iter().enumerate() {
        by_task.entry(task).or_default().push((key.clone(), i));
    }
    let mut split = vec![Split::Train; episodes.len()];
    for list in by_task.values_mut() {
        list.sort();
        for (pos, (_, i)) in list.iter().enumerate() {
            if pos % VALIDATION_EVERY == VALIDATION_EVERY - 1 {
                split[*i] = Split::Validation;
            }
        }
    }
    split
}

/// One episode's entry in the index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeEntry {
    /// The dataset's episode index.
    pub episode_index: u64,
    /// The task.
    pub task: String,
    /// Expert or random.
    pub mode: String,
    /// The episode number within (task, mode).
    pub episode: u64,
    /// Train or validation.
    pub split: Split,
    /// States (control steps + 1).
    pub states: usize,
    /// Whether the episode reached task success (`None` in caches written
    /// before this was recorded, or for datasets that do not say).
    #[serde(default)]
    pub success: Option<bool>,
}

/// One encoded episode.
#[derive(Clone, Debug, PartialEq)]
pub struct LatentEpisode {
    /// Its index entry.
    pub entry: EpisodeEntry,
    /// `[states, tokens, dim]`, row-major.
    pub latents: Vec<f32>,
    /// `[states - 1, block_dim]` action blocks.
    pub actions: Vec<f32>,
    /// `[states, state_dim]`: for Meta-World the hand position, gripper
    /// opening and object position.
    pub state: Vec<f32>,
}

fn episode_path(dir: &Path, episode_index: u64) -> PathBuf {
    dir.join("episodes")
        .join(format!("{episode_index:06}.safetensors"))
}

fn io(action: &'static str, path: &Path, e: impl ToString) -> LatentError {
    LatentError::Io {
        action,
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

fn invalid(path: &Path, reason: impl Into<String>) -> LatentError {
    LatentError::Invalid {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn bytes_of(values: &[f32], dtype: LatentDtype) -> (StDtype, Vec<u8>) {
    match dtype {
        LatentDtype::F32 => (
            StDtype::F32,
            values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ),
        LatentDtype::F16 => (
            StDtype::F16,
            values
                .iter()
                .flat_map(|v| half::f16::from_f32(*v).to_le_bytes())
                .collect(),
        ),
    }
}

fn values_of(view: &TensorView, path: &Path, name: &str) -> Result<Vec<f32>> {
    let data = view.data();
    match view.dtype() {
        StDtype::F32 => Ok(data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect()),
        StDtype::F16 => Ok(data
            .chunks_exact(2)
            .map(|c| half::f16::from_le_bytes(c.try_into().expect("2 bytes")).to_f32())
            .collect()),
        other => Err(invalid(
            path,
            format!("tensor `{name}` is {other:?}, expected F32 or F16"),
        )),
    }
}

/// Writes named f32 arrays as one safetensors file, atomically.
fn write_tensors(path: &Path, tensors: &[(&str, Vec<usize>, &[f32], LatentDtype)]) -> Result<()> {
    let encoded: Vec<(String, StDtype, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(name, shape, values, dtype)| {
            let (dt, bytes) = bytes_of(values, *dtype);
            (name.to_string(), dt, shape.clone(), bytes)
        })
        .collect();
    let views: Vec<(String, TensorView)> = encoded
        .iter()
        .map(|(n, dt, shape, bytes)| {
            (
                n.clone(),
                TensorView::new(*dt, shape.clone(), bytes).expect("shape matches bytes"),
            )
        })
        .collect();
    let bytes = safetensors::serialize(views, &None).map_err(|e| io("serialise", path, e))?;
    write_atomic(path, &bytes).map_err(|e| io("write", path, e))
}

/// Reads named arrays (as f32) with their shapes.
fn read_tensors(path: &Path, names: &[&str]) -> Result<Vec<(Vec<usize>, Vec<f32>)>> {
    let bytes = std::fs::read(path).map_err(|e| io("read", path, e))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| invalid(path, format!("{e:?} (truncated or not safetensors?)")))?;
    names
        .iter()
        .map(|name| {
            let view = st
                .tensor(name)
                .map_err(|_| invalid(path, format!("it has no tensor `{name}`")))?;
            Ok((view.shape().to_vec(), values_of(&view, path, name)?))
        })
        .collect()
}

/// Appends episodes to a cache; [`LatentCacheWriter::finish`] writes the statistics.
pub struct LatentCacheWriter {
    dir: PathBuf,
    manifest: CacheManifest,
    index: BTreeMap<u64, EpisodeEntry>,
}

impl LatentCacheWriter {
    /// Creates the cache in `dir`, or resumes it if it holds a cache of the
    /// same manifest (refusing another).
    pub fn open(dir: &Path, manifest: CacheManifest) -> Result<LatentCacheWriter> {
        let manifest_path = dir.join(MANIFEST_FILE);
        let mut index = BTreeMap::new();
        if manifest_path.exists() {
            let text = std::fs::read_to_string(&manifest_path)
                .map_err(|e| io("read", &manifest_path, e))?;
            let found: CacheManifest =
                serde_json::from_str(&text).map_err(|e| invalid(&manifest_path, e.to_string()))?;
            if found != manifest {
                return Err(LatentError::OtherSettings {
                    dir: dir.to_path_buf(),
                    what: differences(&found, &manifest),
                });
            }
            index = read_index(dir)?
                .into_iter()
                .map(|e| (e.episode_index, e))
                .collect();
        } else {
            write_atomic(
                &manifest_path,
                &serde_json::to_vec_pretty(&manifest).expect("manifest serialises"),
            )
            .map_err(|e| io("write", &manifest_path, e))?;
        }
        Ok(LatentCacheWriter {
            dir: dir.to_path_buf(),
            manifest,
            index,
        })
    }

    /// Whether the episode is already in the cache.
    pub fn contains(&self, episode_index: u64) -> bool {
        self.index.contains_key(&episode_index)
    }

    /// Writes one episode and records it in the index (both atomically).
    pub fn write(&mut self, ep: &LatentEpisode) -> Result<()> {
        let m = &self.manifest;
        let s = ep.entry.states;
        let path = episode_path(&self.dir, ep.entry.episode_index);
        write_tensors(
            &path,
            &[
                (
                    "latents",
                    vec![s, m.tokens_per_state, m.dim],
                    &ep.latents,
                    m.dtype,
                ),
                (
                    "actions",
                    vec![s.saturating_sub(1), m.block_dim()],
                    &ep.actions,
                    LatentDtype::F32,
                ),
                ("state", vec![s, m.state_dim], &ep.state, LatentDtype::F32),
            ],
        )?;
        self.index.insert(ep.entry.episode_index, ep.entry.clone());
        let entries: Vec<&EpisodeEntry> = self.index.values().collect();
        let index_path = self.dir.join(INDEX_FILE);
        write_atomic(
            &index_path,
            &serde_json::to_vec_pretty(&entries).expect("index serialises"),
        )
        .map_err(|e| io("write", &index_path, e))
    }

    /// Computes the per-dimension mean and std over every state of the
    /// training split (reading the episodes back; std floored at
    /// [`STD_FLOOR_FRACTION`] of the mean std) and writes them.
    pub fn finish(self) -> Result<LatentCache> {
        let cache = LatentCache::open_without_stats(&self.dir)?;
        let width = self.manifest.tokens_per_state * self.manifest.dim;
        let mut sum = vec![0.0f64; width];
        let mut sum_sq = vec![0.0f64; width];
        let mut n = 0usize;
        for entry in cache.index.iter().filter(|e| e.split == Split::Train) {
            let ep = cache.read_episode(entry)?;
            for state in ep.latents.chunks_exact(width) {
                for ((s, q), v) in sum.iter_mut().zip(sum_sq.iter_mut()).zip(state) {
                    *s += f64::from(*v);
                    *q += f64::from(*v) * f64::from(*v);
                }
                n += 1;
            }
        }
        if n == 0 {
            return Err(invalid(
                &self.dir.join(INDEX_FILE),
                "the training split holds no state; collect more episodes (every fifth episode of a task is validation)",
            ));
        }
        let mean: Vec<f32> = sum.iter().map(|s| (s / n as f64) as f32).collect();
        let raw: Vec<f64> = sum_sq
            .iter()
            .zip(&sum)
            .map(|(q, s)| {
                let m = s / n as f64;
                (q / n as f64 - m * m).max(0.0).sqrt()
            })
            .collect();
        // Dimensions (almost) constant over the training states, e.g. static
        // background pixels, would turn tiny validation differences into huge
        // standardised values: floor every std at a tenth of the mean std.
        let floor = (STD_FLOOR_FRACTION * raw.iter().sum::<f64>() / width as f64).max(1e-6);
        let std: Vec<f32> = raw.iter().map(|s| s.max(floor) as f32).collect();
        write_tensors(
            &self.dir.join(STATS_FILE),
            &[
                ("mean", vec![width], &mean, LatentDtype::F32),
                ("std", vec![width], &std, LatentDtype::F32),
            ],
        )?;
        LatentCache::open(&self.dir)
    }
}

fn differences(found: &CacheManifest, wanted: &CacheManifest) -> String {
    let (a, b) = (
        serde_json::to_value(found).expect("serialises"),
        serde_json::to_value(wanted).expect("serialises"),
    );
    let (a, b) = (
        a.as_object().expect("object"),
        b.as_object().expect("object"),
    );
    b.iter()
        .filter(|(k, v)| a.get(*k) != Some(v))
        .map(|(k, v)| {
            format!(
                "{k}: the folder has {}, this run asks for {v}",
                a.get(k).cloned().unwrap_or_default()
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

fn read_index(dir: &Path) -> Result<Vec<EpisodeEntry>> {
    let path = dir.join(INDEX_FILE);
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(&path).map_err(|e| io("read", &path, e))?;
    serde_json::from_str(&text).map_err(|e| invalid(&path, e.to_string()))
}

/// A finished latent cache.
#[derive(Debug)]
pub struct LatentCache {
    /// The cache folder.
    pub dir: PathBuf,
    /// How it was made.
    pub manifest: CacheManifest,
    /// Its episodes.
    pub index: Vec<EpisodeEntry>,
    /// Per-dimension mean of the training states (`tokens * dim`).
    pub mean: Vec<f32>,
    /// Per-dimension std of the training states.
    pub std: Vec<f32>,
}

impl LatentCache {
    /// Opens a finished cache (with its statistics).
    pub fn open(dir: &Path) -> Result<LatentCache> {
        let mut cache = Self::open_without_stats(dir)?;
        let stats = dir.join(STATS_FILE);
        if !stats.exists() {
            return Err(invalid(
                &stats,
                "missing: the encoding did not finish; rerun `plannable encode` to resume it",
            ));
        }
        let mut t = read_tensors(&stats, &["mean", "std"])?;
        let width = cache
            .manifest
            .tokens_per_state
            .checked_mul(cache.manifest.dim)
            .ok_or_else(|| {
                invalid(
                    &dir.join(MANIFEST_FILE),
                    "tokens_per_state x dim is larger than any cache can be",
                )
            })?;
        for (name, (shape, values)) in ["mean", "std"].iter().zip(&t) {
            if shape != &[width] || values.len() != width {
                return Err(invalid(
                    &stats,
                    format!(
                        "tensor `{name}` has shape {shape:?}, but the manifest's {} tokens x {} make [{width}]",
                        cache.manifest.tokens_per_state, cache.manifest.dim
                    ),
                ));
            }
        }
        cache.std = t.pop().expect("two").1;
        cache.mean = t.pop().expect("two").1;
        Ok(cache)
    }

    fn open_without_stats(dir: &Path) -> Result<LatentCache> {
        let path = dir.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&path).map_err(|_| {
            invalid(
                &path,
                "missing; expected a latent cache folder written by `plannable encode`",
            )
        })?;
        let manifest = serde_json::from_str(&text).map_err(|e| invalid(&path, e.to_string()))?;
        Ok(LatentCache {
            dir: dir.to_path_buf(),
            manifest,
            index: read_index(dir)?,
            mean: Vec::new(),
            std: Vec::new(),
        })
    }

    /// Reads one episode, checking its shapes against the manifest and index.
    pub fn read_episode(&self, entry: &EpisodeEntry) -> Result<LatentEpisode> {
        let path = episode_path(&self.dir, entry.episode_index);
        let mut t = read_tensors(&path, &["latents", "actions", "state"])?;
        let (state_shape, state) = t.pop().expect("three");
        let (action_shape, actions) = t.pop().expect("three");
        let (latent_shape, latents) = t.pop().expect("three");
        let s = entry.states;
        let m = &self.manifest;
        let expect = [
            ("latents", latent_shape, vec![s, m.tokens_per_state, m.dim]),
            (
                "actions",
                action_shape,
                vec![s.saturating_sub(1), m.block_dim()],
            ),
            ("state", state_shape, vec![s, m.state_dim]),
        ];
        for (name, found, want) in expect {
            if found != want {
                return Err(invalid(
                    &path,
                    format!("tensor `{name}` has shape {found:?}, expected {want:?}"),
                ));
            }
        }
        Ok(LatentEpisode {
            entry: entry.clone(),
            latents,
            actions,
            state,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest(dtype: LatentDtype) -> CacheManifest {
        CacheManifest {
            encoder: "pixels".into(),
            pretrained: false,
            weights_sha256: None,
            tokens: "pooled".into(),
            tokens_per_state: 1,
            dim: 2,
            dtype,
            dataset: "/data".into(),
            dataset_sha256: "abc".into(),
            preprocessing: "none".into(),
            env_steps_per_state: 2,
            action_dim: 4,
            state_dim: 7,
            success_labels: true,
            history_frames: 16,
            plannable_version: "0".into(),
        }
    }

    fn episode(i: u64, split: Split, values: &[f32]) -> LatentEpisode {
        let states = values.len() / 2;
        LatentEpisode {
            entry: EpisodeEntry {
                episode_index: i,
                task: "reach".into(),
                mode: "expert".into(),
                episode: i,
                split,
                states,
                success: Some(true),
            },
            latents: values.to_vec(),
            actions: vec![0.5; (states - 1) * 8],
            state: vec![0.25; states * STATE_DIM],
        }
    }

    #[test]
    fn every_fifth_episode_of_each_task_is_validation() {
        let eps: Vec<(String, (String, u64))> = (0..7)
            .map(|e| ("reach".to_string(), ("expert".to_string(), 6 - e)))
            .chain((0..5).map(|e| ("push".to_string(), ("expert".to_string(), e))))
            .collect();
        let split = split_episodes(&eps);
        let val: Vec<usize> = split
            .iter()
            .enumerate()
            .filter(|(_, s)| **s == Split::Validation)
            .map(|(i, _)| i)
            .collect();
        // reach episode 4 is at input position 2 (inputs run 6..0); push episode 4 at 11.
        assert_eq!(val, vec![2, 11]);
    }

    #[test]
    fn round_trips_computes_train_stats_and_resumes() {
        let dir = tempfile::tempdir().unwrap();
        for dtype in [LatentDtype::F32, LatentDtype::F16] {
            let d = dir.path().join(format!("{dtype:?}"));
            let mut w = LatentCacheWriter::open(&d, manifest(dtype)).unwrap();
            w.write(&episode(0, Split::Train, &[1.0, 2.0, 3.0, 4.0]))
                .unwrap();
            w.write(&episode(
                1,
                Split::Validation,
                &[100.0, 100.0, 100.0, 100.0],
            ))
            .unwrap();
            drop(w);
            let w = LatentCacheWriter::open(&d, manifest(dtype)).unwrap();
            assert!(w.contains(0) && w.contains(1) && !w.contains(2));
            let cache = w.finish().unwrap();
            assert_eq!(
                cache.mean,
                vec![2.0, 3.0],
                "validation states are not in the stats"
            );
            assert_eq!(cache.std, vec![1.0, 1.0]);
            // A constant dimension's std is floored at a tenth of the mean std.
            let d2 = dir.path().join(format!("{dtype:?}-floor"));
            let mut w = LatentCacheWriter::open(&d2, manifest(dtype)).unwrap();
            w.write(&episode(0, Split::Train, &[5.0, 2.0, 5.0, 4.0]))
                .unwrap();
            assert_eq!(w.finish().unwrap().std, vec![0.05, 1.0]);
            let back = cache.read_episode(&cache.index[0]).unwrap();
            assert_eq!(back, episode(0, Split::Train, &[1.0, 2.0, 3.0, 4.0]));
        }
    }

    #[test]
    fn another_manifest_and_a_truncated_file_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = LatentCacheWriter::open(dir.path(), manifest(LatentDtype::F32)).unwrap();
        w.write(&episode(0, Split::Train, &[1.0, 2.0, 3.0, 4.0]))
            .unwrap();
        let err = LatentCacheWriter::open(dir.path(), manifest(LatentDtype::F16))
            .err()
            .unwrap();
        assert!(err.to_string().contains("dtype"), "{err}");
        let path = episode_path(dir.path(), 0);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let cache = LatentCache::open_without_stats(dir.path()).unwrap();
        let err = cache.read_episode(&cache.index[0]).err().unwrap();
        assert!(err.to_string().contains("000000.safetensors"), "{err}");
        assert!(LatentCache::open(dir.path())
            .err()
            .unwrap()
            .to_string()
            .contains("did not finish"));
    }

    #[test]
    fn statistics_of_another_width_than_the_manifest_are_refused() {
        // Found while writing the parser property tests: `open` took any
        // `mean`/`std`, and `Standardiser::of_cache` then panicked reshaping
        // them to tokens x dim.
        let dir = tempfile::tempdir().unwrap();
        let mut w = LatentCacheWriter::open(dir.path(), manifest(LatentDtype::F32)).unwrap();
        w.write(&episode(0, Split::Train, &[1.0, 2.0, 3.0, 4.0]))
            .unwrap();
        w.finish().unwrap();
        let stats = dir.path().join(STATS_FILE);
        write_tensors(
            &stats,
            &[
                ("mean", vec![3], &[0.0; 3], LatentDtype::F32),
                ("std", vec![3], &[1.0; 3], LatentDtype::F32),
            ],
        )
        .unwrap();
        let err = LatentCache::open(dir.path()).unwrap_err().to_string();
        assert!(err.contains("stats.safetensors"), "{err}");
        assert!(err.contains("tensor `mean` has shape [3]"), "{err}");
        assert!(err.contains("make [2]"), "{err}");
    }
}
