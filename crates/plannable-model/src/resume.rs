//! The resume state of a training run: `resume.safetensors` in the output
//! folder, rewritten atomically after every epoch.
//!
//! One file holds everything needed to continue the run to the result an
//! uninterrupted run would have reached: the latest weights (`param.<name>`),
//! the AdamW moments (`exp_avg.<name>`, `exp_avg_sq.<name>`) and, as the
//! UTF-8 JSON bytes of the `u8` tensor `state`, a [`ResumeState`]: what the
//! run is ([`RunIdentity`]: settings, the cache's manifest and episode
//! counts, which a resumed run must match), the optimiser step count and
//! where the run stands ([`Progress`]: epochs done, the best epoch and its
//! exact validation loss, the patience counter, the log text so far). The
//! window order needs no saved RNG: epoch `e`'s order is the `e`-th shuffle
//! of a ChaCha8 stream seeded with the run's seed, replayed on resume.
//! Keeping it all in one file makes the atomic rename the only commit point.

use std::collections::BTreeMap;
use std::io;
use std::path::Path;

use plannable_core::fsutil::partial_path;
use plannable_data::latents::{CacheManifest, LatentCache, Split};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use tch::{nn, Kind, Tensor};

use crate::adamw::AdamW;
use crate::train::{EpochRecord, TrainConfig};

/// The resume state file of a training output folder.
pub const RESUME_FILE: &str = "resume.safetensors";
/// The tensor holding the JSON [`ResumeState`].
const STATE_TENSOR: &str = "state";
/// The prefix of the weights in the resume file.
const PARAM: &str = "param.";

/// What a run trains, with what: a resumed run must match it key for key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunIdentity {
    /// The training settings.
    pub settings: TrainConfig,
    /// The latent cache's manifest.
    pub latents: CacheManifest,
    /// The cache's episodes and states per split (an extended cache differs).
    pub episodes: EpisodeCounts,
}

/// Episodes and states of each split of a cache.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeCounts {
    /// Training episodes.
    pub train: usize,
    /// Validation episodes.
    pub validation: usize,
    /// States of the training episodes.
    pub train_states: usize,
    /// States of the validation episodes.
    pub validation_states: usize,
}

impl RunIdentity {
    /// The identity of training `cache` with `settings`.
    pub fn new(settings: &TrainConfig, cache: &LatentCache) -> RunIdentity {
        let count = |split: Split| {
            let episodes = cache.index.iter().filter(|e| e.split == split);
            (episodes.clone().count(), episodes.map(|e| e.states).sum())
        };
        let ((train, train_states), (validation, validation_states)) =
            (count(Split::Train), count(Split::Validation));
        RunIdentity {
            settings: settings.clone(),
            latents: cache.manifest.clone(),
            episodes: EpisodeCounts {
                train,
                validation,
                train_states,
                validation_states,
            },
        }
    }

    /// The first key (dotted, e.g. `settings.epochs`) whose value differs
    /// from `other`'s, with this run's and `other`'s values.
    pub fn first_difference(&self, other: &RunIdentity) -> Option<(String, Value, Value)> {
        let json = |r: &RunIdentity| serde_json::to_value(r).expect("serialises");
        first_difference(&json(self), &json(other), "")
    }
}

/// The first dotted key under `prefix` where `a` and `b` differ, with both values.
fn first_difference(a: &Value, b: &Value, prefix: &str) -> Option<(String, Value, Value)> {
    if let (Value::Object(a), Value::Object(b)) = (a, b) {
        let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
        return keys.into_iter().find_map(|k| {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            first_difference(
                a.get(k).unwrap_or(&Value::Null),
                b.get(k).unwrap_or(&Value::Null),
                &key,
            )
        });
    }
    (a != b).then(|| (prefix.to_string(), a.clone(), b.clone()))
}

/// Where a run stands after its latest finished epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Epochs finished.
    pub epochs_done: usize,
    /// The epoch of the lowest validation loss (0 before the first epoch).
    pub best_epoch: usize,
    /// That validation loss (infinite before the first epoch), stored bit
    /// for bit so a resumed run compares against exactly the same value.
    #[serde(with = "f64_bits")]
    pub best_val_loss: f64,
    /// Epochs since the best one.
    pub stale: usize,
    /// The last finite training loss (for error messages).
    pub last_finite: Option<f64>,
    /// Whether the run is over (early stopping or its last epoch).
    pub finished: bool,
    /// Training windows.
    pub train_windows: usize,
    /// Validation windows.
    pub val_windows: usize,
    /// The exact text of `train_log.jsonl` so far.
    pub log: String,
}

impl Progress {
    /// A run about to start its first epoch.
    pub fn start(train_windows: usize, val_windows: usize) -> Progress {
        Progress {
            epochs_done: 0,
            best_epoch: 0,
            best_val_loss: f64::INFINITY,
            stale: 0,
            last_finite: None,
            finished: false,
            train_windows,
            val_windows,
            log: String::new(),
        }
    }

