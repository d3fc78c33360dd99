//! `plannable encode`: a collected dataset into a latent cache, one episode
//! at a time (memory bounded), batched over states, resumable.

use crate::pooling::{TokenSpec, TokenSpecError};
use crate::state::PrivilegedState;
use crate::{EncodeError, Encoder, FRAME_SIZE, HISTORY_FRAMES};
use plannable_core::protocol::{ACTION_DIM, ENV_STEPS_PER_BLOCK, STATE_DIM};
use plannable_core::Classify;
use plannable_data::columns::{ACTION_KEY, STATE_KEY};
use plannable_data::latents::{
    split_episodes, CacheManifest, EpisodeEntry, LatentCache, LatentCacheWriter, LatentDtype,
    LatentEpisode, LatentError,
};
use plannable_data::lerobot::{DatasetError, EpisodeMeta, ExtraValue, LeRobotDataset, RgbImage};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::{Device, Kind, Tensor};

/// What can stop an encoding.
#[derive(Debug, thiserror::Error)]
pub enum EncodeStageError {
    /// The dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The cache could not be written.
    #[error(transparent)]
    Latent(#[from] LatentError),
    /// The encoder failed.
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// The token reduction does not fit the encoder.
    #[error(transparent)]
    Tokens(#[from] TokenSpecError),
    /// Another process is encoding into the same folder.
    #[error(transparent)]
    Lock(#[from] plannable_core::lock::LockError),
    /// The dataset is not one the encoder can read.
    #[error("{dir}: {reason}")]
    Unusable {
        /// The dataset folder.
        dir: PathBuf,
        /// Why.
        reason: String,
    },
}

impl Classify for EncodeStageError {
    fn is_input_error(&self) -> bool {
        match self {
            EncodeStageError::Dataset(e) => e.is_input_error(),
            EncodeStageError::Latent(e) => e.is_input_error(),
            EncodeStageError::Lock(e) => e.is_input_error(),
            EncodeStageError::Encode(_) => false,
            EncodeStageError::Tokens(_) | EncodeStageError::Unusable { .. } => true,
        }
    }
}

/// Settings of an encoding.
#[derive(Clone, Debug)]
pub struct EncodeConfig {
    /// The token reduction.
    pub tokens: TokenSpec,
    /// Storage precision.
    pub dtype: LatentDtype,
    /// Histories per encoder call.
    pub batch: usize,
    /// Where the encoder runs.
    pub device: Device,
    /// SHA-256 of the encoder's weights, if any.
    pub weights_sha256: Option<String>,
    /// The encoder's preprocessing, in words, for the manifest.
    pub preprocessing: String,
    /// The camera (image or video feature) encoders read; `None`: the
    /// dataset's first.
    pub camera: Option<String>,
    /// The episodes to encode; `None`: all.
    pub episodes: Option<Vec<u64>>,
}

/// Counts of one run.
#[derive(Clone, Debug, Default)]
pub struct EncodeReport {
    /// Episodes in the dataset.
    pub episodes: usize,
    /// Already in the cache.
    pub skipped: usize,
    /// Frames read by this run (decoded, for an encoder).
    pub frames: usize,
    /// States encoded by this run.
    pub states: usize,
    /// Wall time, seconds.
    pub seconds: f64,
}

pub use plannable_core::fsutil::sha256_file;

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The dataset's identity: its info.json and every episode record file.
fn dataset_hash(dir: &Path) -> Result<String, EncodeStageError> {
    let mut h = Sha256::new();
    let mut files = vec![dir.join("meta/info.json")];
    let mut records: Vec<PathBuf> = walk(&dir.join("meta/episodes"));
    records.sort();
    files.extend(records);
    for f in files {
        let bytes = std::fs::read(&f).map_err(|e| EncodeStageError::Unusable {
            dir: dir.to_path_buf(),
            reason: format!("cannot read {}: {e}", f.display()),
        })?;
        h.update(&bytes);
    }
    Ok(hex(&h.finalize()))
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .flatten()
        .flat_map(|e| {
            let p = e.path();
            if p.is_dir() {
                walk(&p)
            } else {
                vec![p]
            }
        })
        .collect()
}

/// What makes a state's latent.
#[derive(Clone, Copy)]
pub enum LatentSource<'a> {
    /// A frozen encoder of the state's 16-frame history.
    Encoder(&'a dyn Encoder),
    /// The simulator's own state, read from the dataset's state columns
    /// (the perfect-perception control; no frames are decoded).
    State(PrivilegedState),
}

impl LatentSource<'_> {
    /// The name written in the cache manifest.
    pub fn name(&self) -> &str {
        match self {
            LatentSource::Encoder(e) => e.name(),
            LatentSource::State(s) => s.manifest_name(),
        }
    }

    /// The token grid `(T, H, W)` and width of one state's latent.
    pub fn output_shape(&self) -> ([usize; 3], usize) {
        match self {
            LatentSource::Encoder(e) => e.output_shape(),
            LatentSource::State(s) => ([1, 1, 1], s.dim()),
        }
    }

    /// Whether the latents come from pretrained weights (neither a
    /// weight-free encoder nor privileged state).
    pub fn pretrained(&self) -> bool {
        match self {
            LatentSource::Encoder(e) => !crate::zoo::is_weight_free(e.name()),
            LatentSource::State(_) => false,
        }
    }
}

/// How a dataset's recorded steps become states and action blocks: two env
/// steps per state for the datasets plannable collects (Meta-World, 4-d
/// actions, the 7-d state), one dataset step per state for any other
/// LeRobot dataset, its action and state widths read from `info.json`.
#[derive(Clone, Debug)]
struct StepLayout {
    /// Collected by plannable (it has `meta/plannable.json` or plannable's
    /// episode extras).
    ours: bool,
    /// Recorded steps per state (and per action block).
    steps_per_state: usize,
    /// Width of the `action` feature.
    action_dim: usize,
    /// Width of the `observation.state` feature (0 without one).
    state_dim: usize,
}

impl StepLayout {
    fn of(ds: &LeRobotDataset) -> Result<StepLayout, String> {
        let width = |key: &str| {
            ds.info()
                .features
                .iter()
                .find(|f| f.name == key)
                .map(|f| f.width())
        };
        let ours = !ds.info().plannable.is_null()
            || ds
                .episodes()
                .iter()
                .any(|m| m.extras.contains_key("plannable/mode"));
        if ours {
            return Ok(StepLayout {
                ours,
                steps_per_state: ENV_STEPS_PER_BLOCK,
                action_dim: ACTION_DIM,
                state_dim: STATE_DIM,
            });
        }
        let action_dim = width(ACTION_KEY).ok_or_else(|| {
            format!(
                "the dataset has no `{ACTION_KEY}` feature, so there are no actions to learn from"
            )
        })?;
        Ok(StepLayout {
            ours,
            steps_per_state: 1,
            action_dim,
            state_dim: width(STATE_KEY).unwrap_or(0),
        })
    }

    fn block_dim(&self) -> usize {
        self.steps_per_state * self.action_dim
    }
}

/// Which camera an encoder reads: `--camera`, else the dataset's first
/// image or video feature.
fn pick_camera(ds: &LeRobotDataset, camera: Option<&str>) -> Result<String, String> {
    let cameras: Vec<&str> = ds.cameras().iter().map(|f| f.name.as_str()).collect();
    match camera {
        Some(key) if cameras.contains(&key) => Ok(key.to_string()),
        Some(key) => Err(format!(
            "--camera {key} is not a camera of the dataset; it has {}",
            if cameras.is_empty() {
                "none".to_string()
            } else {
                cameras.join(", ")
            }
        )),
        None => cameras.first().map(|c| c.to_string()).ok_or_else(|| {
            "the dataset has no image or video feature, so there are no frames to encode".into()
        }),
    }
}

/// Encodes the episodes of `dataset_dir` (all, or `cfg.episodes`) into the
/// cache `out_dir`; `on_episode(done, total, frames_per_second)` reports
/// progress.
pub fn encode_dataset(
    source: LatentSource<'_>,
    dataset_dir: &Path,
    out_dir: &Path,
    cfg: &EncodeConfig,
    mut on_episode: impl FnMut(usize, usize, f64),
) -> Result<(LatentCache, EncodeReport), EncodeStageError> {
    let start = Instant::now();
    let _writer = plannable_core::lock::OutputLock::acquire(out_dir)?;
    let ds = LeRobotDataset::open(dataset_dir)?;
    let unusable = |reason: String| EncodeStageError::Unusable {
        dir: dataset_dir.to_path_buf(),
        reason,
    };
    let layout = StepLayout::of(&ds).map_err(unusable)?;
    let camera = match source {
        LatentSource::Encoder(_) => {
            Some(pick_camera(&ds, cfg.camera.as_deref()).map_err(unusable)?)
        }
        LatentSource::State(s) => {
            if !layout.ours {
                return Err(unusable(format!(
                    "`{}` latents are Meta-World's privileged simulator state, which only datasets collected by plannable record",
                    s.manifest_name()
                )));
            }
            if !ds.info().features.iter().any(|f| f.name == s.column()) {
                return Err(unusable(format!(
                    "the dataset has no `{}` feature",
                    s.column()
                )));
            }
            None
        }
    };
    let selected: Vec<&EpisodeMeta> = match &cfg.episodes {
        None => ds.episodes().iter().collect(),
        Some(wanted) => {
            if let Some(missing) = wanted.iter().find(|&&e| e as usize >= ds.episodes().len()) {
                return Err(unusable(format!(
                    "--episodes names episode {missing}, but the dataset has episodes 0 to {}",
                    ds.episodes().len().saturating_sub(1)
                )));
            }
            ds.episodes()
                .iter()
                .filter(|m| wanted.contains(&m.episode_index))
                .collect()
        }
    };
    if selected.is_empty() {
        return Err(unusable("the dataset holds no episodes".into()));
    }
    let (grid, dim) = source.output_shape();
    cfg.tokens.check(grid)?;
    // A collected dataset's frames are the planner's own (one camera, 256
    // px): its text stays the encoder's, which the live planner checks.
    let preprocessing = match &camera {
        Some(key) if !layout.ours => format!(
            "camera {key}; frames other than {FRAME_SIZE}x{FRAME_SIZE} resized to it (antialiased bilinear); {}",
            cfg.preprocessing
        ),
        _ => cfg.preprocessing.clone(),
    };
    let manifest = CacheManifest {
        encoder: source.name().to_string(),
        pretrained: source.pretrained(),
        weights_sha256: cfg.weights_sha256.clone(),
        tokens: cfg.tokens.to_string(),
        tokens_per_state: cfg.tokens.tokens(),
        dim,
        dtype: cfg.dtype,
        dataset: dataset_dir
            .canonicalize()
            .unwrap_or_else(|_| dataset_dir.to_path_buf()),
        dataset_sha256: dataset_hash(dataset_dir)?,
        preprocessing,
        env_steps_per_state: layout.steps_per_state,
        action_dim: layout.action_dim,
        state_dim: layout.state_dim,
        success_labels: layout.ours,
        history_frames: HISTORY_FRAMES,
        plannable_version: env!("CARGO_PKG_VERSION").to_string(),
    };
    let mut writer = LatentCacheWriter::open(out_dir, manifest)?;
    let keys: Vec<(String, (String, u64))> = selected.iter().map(|m| episode_key(m)).collect();
    // Meta-World splits within each task; a dataset of free-form
    // instructions (most of them one episode's) splits over all episodes.
    let splits = if layout.ours {
        split_episodes(&keys)
    } else {
        let one_group: Vec<(String, (String, u64))> = keys
            .iter()
            .map(|(_, key)| (String::new(), key.clone()))
            .collect();
        split_episodes(&one_group)
    };
    let mut report = EncodeReport {
        episodes: selected.len(),
        ..EncodeReport::default()
    };
    for (i, meta) in selected.iter().enumerate() {
        if writer.contains(meta.episode_index) {
            report.skipped += 1;
            continue;
        }
        let data = ds.read_episode(meta.episode_index)?;
        let length = data.meta.length as usize;
        if length == 0 {
            return Err(unusable(format!(
                "episode {} has no frames",
                meta.episode_index
            )));
        }
        let steps = layout.steps_per_state;
        let states = (length - 1) / steps + 1;
        let latents = match (source, &camera) {
            (LatentSource::Encoder(encoder), Some(camera)) => {
                let frames = frames_tensor(ds.read_frames(meta.episode_index, camera)?);
                encode_states(encoder, &frames, states, steps, cfg)?
            }
            (LatentSource::State(s), _) => {
                let values = column_f32(&data, s.column(), s.dim());
                (0..states)
                    .flat_map(|t| {
                        let frame = t * steps;
                        values[frame * s.dim()..(frame + 1) * s.dim()].to_vec()
                    })
                    .collect()
            }
            (LatentSource::Encoder(_), None) => unreachable!("an encoder has a camera"),
        };
        let actions = column_f32(&data, ACTION_KEY, layout.action_dim);
        let block = layout.block_dim();
        let blocks = actions[..(states - 1) * block].to_vec();
        let recorded = column_f32(&data, STATE_KEY, layout.state_dim);
        let sd = layout.state_dim;
        let state: Vec<f32> = (0..states)
            .flat_map(|t| recorded[t * steps * sd..(t * steps + 1) * sd].to_vec())
            .collect();
        let (task, (mode, episode)) = keys[i].clone();
        writer.write(&LatentEpisode {
            entry: EpisodeEntry {
                episode_index: meta.episode_index,
                task,
                mode,
                episode,
                split: splits[i],
                states,
                success: meta
                    .extras
                    .get("plannable/success")
                    .and_then(ExtraValue::as_bool),
            },
            latents,
            actions: blocks,
            state,
        })?;
        report.frames += length;
        report.states += states;
        on_episode(
            i + 1,
            report.episodes,
            report.frames as f64 / start.elapsed().as_secs_f64().max(1e-9),
        );
    }
    let cache = writer.finish()?;
    report.seconds = start.elapsed().as_secs_f64();
    Ok((cache, report))
}

/// The mode an episode of a dataset plannable did not collect has: every
/// one is a demonstration.
pub const DEMONSTRATION_MODE: &str = "demonstration";

/// An episode's task, mode and number within (task, mode): from plannable's
/// episode extras, else its tasks joined, [`DEMONSTRATION_MODE`] and its
/// episode index.
fn episode_key(m: &EpisodeMeta) -> (String, (String, u64)) {
    let extra = |key: &str| m.extras.get(key);
    let task = extra("plannable/task")
        .and_then(ExtraValue::as_str)
        .map_or_else(|| m.tasks.join(","), str::to_string);
    let mode = extra("plannable/mode")
        .and_then(ExtraValue::as_str)
        .unwrap_or(DEMONSTRATION_MODE)
        .to_string();
    let episode = extra("plannable/episode")
        .and_then(ExtraValue::as_i64)
        .map_or(m.episode_index, |e| e as u64);
    (task, (mode, episode))
}

/// A float column (float32 or float64) as one flat f32 vector; zeros when
/// the dataset lacks it.
fn column_f32(data: &plannable_data::lerobot::EpisodeData, name: &str, width: usize) -> Vec<f32> {
    match data.column(name) {
        Some(c) => match (c.as_f32(), c.as_f64()) {
            (Some(v), _) => v.to_vec(),
            (None, Some(v)) => v.iter().map(|x| *x as f32).collect(),
            (None, None) => vec![0.0; data.meta.length as usize * width],
        },
        None => vec![0.0; data.meta.length as usize * width],
    }
}

/// Decoded frames as one `uint8 [N, 256, 256, 3]` tensor; frames of another
/// size are resized to 256x256 (antialiased bilinear, the full frame).
fn frames_tensor(frames: Vec<RgbImage>) -> Tensor {
    let n = frames.len() as i64;
    let (w, h) = frames.first().map_or((0, 0), |f| (f.width, f.height));
    let bytes: Vec<u8> = frames.into_iter().flat_map(|f| f.data).collect();
    let t = Tensor::from_slice(&bytes).view([n, h as i64, w as i64, 3]);
    if (w, h) == (FRAME_SIZE as u32, FRAME_SIZE as u32) {
        return t;
    }
    let size = FRAME_SIZE as i64;
    t.permute([0, 3, 1, 2])
        .to_kind(Kind::Float)
        .internal_upsample_bilinear2d_aa([size, size], false, None, None)
        .round()
        .clamp(0.0, 255.0)
        .to_kind(Kind::Uint8)
        .permute([0, 2, 3, 1])
        .contiguous()
}

/// The frame indices of the history ending at frame `end` (the first frame
/// repeated before the episode starts).
pub fn history_indices(end: usize) -> Vec<i64> {
    (0..HISTORY_FRAMES)
        .map(|k| (end as i64 + 1 - HISTORY_FRAMES as i64 + k as i64).max(0))
        .collect()
}

/// Encodes state `t = 0..states` (history ending at frame `t * steps`) in
/// batches and returns `[states, tokens, dim]` flat.
fn encode_states(
    encoder: &dyn Encoder,
    frames: &Tensor,
    states: usize,
    steps: usize,
    cfg: &EncodeConfig,
) -> Result<Vec<f32>, EncodeStageError> {
    let mut out = Vec::new();
    let batch = cfg.batch.max(1);
    for first in (0..states).step_by(batch) {
        let last = (first + batch).min(states);
        let idx: Vec<i64> = (first..last)
            .flat_map(|t| history_indices(t * steps))
            .collect();
        let n = (last - first) as i64;
        let histories = frames
            .index_select(0, &Tensor::from_slice(&idx))
            .view([
                n,
                HISTORY_FRAMES as i64,
                FRAME_SIZE as i64,
                FRAME_SIZE as i64,
                3,
            ])
            .to_device(cfg.device);
        let tokens = tch::no_grad(|| encoder.encode(&histories))?;
        let reduced = cfg
            .tokens
            .reduce(&tokens)?
            .to_device(Device::Cpu)
            .to_kind(Kind::Float);
        out.extend(Vec::<f32>::try_from(reduced.flatten(0, -1)).map_err(EncodeError::Torch)?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histories_repeat_the_first_frame_before_the_start() {
        assert_eq!(history_indices(0), vec![0; 16]);
        let h = history_indices(4);
        assert_eq!(&h[..11], &[0; 11]);
        assert_eq!(&h[11..], &[0, 1, 2, 3, 4]);
        assert_eq!(history_indices(20), (5..=20).collect::<Vec<i64>>());
    }
}
