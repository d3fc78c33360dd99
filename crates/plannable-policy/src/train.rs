//! `plannable train-policy`: behaviour cloning of the built-in policy on a
//! collected dataset's expert episodes (all of them: the scripted expert's
//! actions demonstrate the task whether or not success came within the
//! collection's step limit; random-action episodes are left out). Every env step `s` of an
//! episode gives one sample: the state at `s`, the task, and the chunk of
//! the next `horizon` demonstrated actions (past the episode's last action,
//! the last one repeated). Every `validation_every`-th expert episode is held
//! out for the validation loss.

use crate::checkpoint::{check_free, save, PolicyTrainingRecord};
use crate::chunk_policy::{ChunkPolicy, ChunkPolicyConfig};
use crate::error::PolicyError;
use plannable_core::seeding::rng_for;
use plannable_core::InvalidSetting;
use plannable_data::columns::{ACTION_KEY, STATE_KEY};
use plannable_data::lerobot::{ExtraValue, LeRobotDataset};
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::nn::{self, OptimizerConfig};
use tch::{Device, Kind, Tensor};

/// Values per env action of the collected datasets.
const ACTION_DIM: usize = plannable_core::protocol::ACTION_DIM;
/// Values of the protocol's state.
const STATE_DIM: usize = 7;

/// Settings of `train-policy`; the defaults are the command's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyTrainConfig {
    /// Env actions per chunk (pi0's 50).
    pub horizon: usize,
    /// Hidden width of the velocity network.
    pub width: usize,
    /// Hidden layers.
    pub depth: usize,
    /// Sinusoidal time features.
    pub time_features: usize,
    /// Euler steps when sampling (pi0's 10).
    pub flow_steps: usize,
    /// Passes over the training samples.
    pub epochs: usize,
    /// Samples per optimiser step.
    pub batch: usize,
    /// AdamW learning rate.
    pub lr: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Seed of the weights, the batches and the noise.
    pub seed: u64,
    /// Every this-many-th expert episode is held out for validation.
    pub validation_every: usize,
}

impl Default for PolicyTrainConfig {
    fn default() -> Self {
        PolicyTrainConfig {
            horizon: 50,
            width: 512,
            depth: 3,
            time_features: 32,
            flow_steps: 10,
            epochs: 40,
            batch: 256,
            lr: 1e-3,
            weight_decay: 1e-4,
            seed: 0,
            validation_every: 10,
        }
    }
}

impl PolicyTrainConfig {
    /// Checks the settings; the error names the setting.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        for (setting, value) in [
            ("horizon", self.horizon),
            ("width", self.width),
            ("depth", self.depth),
            ("flow_steps", self.flow_steps),
            ("epochs", self.epochs),
            ("batch", self.batch),
            ("validation_every", self.validation_every),
        ] {
            if value == 0 {
                return Err(InvalidSetting::new(setting, "must be at least 1"));
            }
        }
        if self.time_features < 2 || self.time_features % 2 == 1 {
            return Err(InvalidSetting::new(
                "time_features",
                format!("{} must be even and at least 2", self.time_features),
            ));
        }
        if self.lr.is_nan() || self.lr <= 0.0 {
            return Err(InvalidSetting::new(
                "lr",
                format!("{} must be positive", self.lr),
            ));
        }
        Ok(())
    }
}

/// Samples as flat arrays: states `[S, 7]`, task indices `[S]`, chunks
/// `[S, horizon, 4]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Samples {
    /// States, 7 values each.
    pub states: Vec<f32>,
    /// Task indices into the task list.
    pub tasks: Vec<i64>,
    /// Chunks, `horizon × 4` values each.
    pub chunks: Vec<f32>,
}

impl Samples {
    /// The number of samples.
    pub fn len(&self) -> usize {
        self.tasks.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.tasks.is_empty()
    }

    /// Appends every step of one episode (`states` and `actions` of its
    /// env steps) as samples of task `task`.
    fn push_episode(&mut self, states: &[f32], actions: &[f32], task: i64, horizon: usize) {
        let steps = actions.len() / ACTION_DIM;
        for s in 0..steps {
            self.states
                .extend_from_slice(&states[s * STATE_DIM..(s + 1) * STATE_DIM]);
            self.tasks.push(task);
            for k in 0..horizon {
                let a = (s + k).min(steps - 1);
                self.chunks
                    .extend_from_slice(&actions[a * ACTION_DIM..(a + 1) * ACTION_DIM]);
            }
        }
    }
}

/// A dataset's expert demonstrations, split for training.
#[derive(Clone, Debug, PartialEq)]
pub struct Demonstrations {
    /// The tasks, sorted: the policy's one-hot order.
    pub tasks: Vec<String>,
    /// Training samples.
    pub train: Samples,
    /// Validation samples.
    pub validation: Samples,
    /// Expert episodes used.
    pub episodes: usize,
}

