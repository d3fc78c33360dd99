//! `plannable bench policy`: what proposals cost through openpi's
//! protocol, against openpi's own code where it has a part.
//!
//! - the msgpack-numpy encoding and decoding of one request (a 224x224x3
//!   uint8 image, the 7-d state, the prompt, the noise), in Rust and with
//!   openpi-client's `msgpack_numpy` in the project's Python;
//! - one request/response through `serve-policy`'s server on loopback (the
//!   built-in policy, batch of one), against the same proposal in-process:
//!   the difference is the transport;
//! - proposals per second both ways.
//!
//! Every figure is the median of `repeats` timings.

use crate::predictor::median;
use plannable_openpi::{bind, pack, serve, unpack, Client, ServerLimits};
use plannable_policy::serve::ServedPolicy;
use plannable_policy::wire::{request, ObservationKeys, IMAGE_SIDE};
use plannable_policy::LocalPolicy;
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The measured figures, seconds unless named otherwise.
#[derive(Clone, Debug, Serialize)]
pub struct PolicyBench {
    /// The CPU, from /proc/cpuinfo.
    pub cpu: String,
    /// Timings per figure.
    pub repeats: usize,
    /// Bytes of one packed request.
    pub request_bytes: usize,
    /// Rust: packing one request.
    pub rust_encode_s: f64,
    /// Rust: unpacking one request.
    pub rust_decode_s: f64,
    /// openpi-client's `msgpack_numpy.packb` of the same request.
    pub openpi_encode_s: f64,
    /// openpi-client's `msgpack_numpy.unpackb` of it.
    pub openpi_decode_s: f64,
    /// One proposal in-process (batch of one).
    pub in_process_s: f64,
    /// One request/response through the built-in server on loopback.
    pub websocket_s: f64,
    /// Proposals per second in-process.
    pub in_process_per_s: f64,
    /// Proposals per second through the websocket.
    pub websocket_per_s: f64,
}

/// The CPU's model name.
pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

/// What can stop the benchmark.
#[derive(Debug, thiserror::Error)]
pub enum PolicyBenchError {
    /// The policy failed.
    #[error(transparent)]
    Policy(#[from] plannable_policy::PolicyError),
    /// The proposal failed.
    #[error(transparent)]
    Proposal(#[from] plannable_policy::ProposalError),
    /// The websocket failed.
    #[error(transparent)]
    Client(#[from] plannable_openpi::ClientError),
    /// The server could not listen.
    #[error("cannot listen on loopback")]
    Listen(#[source] std::io::Error),
    /// openpi-client's side failed.
    #[error(
        "openpi-client's msgpack_numpy timing failed (is the project virtualenv set up?): {0}"
    )]
    Reference(String),
}

/// A Python program timing openpi-client's msgpack_numpy on the same request.
const OPENPI_TIMING: &str = r#"
import json, sys, time
import numpy as np
from openpi_client import msgpack_numpy
repeats = int(sys.argv[1])
obs = {"observation/image": np.random.default_rng(0).integers(0, 256, (224, 224, 3), dtype=np.uint8),
       "observation/state": np.zeros(7, np.float32), "prompt": "open the door",
       "noise": np.zeros((int(sys.argv[2]), 4), np.float32)}
enc, dec = [], []
for _ in range(repeats):
    t = time.perf_counter(); b = msgpack_numpy.packb(obs); enc.append(time.perf_counter() - t)
    t = time.perf_counter(); msgpack_numpy.unpackb(b); dec.append(time.perf_counter() - t)
print(json.dumps({"encode": sorted(enc)[len(enc) // 2], "decode": sorted(dec)[len(dec) // 2]}))
"#;

/// Runs the benchmark on the built-in policy in `dir` with `python` (the
/// project's virtualenv interpreter) for openpi-client's side.
pub fn bench_policy(
    dir: &Path,
    python: &Path,
    repeats: usize,
) -> Result<PolicyBench, PolicyBenchError> {
    let local = LocalPolicy::open(dir, tch::Device::Cpu)?;
    let cfg = local.loaded().policy.config.clone();
    let task = cfg.tasks[0].clone();
    let prompt = plannable_policy::instructions::instruction(&task).unwrap_or(&task);
    let state = [0.0, 0.6, 0.2, 1.0, 0.0, 0.6, 0.02];
    let side = IMAGE_SIDE as usize;
    let image: Vec<u8> = (0..side * side * 3).map(|i| (i * 31 % 251) as u8).collect();
    let noise = vec![0.1f32; cfg.chunk_len()];
    let shape = (cfg.horizon, cfg.action_dim);
    let req = request(
        &ObservationKeys::default(),
        Some(image),
        &state,
        prompt,
        Some((&noise, shape)),
    );
    let time = |f: &mut dyn FnMut()| {
        median(
            (0..repeats)
                .map(|_| {
                    let t = Instant::now();
                    f();
                    t.elapsed().as_secs_f64()
                })
                .collect(),
        )
    };
    let packed = pack(&req);
    let rust_encode_s = time(&mut || drop(pack(&req)));
    let rust_decode_s = time(&mut || drop(unpack(&packed).expect("its own bytes")));
    let in_process_s = time(&mut || {
        local
            .sample(&state, &task, std::slice::from_ref(&noise))
            .expect("a trained task");
    });
    let listener = bind("127.0.0.1", 0).map_err(PolicyBenchError::Listen)?;
    let url = format!(
        "ws://{}",
        listener.local_addr().map_err(PolicyBenchError::Listen)?
    );
    let served = ServedPolicy::new(
        LocalPolicy::open(dir, tch::Device::Cpu)?,
        ObservationKeys::default(),
        0,
    );
    std::thread::spawn(move || serve(listener, Arc::new(served), ServerLimits::default()));
    let mut client = Client::connect(&url, Duration::from_secs(30))?;
    let mut failure = None;
    let websocket_s = time(&mut || {
        if let Err(e) = client.infer(&req) {
            failure.get_or_insert(e);
        }
    });
    if let Some(e) = failure {
        return Err(e.into());
    }
    let out = std::process::Command::new(python)
        .args([
            "-c",
            OPENPI_TIMING,
            &repeats.to_string(),
            &cfg.horizon.to_string(),
        ])
        .output()
        .map_err(|e| PolicyBenchError::Reference(e.to_string()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or_default().to_string();
        return Err(PolicyBenchError::Reference(last));
    }
    let reference: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| PolicyBenchError::Reference(e.to_string()))?;
    Ok(PolicyBench {
        cpu: cpu_name(),
        repeats,
        request_bytes: packed.len(),
        rust_encode_s,
        rust_decode_s,
        openpi_encode_s: reference["encode"].as_f64().unwrap_or(f64::NAN),
        openpi_decode_s: reference["decode"].as_f64().unwrap_or(f64::NAN),
        in_process_s,
        websocket_s,
        in_process_per_s: 1.0 / in_process_s,
        websocket_per_s: 1.0 / websocket_s,
    })
}

impl plannable_core::Classify for PolicyBenchError {
    fn is_input_error(&self) -> bool {
        match self {
            PolicyBenchError::Policy(e) => e.is_input_error(),
            PolicyBenchError::Proposal(e) => e.is_input_error(),
            _ => false,
        }
    }
}
