//! Timing the predictor (DESIGN, "Performance model"): its share of one CEM
//! decision (`iterations` cached rollouts of `candidates` x `K` blocks from a
//! shared history, with FLOPs counted analytically so the achieved rate can
//! be set against the machine's peak), and one training step (recursive
//! rollout, backward pass and AdamW update of a micro-batch). The comparison
//! with the same model in PyTorch eager is [`crate::predictor_reference`].

use std::time::Instant;

use serde::Serialize;
use tch::{Device, Kind, Tensor};

use plannable_model::adamw::AdamW;
use plannable_model::train::window_losses;
use plannable_model::windows::WindowBatch;
use plannable_model::{Checkpoint, Predictor, PredictorConfig, TrainConfig};

/// The timing of one CEM decision's predictor work.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DecisionTiming {
    /// Latent width `D`.
    pub latent_dim: usize,
    /// Visual tokens per state `N`.
    pub tokens_per_state: usize,
    /// History states `H` the rollouts start from.
    pub history: usize,
    /// Rollout horizon `K`.
    pub horizon: usize,
    /// Candidates per iteration.
    pub candidates: usize,
    /// CEM iterations per decision.
    pub iterations: usize,
    /// libtorch's intra-op threads during the measurement.
    pub threads: i32,
    /// Median wall time of one decision, milliseconds.
    pub ms: f64,
    /// Analytic FLOPs of one decision ([`rollout_flops`] x iterations).
    pub flops: f64,
    /// Achieved rate, `flops / time`, in GFLOP/s.
    pub gflop_per_s: f64,
}

/// Analytic forward FLOPs of one [`Predictor::rollout`] from `history`
/// states over `horizon` steps for `candidates` candidates (batch-1 history).
///
/// Counts every matrix product as `2 m n k`: the input projections, per block
/// the QKV, output and MLP projections (`(8 + 4 mlp_ratio) W^2` per token)
/// and attention (`4 W` per query-key pair: scores and weighted values), and
/// the readout head. LayerNorm, softmax, GELU and the rotary rotation are
/// elementwise and left out.
pub fn rollout_flops(
    cfg: &PredictorConfig,
    history: usize,
    horizon: usize,
    candidates: usize,
) -> f64 {
    let (w, d, a) = (
        cfg.width as f64,
        cfg.latent_dim as f64,
        cfg.action_dim as f64,
    );
    let n = cfg.tokens_per_state as f64;
    let per_step = n + 1.0;
    let dense = (8.0 + 4.0 * cfg.mlp_ratio as f64) * w * w;
    let depth = cfg.depth as f64;
    // One step of `batch` token groups at trajectory position `position`.
    let step = |batch: f64, position: usize, readout: bool| {
        let key_steps = (position.min(cfg.history - 1) + 1) as f64;
        let inputs = 2.0 * (n * d + a) * w;
        let blocks = depth * (per_step * dense + per_step * 4.0 * w * key_steps * per_step);
        let head = if readout { 2.0 * n * w * d } else { 0.0 };
        batch * (inputs + blocks + head)
    };
    let prefill: f64 = (0..history.saturating_sub(1))
        .map(|s| step(1.0, s, false))
        .sum();
    let imagined: f64 = (0..horizon)
        .map(|j| step(candidates as f64, history - 1 + j, true))
        .sum();
    prefill + imagined
}

