//! The encoder benchmark (`plannable bench encoder`): seconds per `encode`
//! call of a Rust encoder (in fp32 and/or bf16), and of its PyTorch
//! reference run by `python -m plannable_tools.bench_encoder` on the same
//! weights (fp32, and bf16 autocast), the two sides taking turns.

use plannable_encoders::python_tools::PythonTools;
use plannable_encoders::{EncodeError, Encoder, FRAME_SIZE, HISTORY_FRAMES};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;
use tch::{Device, Kind, Tensor};

/// The Python module of the reference side (in `plannable_tools`).
const MODULE: &str = "bench_encoder";
/// Its exit status when a reference package is missing (`MISSING_PACKAGES_EXIT`).
const MISSING_PACKAGES_EXIT: i32 = 3;

/// What can stop the benchmark's Python side.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The interpreter could not be started.
    #[error("cannot run {python}")]
    Spawn {
        /// The interpreter.
        python: std::path::PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The Python side failed.
    #[error("python -m plannable_tools.{module} {step} failed ({status}):\n{stderr}")]
    Failed {
        /// The module (`bench_encoder`, `bench_decode`).
        module: &'static str,
        /// `prepare` or `time`.
        step: &'static str,
        /// Its exit status.
        status: String,
        /// Its standard error.
        stderr: String,
    },
    /// The reference side's Python packages are missing (the sentence
    /// names them and the command that installs them).
    #[error("{0}")]
    MissingPackages(String),
    /// Its output was not the JSON line expected.
    #[error("python -m plannable_tools.{0} printed no result line: {1}")]
    Output(&'static str, String),
}

impl plannable_core::Classify for BenchError {
    /// Missing reference packages are the user's to install; the
    /// reference side failing otherwise is a runtime failure.
    fn is_input_error(&self) -> bool {
        matches!(self, BenchError::MissingPackages(_))
    }
}

/// One precision's calls of the reference.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ReferenceRun {
    /// Seconds per call: preprocessing and model.
    pub seconds: Vec<f64>,
    /// Seconds per call: the model alone.
    pub model_seconds: Vec<f64>,
}

/// The reference's timing, as `plannable_tools.bench_encoder time` prints it.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ReferenceTiming {
    /// Timed.
    Timed {
        /// The implementation, e.g. `transformers 5.27.1 VJEPA2Model (attention: sdpa)`.
        reference: String,
        /// The torch version.
        torch: String,
        /// torch's intra-op threads.
        threads: i64,
        /// Per precision (`fp32`; `bf16`: the fp32 model under
        /// `torch.autocast(dtype=torch.bfloat16)`), its calls.
        runs: std::collections::BTreeMap<String, ReferenceRun>,
    },
    /// No reference, and why.
    Unavailable {
        /// The reason.
        unavailable: String,
    },
}

/// Seeded random `uint8 [batch, 16, 256, 256, 3]` histories on `device`.
fn random_histories(batch: i64, device: Device) -> Tensor {
    tch::manual_seed(0);
    let (h, s) = (HISTORY_FRAMES as i64, FRAME_SIZE as i64);
    Tensor::randint(256, [batch, h, s, s, 3], (Kind::Uint8, device))
}

/// Seconds of each of `repeats` `encode` calls on `batch` random histories,
/// after one warm-up call (CUDA work is waited for before the clock stops).
pub fn time_encode(
    encoder: &dyn Encoder,
    batch: usize,
    repeats: usize,
    device: Device,
) -> Result<Vec<f64>, EncodeError> {
    let histories = random_histories(batch as i64, device);
    let mut seconds = Vec::with_capacity(repeats);
    for i in 0..=repeats {
        let start = Instant::now();
        let tokens = tch::no_grad(|| encoder.encode(&histories))?;
        if let Device::Cuda(index) = device {
            tch::Cuda::synchronize(index as i64);
        }
        drop(tokens);
        if i > 0 {
            seconds.push(start.elapsed().as_secs_f64());
        }
    }
    Ok(seconds)
}

