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
//! - **Optimiser**: AdamW ([`crate::adamw`]; lr 1e-3, weight decay 0.05 on every variable,
//!   betas 0.9/0.999); an optimiser step per `batch` (64) windows, gathered as
//!   micro-batches of `micro_batch` (16) with gradient accumulation (the last
//!   batch of an epoch may be smaller); learning rate per optimiser step: 5%
//!   linear warm-up, then cosine decay to 1e-5, over the steps of `epochs`
//!   epochs (early stopping ends the schedule before its end).
//! - **Selection**: validation loss after every epoch; the lowest one's
//!   checkpoint is written to the output folder; training stops after
//!   `patience` epochs without improvement.
//! - **Determinism**: initial weights from `seed`'s own streams
//!   ([`crate::Checkpoint::random_init`]), the window order
//!   of every epoch from a ChaCha8 RNG seeded with `seed`; on the CPU a run
//!   repeats bit for bit for the same number of libtorch threads (reductions
//!   split across threads can round differently for another count; pin it with
//!   `threads`). CUDA kernels are not guaranteed deterministic.
//! - **Resuming** ([`crate::resume`]): after every epoch the run's full state
//!   (weights, AdamW moments and step count, epochs done, best loss and
//!   epoch, patience counter, log) is written atomically to
//!   `resume.safetensors`. [`RunMode::Resume`] continues from it to the same
//!   bytes of `model.safetensors` and the same log (but for the `seconds`
//!   of each epoch) as an uninterrupted run on the same machine and thread
//!   count; other settings or another cache are refused, naming the first
//!   differing key; a finished run is left as it is. [`RunMode::New`]
//!   refuses a folder that already holds a run.
//!
//! The output folder holds `model.safetensors` and `config.json` (the
//! predictor's shape, plus the training record under [`TRAINING_KEY`]: these
//! settings, the cache's manifest, its statistics' path and the best epoch),
//! `stats.safetensors` (a copy of the cache's statistics, to standardise new
//! latents the same way), `train_log.jsonl` (one [`EpochRecord`] a line) and
//! `resume.safetensors`. Every file is replaced atomically (written beside
//! its name, then renamed).

use plannable_core::Classify;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use plannable_core::fsutil::write_atomic;
use plannable_data::latents::{LatentCache, LatentError, Split};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::{Device, Tensor};

use crate::adamw::{AdamW, AdamWConfig};
use crate::checkpoint::{Checkpoint, CONFIG_FILE, WEIGHTS_FILE};
use crate::config::{ConfigError, PredictorConfig};
use crate::device::{parse_device, DeviceError};
use crate::predictor::Predictor;
use crate::resume::{
    self, write_safetensors_atomic, Progress, ResumeState, RunIdentity, SavedRun, RESUME_FILE,
};
use crate::trained::{write_config, TrainingRecord, STATS_FILE};
use crate::windows::{WindowBatch, Windows};

