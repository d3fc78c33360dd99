//! `plannable encode`: a collected dataset into a latent cache, one episode
//! at a time (memory bounded), batched over states, resumable.

use crate::pooling::{TokenSpec, TokenSpecError};
use crate::state::PrivilegedState;
use crate::{EncodeError, Encoder, FRAME_SIZE, HISTORY_FRAMES};
use plannable_core::protocol::{BLOCK_DIM, ENV_STEPS_PER_BLOCK};
use plannable_core::Classify;
use plannable_data::columns::{ACTION_KEY, STATE_KEY};
use plannable_data::latents::{
    split_episodes, CacheManifest, EpisodeEntry, LatentCache, LatentCacheWriter, LatentDtype,
    LatentEpisode, LatentError,
};
use plannable_data::lerobot::{decode_png_rgb, DatasetError, Dtype, ExtraValue, LeRobotDataset};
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

/// Encodes every episode of `dataset_dir` into the cache `out_dir`;
/// `on_episode(done, total, frames_per_second)` reports progress.
pub fn encode_dataset(
    source: LatentSource<'_>,
    dataset_dir: &Path,
    out_dir: &Path,
    cfg: &EncodeConfig,
    mut on_episode: impl FnMut(usize, usize, f64),
) -> Result<(LatentCache, EncodeReport), EncodeStageError> {
    let start = Instant::now();
    let ds = LeRobotDataset::open(dataset_dir)?;
    let unusable = |reason: String| EncodeStageError::Unusable {
        dir: dataset_dir.to_path_buf(),
        reason,
    };
    let image_key = ds
        .info()
        .features
        .iter()
        .find(|f| f.dtype == Dtype::Image)
        .map(|f| f.name.clone());
    let needed = match source {
        LatentSource::Encoder(_) => image_key.ok_or_else(|| {
            unusable("the dataset has no image feature, so there are no frames to encode".into())
        })?,
        LatentSource::State(s) => s.column().to_string(),
    };
    if !ds.info().features.iter().any(|f| f.name == needed) {
        return Err(unusable(format!("the dataset has no `{needed}` feature")));
    }
    if ds.episodes().is_empty() {
        return Err(unusable("the dataset holds no episodes".into()));
    }
    let (grid, dim) = source.output_shape();
    cfg.tokens.check(grid)?;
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
        preprocessing: cfg.preprocessing.clone(),
        env_steps_per_state: ENV_STEPS_PER_BLOCK,
        history_frames: HISTORY_FRAMES,
        plannable_version: env!("CARGO_PKG_VERSION").to_string(),
    };
    let mut writer = LatentCacheWriter::open(out_dir, manifest)?;
    let keys: Vec<(String, (String, u64))> = ds
        .episodes()
        .iter()
        .map(|m| {
            let extra = |key: &str| m.extras.get(key);
            let task = extra("plannable/task")
                .and_then(ExtraValue::as_str)
                .map_or_else(|| m.tasks.join(","), str::to_string);
            let mode = extra("plannable/mode")
                .and_then(ExtraValue::as_str)
                .unwrap_or_default()
                .to_string();
            let episode = extra("plannable/episode")
                .and_then(ExtraValue::as_i64)
                .map_or(m.episode_index, |e| e as u64);
            (task, (mode, episode))
        })
        .collect();
    let splits = split_episodes(&keys);
    let mut report = EncodeReport {
        episodes: ds.episodes().len(),
        ..EncodeReport::default()
    };
    for (i, meta) in ds.episodes().iter().enumerate() {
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
        let states = (length - 1) / ENV_STEPS_PER_BLOCK + 1;
        let latents = match source {
            LatentSource::Encoder(encoder) => {
                let images = data
                    .column(&needed)
                    .and_then(|c| c.as_images())
                    .ok_or_else(|| {
                        unusable(format!(
                            "episode {} has no `{needed}` column",
                            meta.episode_index
                        ))
                    })?;
                let frames = decode_frames(images, dataset_dir)?;
                encode_states(encoder, &frames, states, cfg)?
            }
            LatentSource::State(s) => {
                let values = column_f32(&data, s.column(), s.dim());
                (0..states)
                    .flat_map(|t| {
                        let frame = t * ENV_STEPS_PER_BLOCK;
                        values[frame * s.dim()..(frame + 1) * s.dim()].to_vec()
                    })
                    .collect()
            }
        };
        let actions = column_f32(&data, ACTION_KEY, 4);
        let state7 = column_f32(&data, STATE_KEY, 7);
        let blocks: Vec<f32> = (0..states - 1)
            .flat_map(|t| actions[2 * t * 4..(2 * t + 2) * 4].to_vec())
            .collect();
        debug_assert_eq!(blocks.len(), (states - 1) * BLOCK_DIM);
        let state: Vec<f32> = (0..states)
            .flat_map(|t| {
                state7
                    .get(2 * t * 7..(2 * t + 1) * 7)
                    .map(<[f32]>::to_vec)
                    .unwrap_or_else(|| vec![0.0; 7])
            })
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

/// A float column as one flat vector (zeros when the dataset lacks it).
fn column_f32(data: &plannable_data::lerobot::EpisodeData, name: &str, width: usize) -> Vec<f32> {
    data.column(name)
        .and_then(|c| c.as_f32())
        .map(<[f32]>::to_vec)
        .unwrap_or_else(|| vec![0.0; data.meta.length as usize * width])
}

/// Decodes PNG frames to one `uint8 [N, 256, 256, 3]` tensor.
fn decode_frames(images: &[Vec<u8>], dir: &Path) -> Result<Tensor, EncodeStageError> {
    let mut bytes = Vec::with_capacity(images.len() * FRAME_SIZE * FRAME_SIZE * 3);
    for png in images {
        let img = decode_png_rgb(png)?;
        if img.width as usize != FRAME_SIZE || img.height as usize != FRAME_SIZE {
            return Err(EncodeStageError::Unusable {
                dir: dir.to_path_buf(),
                reason: format!(
                    "frames are {}x{}, expected {FRAME_SIZE}x{FRAME_SIZE} (collect at {FRAME_SIZE}x{FRAME_SIZE})",
                    img.width, img.height
                ),
            });
        }
        bytes.extend_from_slice(&img.data);
    }
    Ok(Tensor::from_slice(&bytes).view([
        images.len() as i64,
        FRAME_SIZE as i64,
        FRAME_SIZE as i64,
        3,
    ]))
}

/// The frame indices of the history ending at frame `end` (the first frame
/// repeated before the episode starts).
pub fn history_indices(end: usize) -> Vec<i64> {
    (0..HISTORY_FRAMES)
        .map(|k| (end as i64 + 1 - HISTORY_FRAMES as i64 + k as i64).max(0))
        .collect()
}

/// Encodes state `t = 0..states` (history ending at frame 2t) in batches and
/// returns `[states, tokens, dim]` flat.
fn encode_states(
    encoder: &dyn Encoder,
    frames: &Tensor,
    states: usize,
    cfg: &EncodeConfig,
) -> Result<Vec<f32>, EncodeStageError> {
    let mut out = Vec::new();
    let batch = cfg.batch.max(1);
    for first in (0..states).step_by(batch) {
        let last = (first + batch).min(states);
        let idx: Vec<i64> = (first..last)
            .flat_map(|t| history_indices(t * ENV_STEPS_PER_BLOCK))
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
