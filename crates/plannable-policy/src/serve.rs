//! `plannable serve-policy`: the built-in policy behind openpi's websocket
//! protocol, so that one client drives it here and a real pi0 server on a
//! GPU machine. The request's prompt names the task (through the
//! instruction table); an optional `noise` array (`[horizon, 4]` float32,
//! announced as `noise_shape` in the metadata) fixes the proposal's draw,
//! otherwise the server draws from its own seeded stream. Inference is
//! serialised; connections are served each in its own thread, so a
//! waiting client keeps answering keepalive pings.

use crate::checkpoint::POLICY_KIND;
use crate::instructions::{instruction, task_of};
use crate::proposals::LocalPolicy;
use crate::wire::{float_array, ObservationKeys, ACTIONS_KEY, NOISE_KEY};
use plannable_core::seeding::rng_for;
use plannable_openpi::msgpack_numpy::{map_get, NdArray};
use plannable_openpi::server::Policy;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rmpv::Value;
use std::sync::Mutex;
use std::time::Instant;

/// The built-in policy as an openpi server's policy.
pub struct ServedPolicy {
    inner: Mutex<(LocalPolicy, ChaCha8Rng)>,
    keys: ObservationKeys,
    metadata: Value,
}

impl ServedPolicy {
    /// Serves `policy`, reading requests under `keys`; the server's own
    /// noise stream starts from `seed`.
    pub fn new(policy: LocalPolicy, keys: ObservationKeys, seed: u64) -> ServedPolicy {
        let loaded = policy.loaded();
        let cfg = &loaded.policy.config;
        let tasks: Vec<Value> = cfg.tasks.iter().map(|t| Value::from(t.as_str())).collect();
        let prompts: Vec<Value> = cfg
            .tasks
            .iter()
            .filter_map(|t| instruction(t))
            .map(Value::from)
            .collect();
        let metadata = Value::Map(vec![
            (Value::from("policy"), Value::from(POLICY_KIND)),
            (
                Value::from("weights_sha256"),
                Value::from(loaded.weights_sha256.as_str()),
            ),
            (Value::from("action_horizon"), Value::from(cfg.horizon)),
            (Value::from("action_dim"), Value::from(cfg.action_dim)),
            (
                Value::from("noise_shape"),
                Value::Array(vec![Value::from(cfg.horizon), Value::from(cfg.action_dim)]),
            ),
            (Value::from("tasks"), Value::Array(tasks)),
            (Value::from("prompts"), Value::Array(prompts)),
        ]);
        ServedPolicy {
            inner: Mutex::new((policy, rng_for(seed, &["serve-policy", "noise"]))),
            keys,
            metadata,
        }
    }
}

impl Policy for ServedPolicy {
    fn metadata(&self) -> Value {
        self.metadata.clone()
    }

    fn infer(&self, obs: Value) -> Result<Value, String> {
        if !obs.is_map() {
            return Err("expected the observation as a msgpack map".into());
        }
        let keys = &self.keys;
        let state = float_array(&obs, &keys.state, &[7])?
            .ok_or_else(|| format!("expected `{}`: 7 float32 values", keys.state))?;
        let prompt = map_get(&obs, &keys.prompt)
            .and_then(Value::as_str)
            .ok_or_else(|| format!("expected `{}`: the task's instruction", keys.prompt))?;
        let mut inner = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        let (policy, rng) = &mut *inner;
        let cfg = &policy.loaded().policy.config;
        let (h, d) = (cfg.horizon, cfg.action_dim);
        let task = task_of(prompt)
            .filter(|t| cfg.task_index(t).is_some())
            .ok_or_else(|| {
                format!(
                    "prompt {prompt:?} is not the instruction of a task this policy was trained on ({})",
                    cfg.tasks.join(", ")
                )
            })?;
        let noise = match float_array(&obs, NOISE_KEY, &[h, d])? {
            Some(noise) => noise,
            None => (0..h * d)
                .map(|_| StandardNormal.sample(&mut *rng))
                .collect(),
        };
        let start = Instant::now();
        let state: [f32; 7] = state.try_into().expect("7 values");
        let chunk = policy
            .sample(&state, task, &[noise])
            .map_err(|e| e.to_string())?
            .remove(0);
        let infer_ms = start.elapsed().as_secs_f64() * 1e3;
        let actions = NdArray::from_f32(vec![h, d], &chunk).expect("a chunk of its shape");
        Ok(Value::Map(vec![
            (Value::from(ACTIONS_KEY), actions.to_value()),
            (
                Value::from("policy_timing"),
                Value::Map(vec![(Value::from("infer_ms"), Value::F64(infer_ms))]),
            ),
        ]))
    }
}