fn run(tools: &PythonTools, step: &'static str, args: &[&str]) -> Result<String, BenchError> {
    run_module(tools, MODULE, step, args)
}

/// Runs `python -m plannable_tools.{module} {step} ARGS` and returns its
/// stdout; a missing reference package (exit [`MISSING_PACKAGES_EXIT`]) is
/// its one sentence.
pub(crate) fn run_module(
    tools: &PythonTools,
    module: &'static str,
    step: &'static str,
    args: &[&str],
) -> Result<String, BenchError> {
    let output = tools
        .module(module)
        .arg(step)
        .args(args)
        .output()
        .map_err(|source| BenchError::Spawn {
            python: tools.python.clone(),
            source,
        })?;
    let stderr = String::from_utf8_lossy(&output.stderr);
    if output.status.code() == Some(MISSING_PACKAGES_EXIT) {
        let sentence = stderr.trim().lines().last().unwrap_or_default();
        return Err(BenchError::MissingPackages(sentence.to_string()));
    }
    if !output.status.success() {
        return Err(BenchError::Failed {
            module,
            step,
            status: output.status.to_string(),
            stderr: stderr.trim().to_string(),
        });
    }
    Ok(String::from_utf8_lossy(&output.stdout).to_string())
}

/// Writes random weights with `encoder`'s released ViT-L configuration into
/// `out` (loadable by [`plannable_encoders::zoo::load`]; not pretrained).
pub fn prepare_random_weights(
    tools: &PythonTools,
    encoder: &str,
    out: &Path,
) -> Result<(), BenchError> {
    let out = out.to_string_lossy();
    run(tools, "prepare", &["--encoder", encoder, "--out", &out]).map(|_| ())
}

/// Times the reference implementation of `encoder` on `weights` (`device`
/// as `cpu`, `cuda` or `cuda:N`) in each of `precisions` (`fp32`, `bf16`:
/// autocast), call by call in turn.
pub fn time_reference(
    tools: &PythonTools,
    encoder: &str,
    weights: Option<&Path>,
    batch: usize,
    repeats: usize,
    device: &str,
    precisions: &[&str],
) -> Result<ReferenceTiming, BenchError> {
    let (batch, repeats) = (batch.to_string(), repeats.to_string());
    let precisions = precisions.join(",");
    let mut args = vec![
        "--encoder",
        encoder,
        "--batch",
        &batch,
        "--repeats",
        &repeats,
        "--device",
        device,
        "--precision",
        &precisions,
    ];
    let weights = weights.map(|w| w.to_string_lossy().to_string());
    if let Some(w) = &weights {
        args.extend(["--weights", w]);
    }
    let stdout = run(tools, "time", &args)?;
    let line = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).map_err(|_| BenchError::Output(MODULE, stdout.trim().to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timing_counts_the_calls_after_the_warm_up() {
        let seconds = time_encode(&plannable_encoders::Pixels, 2, 3, Device::Cpu).unwrap();
        assert_eq!(seconds.len(), 3);
        assert!(seconds.iter().all(|s| *s > 0.0));
    }

    #[test]
    fn reference_lines_parse_both_ways() {
        let timed: ReferenceTiming = serde_json::from_str(
            r#"{"reference": "transformers 5 X", "torch": "2.13", "threads": 2, "runs": {"fp32": {"seconds": [1.5], "model_seconds": [1.0]}, "bf16": {"seconds": [0.5], "model_seconds": [0.4]}}}"#,
        )
        .unwrap();
        let ReferenceTiming::Timed { threads, runs, .. } = timed else {
            panic!("not timed")
        };
        assert_eq!(threads, 2);
        assert_eq!(runs["bf16"].model_seconds, [0.4]);
        let none: ReferenceTiming = serde_json::from_str(r#"{"unavailable": "no port"}"#).unwrap();
        assert!(matches!(none, ReferenceTiming::Unavailable { .. }));
    }
}