/// The median of `times` (the upper one of an even count); NaN when empty.
pub fn median(mut times: Vec<f64>) -> f64 {
    times.sort_by(f64::total_cmp);
    times.get(times.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The medians of `repeats` timings of `a` and of `b` (each returns its
/// own time), taken in turn (`a`, `b`, `a`, ...) so that a change of the
/// machine's speed falls on both alike.
pub fn medians_taking_turns(
    repeats: usize,
    mut a: impl FnMut() -> f64,
    mut b: impl FnMut() -> f64,
) -> (f64, f64) {
    let (mut first, mut second) = (Vec::new(), Vec::new());
    for _ in 0..repeats {
        first.push(a());
        second.push(b());
    }
    (median(first), median(second))
}

/// Wall seconds of one call of `f`.
fn seconds_of(f: impl FnOnce()) -> f64 {
    let start = Instant::now();
    f();
    start.elapsed().as_secs_f64()
}

/// Waits for the device's queued work (a no-op on the CPU).
fn synchronise(device: Device) {
    if let Device::Cuda(index) = device {
        tch::Cuda::synchronize(index as i64);
    }
}

/// One CEM decision's predictor work, ready to be timed again and again:
/// `iterations` rollouts of `candidates` random `horizon`-block sequences
/// from one random history of `history` states, without gradients.
#[derive(Debug)]
pub struct DecisionCase<'a> {
    predictor: &'a Predictor,
    history_latents: Tensor,
    history_actions: Tensor,
    plans: Tensor,
    iterations: usize,
}

impl<'a> DecisionCase<'a> {
    /// Draws the case's random inputs on the predictor's device.
    pub fn new(
        predictor: &'a Predictor,
        history: usize,
        horizon: usize,
        candidates: usize,
        iterations: usize,
    ) -> DecisionCase<'a> {
        let cfg = predictor.config();
        let options = (Kind::Float, predictor.device());
        let (n, d, a) = (
            cfg.tokens_per_state as i64,
            cfg.latent_dim as i64,
            cfg.action_dim as i64,
        );
        let h = history as i64;
        DecisionCase {
            predictor,
            history_latents: Tensor::randn([1, h, n, d], options),
            history_actions: Tensor::randn([1, h - 1, a], options),
            plans: Tensor::randn([candidates as i64, horizon as i64, a], options).clamp(-1.0, 1.0),
            iterations,
        }
    }

    /// One rollout of the candidates (a warm-up).
    pub fn imagine(&self) {
        tch::no_grad(|| {
            let imagined =
                self.predictor
                    .rollout(&self.history_latents, &self.history_actions, &self.plans);
            // Reading a value back waits for the device to finish.
            imagined.mean(Kind::Float).double_value(&[]);
        });
    }

    /// Wall seconds of one decision.
    pub fn time(&self) -> f64 {
        seconds_of(|| (0..self.iterations).for_each(|_| self.imagine()))
    }
}

/// Times one CEM decision's predictor work ([`DecisionCase`]) on the
/// predictor's device: one warm-up rollout, then the median of `repeats`
/// decisions. Threads are libtorch's as set (`tch::set_num_threads`).
pub fn time_decision(
    predictor: &Predictor,
    history: usize,
    horizon: usize,
    candidates: usize,
    iterations: usize,
    repeats: usize,
) -> DecisionTiming {
    let cfg = predictor.config();
    let case = DecisionCase::new(predictor, history, horizon, candidates, iterations);
    case.imagine();
    let seconds = median((0..repeats.max(1)).map(|_| case.time()).collect());
    let flops = iterations as f64 * rollout_flops(cfg, history, horizon, candidates);
    DecisionTiming {
        latent_dim: cfg.latent_dim,
        tokens_per_state: cfg.tokens_per_state,
        history,
        horizon,
        candidates,
        iterations,
        threads: tch::get_num_threads(),
        ms: seconds * 1e3,
        flops,
        gflop_per_s: flops / seconds / 1e9,
    }
}

/// The timing of one training step.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrainStepTiming {
    /// Latent width `D`.
    pub latent_dim: usize,
    /// Visual tokens per state `N`.
    pub tokens_per_state: usize,
    /// Windows per step.
    pub micro_batch: usize,
    /// Recursive rollout steps per window.
    pub h_train: usize,
    /// libtorch's intra-op threads during the measurement.
    pub threads: i32,
    /// Median wall time of one step, milliseconds.
    pub ms: f64,
    /// Training windows per second.
    pub samples_per_s: f64,
}

/// A training step as [`plannable_model::train`] takes it, ready to be timed
/// again and again: the recursive rollout of a random micro-batch of
/// windows, the loss, the backward pass and an AdamW update with the
/// protocol's hyper-parameters. Every step changes the weights.
#[derive(Debug)]
pub struct TrainStepCase<'a> {
    checkpoint: &'a Checkpoint,
    opt: AdamW,
    lr: f64,
    batch: WindowBatch,
}

impl<'a> TrainStepCase<'a> {
    /// Draws a random micro-batch of `micro_batch` windows (history
    /// `history` states, `h_train` steps) on the checkpoint's device.
    pub fn new(
        checkpoint: &'a Checkpoint,
        history: usize,
        h_train: usize,
        micro_batch: usize,
    ) -> TrainStepCase<'a> {
        let cfg = checkpoint.predictor.config();
        let options = (Kind::Float, checkpoint.predictor.device());
        let (b, h, k) = (micro_batch as i64, history as i64, h_train as i64);
        let (n, d, a) = (
            cfg.tokens_per_state as i64,
            cfg.latent_dim as i64,
            cfg.action_dim as i64,
        );
        let train_cfg = TrainConfig::default();
        TrainStepCase {
            checkpoint,
            opt: AdamW::new(&checkpoint.vs, train_cfg.adamw()),
            lr: train_cfg.lr,
            batch: WindowBatch {
                history_latents: Tensor::randn([b, h, n, d], options),
                history_actions: Tensor::randn([b, h - 1, a], options),
                future_actions: Tensor::randn([b, k, a], options).clamp(-1.0, 1.0),
                targets: Tensor::randn([b, k, n, d], options),
            },
        }
    }

    /// One training step.
    pub fn step(&mut self) {
        let b = &self.batch;
        self.opt.zero_grad();
        let (predicted, tape) = self.checkpoint.predictor.rollout_for_training(
            &b.history_latents,
            &b.history_actions,
            &b.future_actions,
        );
        tape.backward(&window_losses(&predicted, &b.targets).mean(None));
        self.opt.step(self.lr);
        synchronise(self.checkpoint.predictor.device());
    }

    /// Wall seconds of one step.
    pub fn time(&mut self) -> f64 {
        seconds_of(|| self.step())
    }
}

/// Times training steps of `checkpoint` ([`TrainStepCase`]): one warm-up
/// step, then the median of `repeats`. The weights change.
pub fn time_train_step(
    checkpoint: &Checkpoint,
    history: usize,
    h_train: usize,
    micro_batch: usize,
    repeats: usize,
) -> TrainStepTiming {
    let cfg = checkpoint.predictor.config();
    let mut case = TrainStepCase::new(checkpoint, history, h_train, micro_batch);
    case.step();
    let seconds = median((0..repeats.max(1)).map(|_| case.time()).collect());
    TrainStepTiming {
        latent_dim: cfg.latent_dim,
        tokens_per_state: cfg.tokens_per_state,
        micro_batch,
        h_train,
        threads: tch::get_num_threads(),
        ms: seconds * 1e3,
        samples_per_s: micro_batch as f64 / seconds,
    }
}
