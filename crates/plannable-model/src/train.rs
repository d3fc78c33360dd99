//! Training the predictor on a latent cache (PROTOCOL section 1, "Training").
//!
//! - **Windows** ([`crate::windows`]): every window of `history` real states
//!   plus `h_train` future states inside one episode, per split; latents
//!   standardised with the cache's training mean/std.
//! - **Recursive loss**: the window's real history and real future action
//!   blocks go through [`Predictor::rollout`] (one candidate per window), so
//!   each predicted state is fed back as the input of the next step. The loss
//!   of a window is, averaged over its `h_train` rollout steps, the mean
//!   squared error plus the cosine distance `1 - cos` (cosine over the
//!   flattened tokens of a state) to the target latents, equal weights.
//! - **Optimiser**: AdamW (lr 1e-3, weight decay 0.05 on every variable,
//!   betas 0.9/0.999); an optimiser step per `batch` (64) windows, gathered as
//!   micro-batches of `micro_batch` (16) with gradient accumulation (the last
//!   batch of an epoch may be smaller); learning rate per optimiser step: 5%
//!   linear warm-up, then cosine decay to 1e-5, over the steps of `epochs`
//!   epochs (early stopping ends the schedule before its end).
//! - **Selection**: validation loss after every epoch; the lowest one's
//!   checkpoint is written to the output folder; training stops after
//!   `patience` epochs without improvement.
//! - **Determinism**: weights from `tch::manual_seed(seed)`, the window order
//!   of every epoch from a ChaCha8 RNG seeded with `seed`; on the CPU a run
//!   repeats bit for bit for the same number of libtorch threads (reductions
//!   split across threads can round differently for another count; pin it with
//!   `threads`). CUDA kernels are not guaranteed deterministic.
//!
//! The output folder holds `model.safetensors` and `config.json` (the
//! predictor's shape, plus the training record under [`TRAINING_KEY`]: these
//! settings, the cache's manifest, its statistics' path and the best epoch),
//! `stats.safetensors` (a copy of the cache's statistics, to standardise new
//! latents the same way) and `train_log.jsonl` (one [`EpochRecord`] a line).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use plannable_data::latents::{LatentCache, LatentError, Split, BLOCK_DIM};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::{nn, nn::OptimizerConfig, Tensor};

use crate::checkpoint::{Checkpoint, CheckpointError, CONFIG_FILE, TRAINING_KEY};
use crate::config::{ConfigError, PredictorConfig};
use crate::device::{parse_device, DeviceError};
use crate::predictor::Predictor;
use crate::windows::{WindowBatch, Windows};

/// The training log of an output folder.
pub const TRAIN_LOG_FILE: &str = "train_log.jsonl";
/// The copy of the cache's statistics in an output folder.
pub const STATS_FILE: &str = "stats.safetensors";

/// Every setting of a training run; [`TrainConfig::default`] is the protocol's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Recursive rollout steps per window (`H_train`).
    pub h_train: usize,
    /// The most epochs.
    pub epochs: usize,
    /// Epochs without a lower validation loss before stopping.
    pub patience: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Learning rate at the end of the cosine decay.
    pub min_lr: f64,
    /// Fraction of the optimiser steps spent in linear warm-up.
    pub warmup_fraction: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// AdamW first-moment decay.
    pub beta1: f64,
    /// AdamW second-moment decay.
    pub beta2: f64,
    /// AdamW epsilon.
    pub eps: f64,
    /// Windows per optimiser step (the effective batch).
    pub batch: usize,
    /// Windows per forward/backward pass (gradients accumulate over `batch`).
    pub micro_batch: usize,
    /// Seed of the initial weights and the window order.
    pub seed: u64,
    /// Predictor width.
    pub width: usize,
    /// Predictor blocks.
    pub depth: usize,
    /// Attention heads.
    pub heads: usize,
    /// MLP ratio.
    pub mlp_ratio: usize,
    /// History states per window.
    pub history: usize,
    /// `cpu`, `cuda` or `cuda:N`.
    pub device: String,
    /// libtorch intra-op threads to set before training (`None`: leave as is).
    pub threads: Option<usize>,
}