    /// The log's records.
    pub fn records(&self) -> Result<Vec<EpochRecord>, serde_json::Error> {
        self.log.lines().map(serde_json::from_str).collect()
    }
}

/// Serialises an `f64` as its IEEE bits (`u64`): JSON decimals need not
/// parse back to the same bits.
mod f64_bits {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u64(v.to_bits())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        u64::deserialize(d).map(f64::from_bits)
    }
}

/// The JSON part of the resume file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResumeState {
    /// What the run is.
    pub identity: RunIdentity,
    /// Optimiser steps taken.
    pub optimiser_steps: u64,
    /// Where it stands.
    pub progress: Progress,
}

/// A resume file as read back: its state and its tensors by name.
#[derive(Debug)]
pub struct SavedRun {
    /// The JSON part.
    pub state: ResumeState,
    /// The log's records (parsed from `state.progress.log`).
    pub records: Vec<EpochRecord>,
    tensors: BTreeMap<String, Tensor>,
}

/// Writes named tensors as a safetensors file atomically: into the
/// `.partial` file beside `path`, fsynced, then renamed into place.
pub fn write_safetensors_atomic(path: &Path, tensors: &[(String, Tensor)]) -> io::Result<()> {
    let tmp = partial_path(path);
    Tensor::write_safetensors(tensors, &tmp).map_err(|e| io::Error::other(e.to_string()))?;
    std::fs::File::open(&tmp)?.sync_all()?;
    std::fs::rename(&tmp, path)
}

/// Writes the resume file of `dir`: the weights of `vs`, the moments of
/// `opt` and `state`.
pub fn save(dir: &Path, vs: &nn::VarStore, opt: &AdamW, state: &ResumeState) -> io::Result<()> {
    let json = serde_json::to_vec(state).expect("serialises");
    let mut tensors: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .map(|(name, t)| (format!("{PARAM}{name}"), t))
        .collect();
    tensors.extend(opt.state());
    tensors.push((STATE_TENSOR.to_string(), Tensor::from_slice(&json)));
    write_safetensors_atomic(&dir.join(RESUME_FILE), &tensors)
}

impl SavedRun {
    /// Reads the resume file at `path`; the error says what is wrong with it.
    pub fn load(path: &Path) -> Result<SavedRun, String> {
        let mut tensors: BTreeMap<String, Tensor> = Tensor::read_safetensors(path)
            .map_err(|e| e.to_string())?
            .into_iter()
            .collect();
        let state = tensors
            .remove(STATE_TENSOR)
            .filter(|t| t.kind() == Kind::Uint8)
            .ok_or_else(|| format!("no u8 tensor `{STATE_TENSOR}`"))?;
        let bytes = Vec::<u8>::try_from(&state).map_err(|e| e.to_string())?;
        let state: ResumeState = serde_json::from_slice(&bytes)
            .map_err(|e| format!("tensor `{STATE_TENSOR}` is not a resume state: {e}"))?;
        let records = state
            .progress
            .records()
            .map_err(|e| format!("its training log is not a list of epoch records: {e}"))?;
        Ok(SavedRun {
            state,
            records,
            tensors,
        })
    }

    /// Puts the saved weights into `vs` and the moments and step count into `opt`.
    pub fn restore(&self, vs: &nn::VarStore, opt: &mut AdamW) -> Result<(), String> {
        for (name, mut var) in vs.variables() {
            let key = format!("{PARAM}{name}");
            let saved = self
                .tensors
                .get(&key)
                .filter(|t| t.size() == var.size() && t.kind() == var.kind())
                .ok_or_else(|| format!("no tensor `{key}` of shape {:?}", var.size()))?;
            tch::no_grad(|| var.copy_(saved));
        }
        opt.restore(&self.tensors, self.state.optimiser_steps)
            .map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn the_first_differing_key_is_named_with_both_values() {
        let a = json!({"settings": {"epochs": 40, "lr": 1e-3}, "latents": {"dim": 8}});
        let b = json!({"settings": {"epochs": 10, "lr": 1e-3}, "latents": {"dim": 4}});
        assert_eq!(
            first_difference(&a, &b, ""),
            Some(("latents.dim".to_string(), json!(8), json!(4)))
        );
        let c = json!({"settings": {"epochs": 40, "lr": 1e-3, "extra": 1}, "latents": {"dim": 8}});
        assert_eq!(
            first_difference(&a, &c, ""),
            Some(("settings.extra".to_string(), Value::Null, json!(1)))
        );
        assert_eq!(first_difference(&a, &a.clone(), ""), None);
    }

    #[test]
    fn the_best_loss_survives_json_bit_for_bit() {
        let mut p = Progress::start(3, 2);
        p.best_val_loss = 0.1 + 0.2 + 1e-17 * 3.0;
        let back: Progress = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
        assert_eq!(back.best_val_loss.to_bits(), p.best_val_loss.to_bits());
        let fresh: Progress =
            serde_json::from_str(&serde_json::to_string(&Progress::start(1, 1)).unwrap()).unwrap();
        assert_eq!(fresh.best_val_loss, f64::INFINITY);
    }
}