/// The training log of an output folder.
pub const TRAIN_LOG_FILE: &str = "train_log.jsonl";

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
    /// The predictor this trains for latents of `latent_dim` with
    /// `tokens_per_state` tokens and action blocks of `action_dim` values.
    pub fn predictor_config(
        &self,
        latent_dim: usize,
        tokens_per_state: usize,
        action_dim: usize,
    ) -> PredictorConfig {
        PredictorConfig {
            latent_dim,
            tokens_per_state,
            width: self.width,
            depth: self.depth,
            heads: self.heads,
            mlp_ratio: self.mlp_ratio,
            history: self.history,
            action_dim,
        }
    }

    /// The optimiser's hyper-parameters (the learning rate is per step).
    pub fn adamw(&self) -> AdamWConfig {
        AdamWConfig {
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
            weight_decay: self.weight_decay,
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
    /// Another process is training into the same folder.
    #[error(transparent)]
    Lock(#[from] plannable_core::lock::LockError),
    /// The latent cache could not be read.
    #[error(transparent)]
    Latents(#[from] LatentError),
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
    #[error("no {split} window: a window needs {needed} states (history {history} + h_train {h_train}) but the longest {split} episode of {dir} has {longest}; lower h_train")]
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
    /// Without [`RunMode::Resume`], the output folder already holds a run.
    #[error("{dir} already holds a training run ({file}); resume it or train into another folder")]
    RunExists {
        /// The output folder.
        dir: PathBuf,
        /// A file of the run found there.
        file: &'static str,
    },
    /// The run to resume was made with other settings or another cache.
    #[error("{path} was trained with {key} = {saved}, but this run has {key} = {given}; resume with the saved settings and cache, or train into another folder")]
    ResumeMismatch {
        /// The resume file.
        path: PathBuf,
        /// The first differing key (dotted, e.g. `settings.epochs`).
        key: String,
        /// Its saved value.
        saved: serde_json::Value,
        /// This run's value.
        given: serde_json::Value,
    },
    /// The resume file cannot be used.
    #[error("cannot resume from {path}: {reason}; delete it to train the folder from scratch")]
    Resume {
        /// The resume file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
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
    #[error("cannot write {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

impl Classify for TrainError {
    fn is_input_error(&self) -> bool {
        match self {
            TrainError::Latents(e) => e.is_input_error(),
            TrainError::Lock(e) => e.is_input_error(),
            TrainError::NonFinite { .. } | TrainError::Io { .. } => false,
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

/// How a run went (so far, when a monitor stopped it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    /// The epoch whose checkpoint was kept.
    pub best_epoch: usize,
    /// Its validation loss.
    pub best_val_loss: f64,
    /// The no-motion baseline's validation loss.
    pub no_motion_val_loss: f64,
    /// Epochs run, those of earlier invocations included.
    pub epochs_run: usize,
    /// Whether early stopping ended the run.
    pub stopped_early: bool,
    /// Whether the run is over; false when a [`TrainMonitor`] stopped it
    /// (continue it with [`RunMode::Resume`]).
    pub finished: bool,
    /// Epochs an earlier invocation had finished when this one resumed (0
    /// for a new run; `epochs_run` when the run had already finished and
    /// nothing was done).
    pub resumed_after: usize,
    /// Training windows.
    pub train_windows: usize,
    /// Validation windows.
    pub val_windows: usize,
    /// Learned parameters.
    pub parameters: usize,
    /// Every epoch's record, as in `train_log.jsonl` (those of earlier
    /// invocations read back from it, so to JSON's last-bit precision).
    pub epochs: Vec<EpochRecord>,
}

/// What [`train`] does with an output folder that already holds a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunMode {
    /// Start a new run; refuse a folder holding one ([`TrainError::RunExists`]).
    New,
    /// Continue the folder's run from its resume state (a finished run is
    /// left as it is); start a new one where there is no resume state.
    Resume,
}

/// Training progress after one optimiser step.
#[derive(Clone, Debug, PartialEq)]
pub struct StepProgress {
    /// The epoch, from 1.
    pub epoch: usize,
    /// The most epochs.
    pub epochs: usize,
    /// Training windows done in this epoch.
    pub windows_done: usize,
    /// Training windows per epoch.
    pub windows: usize,
    /// Mean loss of this step's windows.
    pub loss: f64,
    /// This step's learning rate.
    pub lr: f64,
}

/// Watches a run: [`TrainMonitor::step`] after every optimiser step,
/// [`TrainMonitor::epoch`] after every epoch (once its checkpoint, log and
/// resume state are written), which may stop the run there. `()` watches
/// nothing.
pub trait TrainMonitor {
    /// Called after every optimiser step.
    fn step(&mut self, _progress: &StepProgress) {}
    /// Called after every epoch; [`ControlFlow::Break`] stops the run, which
    /// [`RunMode::Resume`] can continue.
    fn epoch(&mut self, _record: &EpochRecord) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
}

impl TrainMonitor for () {}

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
        let (mut model, mut no_motion) = (0.0, 0.0);
        let all: Vec<usize> = (0..windows.len()).collect();
        for indices in all.chunks(chunk) {
            let b = windows.batch(indices, predictor.device());
            model += window_losses(&rollout(predictor, &b), &b.targets)
                .sum(None)
                .double_value(&[]);
            let last = b.history_latents.select(1, -1).unsqueeze(1);
            no_motion += window_losses(&last.expand_as(&b.targets), &b.targets)
                .sum(None)
                .double_value(&[]);
        }
        let n = windows.len() as f64;
        (model / n, no_motion / n)
    })
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The files whose presence marks a folder as holding a run.
const RUN_FILES: [&str; 5] = [
    RESUME_FILE,
    TRAIN_LOG_FILE,
    WEIGHTS_FILE,
    CONFIG_FILE,
    STATS_FILE,
];

/// The run in `out_dir` to continue, if any: refuses a folder holding a run
/// under [`RunMode::New`], and a resume state of another run.
fn existing_run(
    out_dir: &Path,
    mode: RunMode,
    identity: &RunIdentity,
) -> Result<Option<SavedRun>, TrainError> {
    let path = out_dir.join(RESUME_FILE);
    if mode == RunMode::New {
        return match RUN_FILES.into_iter().find(|f| out_dir.join(f).exists()) {
            Some(file) => Err(TrainError::RunExists {
                dir: out_dir.to_path_buf(),
                file,
            }),
            None => Ok(None),
        };
    }
    if !path.exists() {
        return Ok(None);
    }
    let saved = SavedRun::load(&path).map_err(|reason| TrainError::Resume {
        path: path.clone(),
        reason,
    })?;
    if let Some((key, saved, given)) = saved.state.identity.first_difference(identity) {
        return Err(TrainError::ResumeMismatch {
            path,
            key,
            saved,
            given,
        });
    }
    Ok(Some(saved))
}

/// The training and validation windows of `cache`; refuses an empty split.
fn load_windows(cache: &LatentCache, cfg: &TrainConfig) -> Result<(Windows, Windows), TrainError> {
    if !cache.index.iter().any(|e| e.split == Split::Train) {
        return Err(TrainError::EmptyTrainSplit {
            dir: cache.dir.clone(),
        });
    }
    let load = |split, name| {
        let windows = Windows::load(cache, split, cfg.history, cfg.h_train)?;
        if windows.is_empty() {
            return Err(TrainError::NoWindow {
                split: name,
                needed: cfg.history + cfg.h_train,
                history: cfg.history,
                h_train: cfg.h_train,
                longest: windows.longest_episode(),
                dir: cache.dir.clone(),
            });
        }
        Ok(windows)
    };
    Ok((
        load(Split::Train, "training")?,
        load(Split::Validation, "validation")?,
    ))
}

/// A run in progress: the model, its optimiser and where it stands.
struct Run<'a> {
    cfg: &'a TrainConfig,
    cache: &'a LatentCache,
    out_dir: &'a Path,
    identity: RunIdentity,
    device: Device,
    train: Windows,
    val: Windows,
    checkpoint: Checkpoint,
    opt: AdamW,
    progress: Progress,
    records: Vec<EpochRecord>,
    total_steps: usize,
}

impl Run<'_> {
    /// The last finite training loss, for error messages.
    fn last_finite(&self) -> String {
        self.progress
            .last_finite
            .map_or("none".to_string(), |v| format!("{v:.6}"))
    }

    /// One epoch's optimiser steps over the windows in `order`; returns the
    /// mean training loss and the last learning rate.
    fn train_epoch(
        &mut self,
        epoch: usize,
        order: &[usize],
        monitor: &mut impl TrainMonitor,
    ) -> Result<(f64, f64), TrainError> {
        let (mut sum, mut lr, mut done) = (0.0, self.cfg.lr, 0);
        for batch in order.chunks(self.cfg.batch) {
            let step = self.opt.steps() as usize;
            lr = learning_rate(self.cfg, step, self.total_steps);
            self.opt.zero_grad();
            let mut batch_sum = 0.0;
            for micro in batch.chunks(self.cfg.micro_batch) {
                let b = self.train.batch(micro, self.device);
                let (predicted, tape) = self.checkpoint.predictor.rollout_for_training(
                    &b.history_latents,
                    &b.history_actions,
                    &b.future_actions,
                );
                let loss = window_losses(&predicted, &b.targets).mean(None);
                let value = loss.double_value(&[]);
                if !value.is_finite() {
                    return Err(TrainError::NonFinite {
                        phase: "training",
                        value,
                        epoch,
                        step: step + 1,
                        last_finite: self.last_finite(),
                    });
                }
                self.progress.last_finite = Some(value);
                batch_sum += value * micro.len() as f64;
                tape.backward(&(loss * (micro.len() as f64 / batch.len() as f64)));
            }
            self.opt.step(lr);
            sum += batch_sum;
            done += batch.len();
            monitor.step(&StepProgress {
                epoch,
                epochs: self.cfg.epochs,
                windows_done: done,
                windows: order.len(),
                loss: batch_sum / batch.len() as f64,
                lr,
            });
        }
        Ok((sum / order.len() as f64, lr))
    }

    /// Trains and validates epoch `epoch`, keeps its checkpoint if it is the
    /// best so far, and writes the log and the resume state.
    fn epoch(
        &mut self,
        epoch: usize,
        order: &[usize],
        monitor: &mut impl TrainMonitor,
    ) -> Result<EpochRecord, TrainError> {
        let started = Instant::now();
        let (train_loss, lr) = self.train_epoch(epoch, order, monitor)?;
        let (val_loss, no_motion) = validate(&self.checkpoint.predictor, &self.val, self.cfg.batch);
        if !val_loss.is_finite() {
            return Err(TrainError::NonFinite {
                phase: "validation",
                value: val_loss,
                epoch,
                step: self.opt.steps() as usize,
                last_finite: self.last_finite(),
            });
        }
        let improved = val_loss < self.progress.best_val_loss;
        if improved {
            self.progress.best_epoch = epoch;
            self.progress.best_val_loss = val_loss;
            self.progress.stale = 0;
            self.save_best(no_motion)?;
        } else {
            self.progress.stale += 1;
        }
        self.progress.epochs_done = epoch;
        self.progress.finished =
            self.progress.stale >= self.cfg.patience || epoch == self.cfg.epochs;
        let record = EpochRecord {
            epoch,
            train_loss,
            val_loss,
            no_motion_val_loss: no_motion,
            best_val_loss: self.progress.best_val_loss,
            improved,
            lr,
            seconds: started.elapsed().as_secs_f64(),
        };
        self.progress.log += &(serde_json::to_string(&record).expect("serialises") + "\n");
        self.records.push(record.clone());
        self.write_log()?;
        let state = ResumeState {
            identity: self.identity.clone(),
            optimiser_steps: self.opt.steps(),
            progress: self.progress.clone(),
        };
        resume::save(self.out_dir, &self.checkpoint.vs, &self.opt, &state)
            .map_err(io_error(&self.out_dir.join(RESUME_FILE)))?;
        Ok(record)
    }

    /// Writes `train_log.jsonl` from the progress's log text.
    fn write_log(&self) -> Result<(), TrainError> {
        let path = self.out_dir.join(TRAIN_LOG_FILE);
        write_atomic(&path, self.progress.log.as_bytes()).map_err(io_error(&path))
    }

    /// Writes the current weights as the kept checkpoint, with the training
    /// record in its `config.json`.
    fn save_best(&self, no_motion: f64) -> Result<(), TrainError> {
        let weights = self.out_dir.join(WEIGHTS_FILE);
        let tensors: Vec<(String, Tensor)> = self.checkpoint.vs.variables().into_iter().collect();
        write_safetensors_atomic(&weights, &tensors).map_err(io_error(&weights))?;
        let record = TrainingRecord {
            settings: self.cfg.clone(),
            latents: self.cache.manifest.clone(),
            stats: self.cache.dir.join(STATS_FILE),
            stats_copy: STATS_FILE.to_string(),
            seed: self.cfg.seed,
            best_epoch: self.progress.best_epoch,
            best_val_loss: self.progress.best_val_loss,
            no_motion_val_loss: no_motion,
            train_windows: self.train.len(),
            val_windows: self.val.len(),
        };
        write_config(self.out_dir, self.checkpoint.predictor.config(), &record)
            .map_err(io_error(&self.out_dir.join(CONFIG_FILE)))
    }
}

/// The summary of a run standing at `progress` with these `records`.
fn summary(
    cfg: &TrainConfig,
    progress: &Progress,
    records: Vec<EpochRecord>,
    resumed_after: usize,
    parameters: usize,
) -> TrainSummary {
    TrainSummary {
        best_epoch: progress.best_epoch,
        best_val_loss: progress.best_val_loss,
        no_motion_val_loss: records.last().map_or(f64::NAN, |r| r.no_motion_val_loss),
        epochs_run: progress.epochs_done,
        stopped_early: progress.finished && progress.epochs_done < cfg.epochs,
        finished: progress.finished,
        resumed_after,
        train_windows: progress.train_windows,
        val_windows: progress.val_windows,
        parameters,
        epochs: records,
    }
}

/// Trains a predictor on the latent cache in `cache_dir` and writes the
/// lowest-validation-loss checkpoint, the statistics, the log and the
/// resume state to `out_dir` (see the module documentation), telling
/// `monitor` about every step and epoch. `mode` says what to do with a
/// folder that already holds a run. A NaN or infinite loss stops the run
/// with [`TrainError::NonFinite`], leaving the best checkpoint so far in
/// place.
pub fn train(
    cache_dir: &Path,
    out_dir: &Path,
    cfg: &TrainConfig,
    mode: RunMode,
    monitor: &mut impl TrainMonitor,
) -> Result<TrainSummary, TrainError> {
    cfg.validate()?;
    let device = parse_device(&cfg.device)?;
    let _writer = plannable_core::lock::OutputLock::acquire(out_dir)?;
    if let Some(threads) = cfg.threads {
        tch::set_num_threads(threads as i32);
    }
    let cache = LatentCache::open(cache_dir)?;
    let model_cfg = cfg.predictor_config(
        cache.manifest.dim,
        cache.manifest.tokens_per_state,
        cache.manifest.block_dim(),
    );
    model_cfg.validate()?;
    let identity = RunIdentity::new(cfg, &cache);
    let saved = existing_run(out_dir, mode, &identity)?;
    if let Some(saved) = saved.as_ref().filter(|s| s.state.progress.finished) {
        let progress = &saved.state.progress;
        let parameters = model_cfg.parameter_count();
        return Ok(summary(
            cfg,
            progress,
            saved.records.clone(),
            progress.epochs_done,
            parameters,
        ));
    }
    let (train, val) = load_windows(&cache, cfg)?;

    std::fs::create_dir_all(out_dir).map_err(io_error(out_dir))?;
    let stats_copy = out_dir.join(STATS_FILE);
    std::fs::copy(cache_dir.join(STATS_FILE), &stats_copy).map_err(io_error(&stats_copy))?;
    let checkpoint = Checkpoint::random_init(model_cfg, cfg.seed as i64, device)?;
    let mut opt = AdamW::new(&checkpoint.vs, cfg.adamw());
    let (progress, records) = match saved {
        Some(saved) => {
            saved
                .restore(&checkpoint.vs, &mut opt)
                .map_err(|reason| TrainError::Resume {
                    path: out_dir.join(RESUME_FILE),
                    reason,
                })?;
            (saved.state.progress, saved.records)
        }
        None => (Progress::start(train.len(), val.len()), Vec::new()),
    };
    let resumed_after = progress.epochs_done;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut order: Vec<usize> = (0..train.len()).collect();
    for _ in 0..resumed_after {
        order.shuffle(&mut rng);
    }
    let mut run = Run {
        cfg,
        cache: &cache,
        out_dir,
        identity,
        device,
        total_steps: train.len().div_ceil(cfg.batch) * cfg.epochs,
        train,
        val,
        checkpoint,
        opt,
        progress,
        records,
    };
    run.write_log()?;
    while !run.progress.finished {
        order.shuffle(&mut rng);
        let record = run.epoch(run.progress.epochs_done + 1, &order, monitor)?;
        if monitor.epoch(&record).is_break() {
            break;
        }
    }
    let parameters = run.checkpoint.predictor.parameter_count();
    Ok(summary(
        cfg,
        &run.progress,
        run.records,
        resumed_after,
        parameters,
    ))
}