impl Default for TrainConfig {
    fn default() -> TrainConfig {
        let shape = PredictorConfig::baseline(1, 1);
        TrainConfig {
            h_train: 5,
            epochs: 40,
            patience: 3,
            lr: 1e-3,
            min_lr: 1e-5,
            warmup_fraction: 0.05,
            weight_decay: 0.05,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            batch: 64,
            micro_batch: 16,
            seed: 0,
            width: shape.width,
            depth: shape.depth,
            heads: shape.heads,
            mlp_ratio: shape.mlp_ratio,
            history: shape.history,
            device: "cpu".to_string(),
            threads: None,
        }
    }
}

impl TrainConfig {
    /// The predictor this trains for latents of `latent_dim` with `tokens_per_state` tokens.
    pub fn predictor_config(&self, latent_dim: usize, tokens_per_state: usize) -> PredictorConfig {
        PredictorConfig {
            latent_dim,
            tokens_per_state,
            width: self.width,
            depth: self.depth,
            heads: self.heads,
            mlp_ratio: self.mlp_ratio,
            history: self.history,
            action_dim: BLOCK_DIM,
        }
    }

    fn validate(&self) -> Result<(), TrainError> {
        let bad = |field, reason: &str| {
            Err(TrainError::Setting {
                field,
                reason: reason.to_string(),
            })
        };
        for (field, value) in [
            ("h_train", self.h_train),
            ("epochs", self.epochs),
            ("patience", self.patience),
            ("batch", self.batch),
            ("micro_batch", self.micro_batch),
        ] {
            if value == 0 {
                return bad(field, "must be at least 1");
            }
        }
        if self.micro_batch > self.batch {
            return bad("micro_batch", "must not exceed batch");
        }
        if !(0.0..1.0).contains(&self.warmup_fraction) {
            return bad("warmup_fraction", "must lie in [0, 1)");
        }
        if !(self.lr > 0.0 && self.min_lr >= 0.0 && self.min_lr <= self.lr) {
            return bad("lr", "must be positive and at least min_lr (>= 0)");
        }
        Ok(())
    }
}

