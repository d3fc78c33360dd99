//! The built-in proposal policy: a small stochastic action-chunk policy with
//! a flow-matching head, trained by behaviour cloning as pi0's action expert
//! is (Black et al. 2024, section IV): it is **not** a VLA (no vision-language
//! backbone, no language model); it sees the 7-d state and the task's
//! identity.
//!
//! A network `v(x, t | state, task)` predicts the velocity that carries a
//! noisy chunk `x_t = t·ε + (1 − t)·a` (`t = 1` is pure noise `ε`, `t = 0`
//! the demonstrated chunk `a`) towards the data; its target is `ε − a`.
//! Sampling integrates `dx/dt = v` with `flow_steps` Euler steps from
//! `t = 1` to `t = 0`, starting from the given noise, so a draw is a
//! deterministic function of its noise (pi0's `sample_actions`): independent
//! noise gives different proposals, and scaling the noise (the temperature)
//! widens or narrows them.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

/// The shape of a built-in policy and the statistics it normalises its state with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChunkPolicyConfig {
    /// Env actions per chunk (pi0's action horizon: 50).
    pub horizon: usize,
    /// Values per env action (4 in Meta-World).
    pub action_dim: usize,
    /// Values of the state input (the protocol's 7-d state).
    pub state_dim: usize,
    /// The tasks it was trained on: the order of its task one-hot input.
    pub tasks: Vec<String>,
    /// Hidden width of the velocity network.
    pub width: usize,
    /// Hidden layers of the velocity network.
    pub depth: usize,
    /// Sinusoidal features of the flow time `t`.
    pub time_features: usize,
    /// Euler steps from noise to a chunk.
    pub flow_steps: usize,
    /// Per-dimension mean of the training states.
    pub state_mean: Vec<f32>,
    /// Per-dimension std of the training states (at least 1e-3).
    pub state_std: Vec<f32>,
}

impl ChunkPolicyConfig {
    /// Values of one chunk, `horizon × action_dim`.
    pub fn chunk_len(&self) -> usize {
        self.horizon * self.action_dim
    }

    fn input_len(&self) -> usize {
        self.state_dim + self.tasks.len() + self.chunk_len() + self.time_features
    }

    /// The index of `task` in the one-hot input, if it was trained on it.
    pub fn task_index(&self, task: &str) -> Option<usize> {
        self.tasks.iter().position(|t| t == task)
    }
}

/// A built-in policy: its settings and the velocity network's variables.
pub struct ChunkPolicy {
    /// The settings.
    pub config: ChunkPolicyConfig,
    /// The variables (`net.N.weight` / `net.N.bias`).
    pub vs: nn::VarStore,
    net: nn::Sequential,
}

impl ChunkPolicy {
    /// A freshly initialised policy (tch's global generator draws the
    /// weights: seed it first with `tch::manual_seed`).
    pub fn new(config: ChunkPolicyConfig, device: Device) -> ChunkPolicy {
        let vs = nn::VarStore::new(device);
        let root = vs.root() / "net";
        let mut net = nn::seq();
        let mut width_in = config.input_len() as i64;
        for i in 0..config.depth {
            let layer = nn::linear(&root / i, width_in, config.width as i64, Default::default());
            net = net.add(layer).add_fn(|x| x.silu());
            width_in = config.width as i64;
        }
        let out = nn::linear(
            &root / config.depth,
            width_in,
            config.chunk_len() as i64,
            Default::default(),
        );
        net = net.add(out);
        ChunkPolicy { config, vs, net }
    }

    /// The device of the variables.
    pub fn device(&self) -> Device {
        self.vs.device()
    }

    /// `(state − mean) / std` of raw states `[B, state_dim]`.
    fn normalise(&self, states: &Tensor) -> Tensor {
        let c = &self.config;
        let mean = Tensor::from_slice(&c.state_mean).to_device(self.device());
        let std = Tensor::from_slice(&c.state_std).to_device(self.device());
        (states - mean) / std
    }

    /// Sinusoidal features of flow times `t` `[B]`: sin and cos at periods
    /// spaced geometrically from 4e-3 to 4 (pi0's `posemb_sincos` range).
    fn time_features(&self, t: &Tensor) -> Tensor {
        let half = (self.config.time_features / 2) as i64;
        let fraction = Tensor::linspace(0.0, 1.0, half, (Kind::Float, self.device()));
        let period = (fraction * (4.0f64 / 4e-3).ln()).exp() * 4e-3;
        let angle = t.unsqueeze(1) * (2.0 * PI) / period.unsqueeze(0);
        Tensor::cat(&[angle.sin(), angle.cos()], 1)
    }

    /// The velocity `v(x, t | state, task)`: states `[B, state_dim]` (raw),
    /// task indices `[B]` (int64), noisy chunks `[B, horizon, action_dim]`,
    /// times `[B]`; returns `[B, horizon, action_dim]`.
    pub fn velocity(&self, states: &Tensor, tasks: &Tensor, x: &Tensor, t: &Tensor) -> Tensor {
        let b = x.size()[0];
        let c = &self.config;
        let one_hot = tasks.one_hot(c.tasks.len() as i64).to_kind(Kind::Float);
        let input = Tensor::cat(
            &[
                self.normalise(states),
                one_hot,
                x.reshape([b, -1]),
                self.time_features(t),
            ],
            1,
        );
        self.net
            .forward(&input)
            .view([b, c.horizon as i64, c.action_dim as i64])
    }

