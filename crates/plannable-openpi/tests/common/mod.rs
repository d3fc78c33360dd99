//! Shared by the integration tests: a tiny deterministic policy and a
//! server on an ephemeral loopback port.

#![allow(dead_code)]

use std::sync::Arc;
use std::time::Duration;

use plannable_openpi::{bind, map_get, serve, NdArray, NpScalar, Policy, ServerLimits};
use rmpv::Value;

/// The actions both test policies (this one and `openpi_peer.py`'s) return
/// for `state`: 3 rows, row i = (i + 1) * state + 0.5.
pub fn expected_actions(state: &[f32]) -> Vec<f32> {
    (0..3)
        .flat_map(|i| state.iter().map(move |s| (i as f32 + 1.0) * s + 0.5))
        .collect()
}

/// A map with string keys.
pub fn map(entries: Vec<(&str, Value)>) -> Value {
    Value::Map(
        entries
            .into_iter()
            .map(|(k, v)| (Value::from(k), v))
            .collect(),
    )
}

/// An observation holding `state` as `<f4` and `prompt`.
pub fn observation(state: &[f32], prompt: &str) -> Value {
    map(vec![
        (
            "observation/state",
            NdArray::from_f32(vec![state.len()], state)
                .unwrap()
                .to_value(),
        ),
        ("prompt", Value::from(prompt)),
    ])
}

/// The `actions` of a reply, checked to be a `[3, n]` array, as f32.
pub fn actions_of(reply: &Value) -> (NdArray, Vec<f32>) {
    let array = NdArray::from_value(map_get(reply, "actions").expect("the reply has no actions"))
        .expect("actions is not an ndarray")
        .expect("actions is a malformed ndarray");
    let values = array.to_f32().unwrap();
    (array, values)
}

/// The metadata of [`TestPolicy`].
pub fn test_metadata() -> Value {
    map(vec![
        ("peer", Value::from("plannable-openpi")),
        ("action_horizon", Value::from(3)),
        (
            "reset_pose",
            NdArray::from_f32(vec![3], &[0.0, -1.5, 1.5])
                .unwrap()
                .to_value(),
        ),
    ])
}

/// Returns [`expected_actions`] of `observation/state`; a request with a
/// `fail` key gets `Err`, one with `panic` panics, and every request first
/// sleeps `delay` (or `slow_delay` when it has a `slow` key).
#[derive(Debug, Default)]
pub struct TestPolicy {
    pub delay: Duration,
    pub slow_delay: Duration,
}

/// The error message of [`TestPolicy`] for a `fail` request.
pub const FAIL_MESSAGE: &str = "the test policy was asked to fail";

impl Policy for TestPolicy {
    fn metadata(&self) -> Value {
        test_metadata()
    }

    fn infer(&self, obs: Value) -> Result<Value, String> {
        if map_get(&obs, "fail").is_some() {
            return Err(FAIL_MESSAGE.to_string());
        }
        if map_get(&obs, "panic").is_some() {
            panic!("the test policy was asked to panic");
        }
        let delay = if map_get(&obs, "slow").is_some() {
            self.slow_delay
        } else {
            self.delay
        };
        std::thread::sleep(delay);
        let state = map_get(&obs, "observation/state")
            .and_then(NdArray::from_value)
            .ok_or("the request has no observation/state array")?
            .map_err(|e| e.to_string())?
            .to_f32()
            .map_err(|e| e.to_string())?;
        let actions = NdArray::from_f32(vec![3, state.len()], &expected_actions(&state)).unwrap();
        let mut reply = vec![
            ("actions", actions.to_value()),
            (
                "flag",
                NpScalar {
                    dtype: "|b1".into(),
                    value: Value::Boolean(true),
                }
                .to_value(),
            ),
        ];
        if let Some(prompt) = map_get(&obs, "prompt") {
            reply.push(("prompt", prompt.clone()));
        }
        if let Some(image) = map_get(&obs, "observation/image") {
            let image = NdArray::from_value(image)
                .unwrap()
                .map_err(|e| e.to_string())?;
            let sum: u64 = image
                .to_u8()
                .map_err(|e| e.to_string())?
                .iter()
                .map(|&b| b as u64)
                .sum();
            reply.push(("image_sum", Value::from(sum)));
        }
        Ok(map(reply))
    }
}

/// Serves `policy` on an ephemeral loopback port in a background thread;
/// returns its `ws://127.0.0.1:PORT` URL.
pub fn start_server(policy: TestPolicy, limits: ServerLimits) -> String {
    let listener = bind("127.0.0.1", 0).unwrap();
    let port = listener.local_addr().unwrap().port();
    std::thread::spawn(move || serve(listener, Arc::new(policy), limits));
    format!("ws://127.0.0.1:{port}")
}

/// A loopback port nothing listens on (bound, then released).
pub fn free_port() -> u16 {
    let listener = bind("127.0.0.1", 0).unwrap();
    listener.local_addr().unwrap().port()
}