/// Reads the expert episodes of `dataset` (every episode where the dataset
/// records no mode) into chunk samples.
pub fn read_demonstrations(
    dataset: &Path,
    horizon: usize,
    validation_every: usize,
) -> Result<Demonstrations, PolicyError> {
    let ds = LeRobotDataset::open(dataset)?;
    let is_expert = |extras: &std::collections::BTreeMap<String, ExtraValue>| {
        let mode = extras.get("plannable/mode").and_then(ExtraValue::as_str);
        mode.is_none_or(|m| m == "expert")
    };
    let task_of = |m: &plannable_data::lerobot::EpisodeMeta| {
        m.extras
            .get("plannable/task")
            .and_then(ExtraValue::as_str)
            .map_or_else(|| m.tasks.join(","), str::to_string)
    };
    let metas: Vec<_> = ds
        .episodes()
        .iter()
        .filter(|m| is_expert(&m.extras) && m.length >= 2)
        .collect();
    let mut tasks: Vec<String> = metas.iter().map(|m| task_of(m)).collect();
    tasks.sort();
    tasks.dedup();
    let mut demos = Demonstrations {
        tasks,
        train: Samples::default(),
        validation: Samples::default(),
        episodes: metas.len(),
    };
    for (i, meta) in metas.iter().enumerate() {
        let episode = ds.read_episode(meta.episode_index)?;
        let column = |name: &'static str, width: usize| {
            episode
                .column(name)
                .filter(|c| c.width() == width)
                .and_then(|c| c.as_f32())
                .ok_or_else(|| PolicyError::MissingColumn {
                    dataset: dataset.to_path_buf(),
                    episode: meta.episode_index,
                    column: name,
                    width,
                })
        };
        let states = column(STATE_KEY, STATE_DIM)?;
        let actions = column(ACTION_KEY, ACTION_DIM)?;
        // The final frame carries no action (zeros): the env steps are all but it.
        let steps = actions.len() / ACTION_DIM - 1;
        let task = demos
            .tasks
            .binary_search(&task_of(meta))
            .expect("the task list holds every episode's task") as i64;
        let split = if (i + 1) % validation_every == 0 {
            &mut demos.validation
        } else {
            &mut demos.train
        };
        split.push_episode(states, &actions[..steps * ACTION_DIM], task, horizon);
    }
    if demos.train.is_empty() {
        return Err(PolicyError::NoDemonstrations {
            dataset: dataset.to_path_buf(),
        });
    }
    Ok(demos)
}

/// Per-dimension mean and std (at least 1e-3) of `[S, 7]` states.
fn state_statistics(states: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let n = (states.len() / STATE_DIM) as f64;
    let mut mean = [0f64; STATE_DIM];
    let mut sq = [0f64; STATE_DIM];
    for s in states.chunks(STATE_DIM) {
        for d in 0..STATE_DIM {
            mean[d] += f64::from(s[d]) / n;
        }
    }
    for s in states.chunks(STATE_DIM) {
        for d in 0..STATE_DIM {
            sq[d] += (f64::from(s[d]) - mean[d]).powi(2) / n;
        }
    }
    (
        mean.iter().map(|&m| m as f32).collect(),
        sq.iter().map(|&v| (v.sqrt() as f32).max(1e-3)).collect(),
    )
}

/// Samples as tensors on `device`.
struct SampleTensors {
    states: Tensor,
    tasks: Tensor,
    chunks: Tensor,
}

impl SampleTensors {
    fn new(s: &Samples, horizon: usize, device: Device) -> SampleTensors {
        let n = s.len() as i64;
        SampleTensors {
            states: Tensor::from_slice(&s.states)
                .view([n, STATE_DIM as i64])
                .to_device(device),
            tasks: Tensor::from_slice(&s.tasks).to_device(device),
            chunks: Tensor::from_slice(&s.chunks)
                .view([n, horizon as i64, ACTION_DIM as i64])
                .to_device(device),
        }
    }

    /// The flow-matching loss on rows `index` with fresh noise and times
    /// `t ~ 0.001 + 0.999 Beta(1.5, 1)` (pi0's time distribution).
    fn loss(&self, policy: &ChunkPolicy, index: &Tensor) -> Tensor {
        let chunks = self.chunks.index_select(0, index);
        let eps = chunks.randn_like();
        let u = Tensor::rand([index.size()[0]], (Kind::Float, chunks.device()));
        let t = u.pow_tensor_scalar(1.0 / 1.5) * 0.999 + 0.001;
        policy.loss(
            &self.states.index_select(0, index),
            &self.tasks.index_select(0, index),
            &chunks,
            &eps,
            &t,
        )
    }
}

/// One epoch's losses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpochLosses {
    /// The epoch (1-based).
    pub epoch: usize,
    /// Mean training loss.
    pub train: f64,
    /// Validation loss (none without validation samples).
    pub validation: Option<f64>,
}