    /// The flow-matching loss of demonstrated chunks `[B, horizon,
    /// action_dim]` with noise `eps` of the same shape at times `t` `[B]`:
    /// the mean squared error of the predicted velocity against `ε − a`.
    pub fn loss(
        &self,
        states: &Tensor,
        tasks: &Tensor,
        chunks: &Tensor,
        eps: &Tensor,
        t: &Tensor,
    ) -> Tensor {
        let tt = t.view([-1, 1, 1]);
        let x_t = &tt * eps + (1.0 - &tt) * chunks;
        let target = eps - chunks;
        (self.velocity(states, tasks, &x_t, t) - target)
            .square()
            .mean(Kind::Float)
    }

    /// Integrates `noise` `[N, horizon, action_dim]` from `t = 1` to `t = 0`
    /// for one state (7 values) and task; returns the chunks clipped to the
    /// action range [-1, 1].
    pub fn sample(&self, state: &[f32], task: usize, noise: &Tensor) -> Tensor {
        let n = noise.size()[0];
        let dev = self.device();
        let states = Tensor::from_slice(state)
            .to_device(dev)
            .view([1, -1])
            .expand([n, -1], false);
        let tasks = Tensor::full([n], task as i64, (Kind::Int64, dev));
        let steps = self.config.flow_steps.max(1);
        let dt = 1.0 / steps as f64;
        tch::no_grad(|| {
            let mut x = noise.to_device(dev).to_kind(Kind::Float);
            for i in 0..steps {
                let t = Tensor::full([n], 1.0 - i as f64 * dt, (Kind::Float, dev));
                x = &x - self.velocity(&states, &tasks, &x, &t) * dt;
            }
            x.clamp(-1.0, 1.0)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn tiny_config() -> ChunkPolicyConfig {
        ChunkPolicyConfig {
            horizon: 6,
            action_dim: 4,
            state_dim: 7,
            tasks: vec!["reach".into(), "push".into()],
            width: 32,
            depth: 2,
            time_features: 8,
            flow_steps: 4,
            state_mean: vec![0.0; 7],
            state_std: vec![1.0; 7],
        }
    }

    #[test]
    fn a_draw_is_a_function_of_its_noise_and_the_noise_matters() {
        tch::manual_seed(0);
        let policy = ChunkPolicy::new(tiny_config(), Device::Cpu);
        let noise = Tensor::randn([3, 6, 4], (Kind::Float, Device::Cpu));
        let state = [0.1f32; 7];
        let a = policy.sample(&state, 1, &noise);
        let b = policy.sample(&state, 1, &noise);
        assert_eq!(a.size(), vec![3, 6, 4]);
        assert!(a.equal(&b), "same noise, same chunks");
        let spread = (a.get(0) - a.get(1)).abs().max().double_value(&[]);
        assert!(spread > 1e-4, "independent noise gives different chunks");
        assert!(a.abs().max().double_value(&[]) <= 1.0);
        let other_task = policy.sample(&state, 0, &noise);
        assert!(!a.equal(&other_task), "the task input reaches the output");
    }

    #[test]
    fn training_on_one_chunk_makes_every_draw_that_chunk() {
        // One state, one demonstrated chunk: a trained velocity field carries
        // any noise to it, the check that loss, targets and the Euler
        // direction agree (an inverted sign diverges instead).
        tch::manual_seed(1);
        let mut cfg = tiny_config();
        cfg.flow_steps = 10;
        cfg.width = 64;
        let policy = ChunkPolicy::new(cfg, Device::Cpu);
        let mut opt = nn::OptimizerConfig::build(nn::Adam::default(), &policy.vs, 3e-3).unwrap();
        let chunk = Tensor::linspace(-0.8, 0.8, 24, (Kind::Float, Device::Cpu)).view([1, 6, 4]);
        let state = Tensor::zeros([64, 7], (Kind::Float, Device::Cpu));
        let tasks = Tensor::zeros([64], (Kind::Int64, Device::Cpu));
        let chunks = chunk.expand([64, 6, 4], false);
        for _ in 0..1500 {
            let eps = Tensor::randn([64, 6, 4], (Kind::Float, Device::Cpu));
            let t = Tensor::rand([64], (Kind::Float, Device::Cpu));
            let loss = policy.loss(&state, &tasks, &chunks, &eps, &t);
            opt.backward_step(&loss);
        }
        let noise = Tensor::randn([8, 6, 4], (Kind::Float, Device::Cpu));
        let drawn = policy.sample(&[0.0; 7], 0, &noise);
        let err = (drawn - chunk).abs().mean(Kind::Float).double_value(&[]);
        assert!(
            err < 0.1,
            "draws end {err} on average from the only demonstration"
        );
    }
}