/// What went wrong in training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The latent cache could not be read.
    #[error(transparent)]
    Latents(#[from] LatentError),
    /// A checkpoint could not be written.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The predictor shape is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The device is unknown or absent.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// A training setting is invalid.
    #[error("training setting `{field}` {reason}")]
    Setting {
        /// The [`TrainConfig`] key.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The cache's training split holds no episode.
    #[error("the latent cache {dir} has no training episode; encode more episodes (every fifth episode of a task is validation)")]
    EmptyTrainSplit {
        /// The cache folder.
        dir: PathBuf,
    },
    /// A split has episodes but none long enough for one window.
    #[error("no {split} window: a window needs {needed} states (history {history} + h_train {h_train}) but the longest {split} episode of {dir} has {longest}; lower --h-train")]
    NoWindow {
        /// `training` or `validation`.
        split: &'static str,
        /// States per window.
        needed: usize,
        /// History states.
        history: usize,
        /// Rollout steps.
        h_train: usize,
        /// The longest episode of the split.
        longest: usize,
        /// The cache folder.
        dir: PathBuf,
    },
    /// The output folder holds a checkpoint for other latents.
    #[error("{path} is a predictor for latents of {found_tokens} x {found_dim}, but the cache {cache} holds {tokens} x {dim}; train into another folder")]
    LatentMismatch {
        /// The existing `config.json`.
        path: PathBuf,
        /// Its `tokens_per_state`.
        found_tokens: usize,
        /// Its `latent_dim`.
        found_dim: usize,
        /// The cache folder.
        cache: PathBuf,
        /// The cache's tokens per state.
        tokens: usize,
        /// The cache's token width.
        dim: usize,
    },
    /// A loss became NaN or infinite.
    #[error("the {phase} loss became {value} in epoch {epoch} at optimiser step {step} (last finite loss {last_finite}); the best checkpoint so far (if any) is kept; try a lower lr")]
    NonFinite {
        /// `training` or `validation`.
        phase: &'static str,
        /// The loss value.
        value: f64,
        /// The epoch (1-based).
        epoch: usize,
        /// The optimiser step of the run (1-based) being computed.
        step: usize,
        /// The last finite training loss, `none` before the first.
        last_finite: String,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

impl TrainError {
    /// Whether the user can fix this by changing what they asked for (a
    /// setting, the cache, the output folder); not for I/O failures or a
    /// diverging run.
    pub fn is_input_error(&self) -> bool {
        match self {
            TrainError::Latents(e) => e.is_input_error(),
            TrainError::Checkpoint(_) | TrainError::NonFinite { .. } | TrainError::Io { .. } => {
                false
            }
            _ => true,
        }
    }
}

/// One epoch of training, as logged in `train_log.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// The epoch, from 1.
    pub epoch: usize,
    /// Mean training loss over the epoch's windows (weights changing during the epoch).
    pub train_loss: f64,
    /// Mean validation loss after the epoch.
    pub val_loss: f64,
    /// Validation loss of predicting `z_{t+k} = z_t` at every rollout step.
    pub no_motion_val_loss: f64,
    /// The lowest validation loss so far (this epoch's included).
    pub best_val_loss: f64,
    /// Whether this epoch's checkpoint was kept.
    pub improved: bool,
    /// Learning rate of the epoch's last optimiser step.
    pub lr: f64,
    /// Wall-clock seconds of the epoch (training and validation).
    pub seconds: f64,
}

/// How a finished run went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    /// The epoch whose checkpoint was kept.
    pub best_epoch: usize,
    /// Its validation loss.
    pub best_val_loss: f64,
    /// The no-motion baseline's validation loss.
    pub no_motion_val_loss: f64,
    /// Epochs run.
    pub epochs_run: usize,
    /// Whether early stopping ended the run.
    pub stopped_early: bool,
    /// Training windows.
    pub train_windows: usize,
    /// Validation windows.
    pub val_windows: usize,
    /// Learned parameters.
    pub parameters: usize,
}

/// The loss of each window, `[B]`: MSE plus `1 - cos` (over the flattened
/// tokens of a state) between `predictions` and `targets` `[B, K, N, D]`,
/// averaged over the `K` rollout steps.
pub fn window_losses(predictions: &Tensor, targets: &Tensor) -> Tensor {
    let diff = predictions - targets;
    let mse = (&diff * &diff).mean_dim([2i64, 3].as_slice(), false, None);
    let cos =
        Tensor::cosine_similarity(&predictions.flatten(2, 3), &targets.flatten(2, 3), 2, 1e-8);
    (mse - cos + 1.0).mean_dim(1, false, None)
}

/// The learning rate of optimiser step `step` (from 0) of `total`.
fn learning_rate(cfg: &TrainConfig, step: usize, total: usize) -> f64 {
    let warmup = (cfg.warmup_fraction * total as f64).ceil() as usize;
    if step < warmup {
        return cfg.lr * (step + 1) as f64 / warmup as f64;
    }
    let progress = (step - warmup) as f64 / (total - warmup).max(1) as f64;
    cfg.min_lr + 0.5 * (cfg.lr - cfg.min_lr) * (1.0 + (std::f64::consts::PI * progress).cos())
}

fn rollout(predictor: &Predictor, b: &WindowBatch) -> Tensor {
    predictor.rollout(&b.history_latents, &b.history_actions, &b.future_actions)
}

/// Mean validation losses of the model and of the no-motion baseline.
fn validate(predictor: &Predictor, windows: &Windows, chunk: usize) -> (f64, f64) {
    tch::no_grad(|| {
        let (mut model, mut still) = (0.0, 0.0);
        let all: Vec<usize> = (0..windows.len()).collect();
        for indices in all.chunks(chunk) {
            let b = windows.batch(indices, predictor.device());
            model += window_losses(&rollout(predictor, &b), &b.targets)
                .sum(None)
                .double_value(&[]);
            let last = b.history_latents.select(1, -1).unsqueeze(1);
            still += window_losses(&last.expand_as(&b.targets), &b.targets)
                .sum(None)
                .double_value(&[]);
        }
        let n = windows.len() as f64;
        (model / n, still / n)
    })
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Refuses an output folder whose checkpoint was made for other latents.
fn check_existing(out_dir: &Path, cache: &LatentCache) -> Result<(), TrainError> {
    let path = out_dir.join(CONFIG_FILE);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(());
    };
    let Ok(value) = serde_json::from_str::<serde_json::Value>(&text) else {
        return Ok(());
    };
    let field = |k: &str| value.get(k).and_then(|v| v.as_u64()).map(|v| v as usize);
    let (tokens, dim) = (cache.manifest.tokens_per_state, cache.manifest.dim);
    match (field("tokens_per_state"), field("latent_dim")) {
        (Some(found_tokens), Some(found_dim)) if (found_tokens, found_dim) != (tokens, dim) => {
            Err(TrainError::LatentMismatch {
                path,
                found_tokens,
                found_dim,
                cache: cache.dir.clone(),
                tokens,
                dim,
            })
        }
        _ => Ok(()),
    }
}

/// Saves the checkpoint with the training record in its `config.json`.
fn save(
    checkpoint: &Checkpoint,
    out_dir: &Path,
    record: &serde_json::Value,
) -> Result<(), TrainError> {
    checkpoint.save(out_dir)?;
    let path = out_dir.join(CONFIG_FILE);
    let mut config = serde_json::to_value(checkpoint.predictor.config()).expect("serialises");
    config
        .as_object_mut()
        .expect("a config is an object")
        .insert(TRAINING_KEY.to_string(), record.clone());
    let text = serde_json::to_string_pretty(&config).expect("serialises") + "\n";
    std::fs::write(&path, text).map_err(io_error(&path))
}

/// Trains a predictor on the latent cache in `cache_dir` and writes the
/// lowest-validation-loss checkpoint, the statistics and the log to
/// `out_dir` (see the module documentation), calling `on_epoch` after each
/// epoch. A NaN or infinite loss stops the run with
/// [`TrainError::NonFinite`], leaving the best checkpoint so far in place.
pub fn train(
    cache_dir: &Path,
    out_dir: &Path,
    cfg: &TrainConfig,
    mut on_epoch: impl FnMut(&EpochRecord),
) -> Result<TrainSummary, TrainError> {
    cfg.validate()?;
    let device = parse_device(&cfg.device)?;
    if let Some(threads) = cfg.threads {
        tch::set_num_threads(threads as i32);
    }
    let cache = LatentCache::open(cache_dir)?;
    let model_cfg = cfg.predictor_config(cache.manifest.dim, cache.manifest.tokens_per_state);
    model_cfg.validate()?;
    check_existing(out_dir, &cache)?;
    if !cache.index.iter().any(|e| e.split == Split::Train) {
        return Err(TrainError::EmptyTrainSplit {
            dir: cache_dir.to_path_buf(),
        });
    }
    let mut splits = Vec::new();
    for (split, name) in [
        (Split::Train, "training"),
        (Split::Validation, "validation"),
    ] {
        let windows = Windows::load(&cache, split, cfg.history, cfg.h_train)?;
        if windows.is_empty() {
            return Err(TrainError::NoWindow {
                split: name,
                needed: cfg.history + cfg.h_train,
                history: cfg.history,
                h_train: cfg.h_train,
                longest: windows.longest_episode(),
                dir: cache_dir.to_path_buf(),
            });
        }
        splits.push(windows);
    }
    let (val, train) = (splits.pop().expect("two"), splits.pop().expect("two"));

    std::fs::create_dir_all(out_dir).map_err(io_error(out_dir))?;
    let stats_copy = out_dir.join(STATS_FILE);
    std::fs::copy(cache_dir.join("stats.safetensors"), &stats_copy)
        .map_err(io_error(&stats_copy))?;
    let log_path = out_dir.join(TRAIN_LOG_FILE);
    let mut log = std::fs::File::create(&log_path).map_err(io_error(&log_path))?;

    let checkpoint = Checkpoint::random_init(model_cfg, cfg.seed as i64, device)?;
    let mut opt = nn::AdamW {
        beta1: cfg.beta1,
        beta2: cfg.beta2,
        wd: cfg.weight_decay,
        eps: cfg.eps,
        amsgrad: false,
    }
    .build(&checkpoint.vs, cfg.lr)
    .map_err(|e| TrainError::Setting {
        field: "lr",
        reason: format!("gives no optimiser: {e}"),
    })?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let steps_per_epoch = train.len().div_ceil(cfg.batch);
    let total_steps = steps_per_epoch * cfg.epochs;
    let mut order: Vec<usize> = (0..train.len()).collect();
    let mut step = 0;
    let mut last_finite: Option<f64> = None;
    let mut best: Option<(usize, f64)> = None;
    let mut no_motion = f64::NAN;
    let mut epochs_run = 0;
    let mut stale = 0;
    let mut lr = cfg.lr;

    for epoch in 1..=cfg.epochs {
        let started = Instant::now();
        order.shuffle(&mut rng);
        let mut train_sum = 0.0;
        for batch in order.chunks(cfg.batch) {
            lr = learning_rate(cfg, step, total_steps);
            opt.set_lr(lr);
            opt.zero_grad();
            step += 1;
            for micro in batch.chunks(cfg.micro_batch) {
                let b = train.batch(micro, device);
                let loss =
                    window_losses(&rollout(&checkpoint.predictor, &b), &b.targets).mean(None);
                let value = loss.double_value(&[]);
                if !value.is_finite() {
                    return Err(TrainError::NonFinite {
                        phase: "training",
                        value,
                        epoch,
                        step,
                        last_finite: last_finite.map_or("none".to_string(), |v| format!("{v:.6}")),
                    });
                }
                last_finite = Some(value);
                train_sum += value * micro.len() as f64;
                (loss * (micro.len() as f64 / batch.len() as f64)).backward();
            }
            opt.step();
        }
        let (val_loss, still) = validate(&checkpoint.predictor, &val, cfg.batch);
        no_motion = still;
        if !val_loss.is_finite() {
            return Err(TrainError::NonFinite {
                phase: "validation",
                value: val_loss,
                epoch,
                step,
                last_finite: last_finite.map_or("none".to_string(), |v| format!("{v:.6}")),
            });
        }
        epochs_run = epoch;
        let improved = best.is_none_or(|(_, b)| val_loss < b);
        if improved {
            best = Some((epoch, val_loss));
            stale = 0;
            let record = serde_json::json!({
                "settings": cfg,
                "latents": cache.manifest,
                "stats": cache_dir.join("stats.safetensors"),
                "stats_copy": STATS_FILE,
                "seed": cfg.seed,
                "best_epoch": epoch,
                "best_val_loss": val_loss,
                "no_motion_val_loss": still,
                "train_windows": train.len(),
                "val_windows": val.len(),
            });
            save(&checkpoint, out_dir, &record)?;
        } else {
            stale += 1;
        }
        let record = EpochRecord {
            epoch,
            train_loss: train_sum / train.len() as f64,
            val_loss,
            no_motion_val_loss: still,
            best_val_loss: best.map_or(val_loss, |(_, b)| b),
            improved,
            lr,
            seconds: started.elapsed().as_secs_f64(),
        };
        let line = serde_json::to_string(&record).expect("serialises") + "\n";
        log.write_all(line.as_bytes())
            .map_err(io_error(&log_path))?;
        on_epoch(&record);
        if stale >= cfg.patience {
            break;
        }
    }
    let (best_epoch, best_val_loss) = best.expect("at least one epoch ran");
    Ok(TrainSummary {
        best_epoch,
        best_val_loss,
        no_motion_val_loss: no_motion,
        epochs_run,
        stopped_early: epochs_run < cfg.epochs,
        train_windows: train.len(),
        val_windows: val.len(),
        parameters: checkpoint.predictor.parameter_count(),
    })
}