/// Trains a policy on `dataset` into `out` (which must not hold one),
/// calling `on_epoch` after every epoch; returns the training record.
pub fn train_policy(
    dataset: &Path,
    out: &Path,
    cfg: &PolicyTrainConfig,
    device: Device,
    mut on_epoch: impl FnMut(EpochLosses),
) -> Result<PolicyTrainingRecord, PolicyError> {
    cfg.validate()?;
    check_free(out)?;
    let demos = read_demonstrations(dataset, cfg.horizon, cfg.validation_every)?;
    let (state_mean, state_std) = state_statistics(&demos.train.states);
    let config = ChunkPolicyConfig {
        horizon: cfg.horizon,
        action_dim: ACTION_DIM,
        state_dim: STATE_DIM,
        tasks: demos.tasks.clone(),
        width: cfg.width,
        depth: cfg.depth,
        time_features: cfg.time_features,
        flow_steps: cfg.flow_steps,
        state_mean,
        state_std,
    };
    tch::manual_seed(cfg.seed as i64);
    let policy = ChunkPolicy::new(config, device);
    let mut opt = nn::AdamW {
        wd: cfg.weight_decay,
        ..nn::AdamW::default()
    }
    .build(&policy.vs, cfg.lr)?;
    let train = SampleTensors::new(&demos.train, cfg.horizon, device);
    let validation = (!demos.validation.is_empty())
        .then(|| SampleTensors::new(&demos.validation, cfg.horizon, device));
    let mut rng = rng_for(cfg.seed, &["train-policy", "batches"]);
    let mut order: Vec<i64> = (0..demos.train.len() as i64).collect();
    let mut record = PolicyTrainingRecord {
        dataset: dataset
            .canonicalize()
            .unwrap_or_else(|_| dataset.to_path_buf()),
        episodes: demos.episodes,
        train_samples: demos.train.len(),
        validation_samples: demos.validation.len(),
        settings: cfg.clone(),
        train_loss: Vec::new(),
        validation_loss: Vec::new(),
    };
    for epoch in 1..=cfg.epochs {
        order.shuffle(&mut rng);
        let mut total = 0.0;
        for batch in order.chunks(cfg.batch) {
            let index = Tensor::from_slice(batch).to_device(device);
            let loss = train.loss(&policy, &index);
            opt.backward_step(&loss);
            total += loss.double_value(&[]) * batch.len() as f64;
        }
        let train_loss = total / order.len() as f64;
        let validation_loss = validation.as_ref().map(|v| {
            let all = Tensor::arange(v.tasks.size()[0], (Kind::Int64, device));
            tch::no_grad(|| v.loss(&policy, &all)).double_value(&[])
        });
        record.train_loss.push(train_loss);
        record.validation_loss.push(validation_loss);
        on_epoch(EpochLosses {
            epoch,
            train: train_loss,
            validation: validation_loss,
        });
    }
    save(out, &policy, record.clone())?;
    Ok(record)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_step_gives_a_chunk_of_the_next_actions_padded_with_the_last() {
        let mut s = Samples::default();
        let states: Vec<f32> = (0..21).map(|i| i as f32).collect();
        let actions: Vec<f32> = (0..12).map(|i| i as f32).collect(); // 3 steps
        s.push_episode(&states, &actions, 1, 2);
        assert_eq!(s.len(), 3);
        assert_eq!(s.tasks, vec![1, 1, 1]);
        assert_eq!(&s.states[7..14], &states[7..14]);
        let chunk = |i: usize| &s.chunks[i * 8..(i + 1) * 8];
        assert_eq!(chunk(0), &actions[0..8]);
        assert_eq!(chunk(2)[..4], actions[8..12]);
        assert_eq!(
            chunk(2)[4..],
            actions[8..12],
            "past the end the last action repeats"
        );
    }

    #[test]
    fn statistics_are_per_dimension_with_a_floor() {
        let states = [
            [0.0f32, 1.0, 5.0, 0.0, 0.0, 0.0, 0.0],
            [2.0, 1.0, 5.0, 0.0, 0.0, 0.0, 0.0],
        ]
        .concat();
        let (mean, std) = state_statistics(&states);
        assert_eq!(mean[..3], [1.0, 1.0, 5.0]);
        assert_eq!(std[..2], [1.0, 1e-3]);
    }

    #[test]
    fn settings_that_make_no_policy_are_refused_naming_the_setting() {
        let bad = PolicyTrainConfig {
            epochs: 0,
            ..PolicyTrainConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().setting, "epochs");
        let odd = PolicyTrainConfig {
            time_features: 7,
            ..PolicyTrainConfig::default()
        };
        assert_eq!(odd.validate().unwrap_err().setting, "time_features");
        assert!(PolicyTrainConfig::default().validate().is_ok());
    }
}
