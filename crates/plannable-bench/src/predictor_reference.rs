//! The predictor benchmark against the same model in PyTorch eager.
//!
//! [`bench_predictor`] times, on the CPU with a fixed thread count, one CEM
//! decision's predictor work for every rollout horizon and token count of a
//! [`PredictorBench`] and one training step per token count (Rust:
//! [`DecisionCase`], [`TrainStepCase`]) against the reference script
//! `bench/predictor_reference.py` running in the project's Python beside it:
//! the same architecture written in plain PyTorch (rotary time encoding,
//! sliding window, KV-cached rollout), loading the very weights the Rust
//! side used, with the same shapes and thread count. Each case is warmed up
//! on both sides, then the two take turns, one timed repetition each, so a
//! machine shared with other work slows both alike; the medians are
//! reported. The script also runs one rollout of saved inputs, whose gap to
//! the Rust rollout shows it is the same model.
//! [`PredictorBenchReport::table`] sets the times side by side.

use std::fmt::Write as _;
use std::io::{BufRead, BufReader, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use serde::{Deserialize, Serialize};
use serde_json::json;
use tch::{Device, Kind, Tensor};

use crate::predictor::{median, rollout_flops, DecisionCase, TrainStepCase};
use plannable_model::resume::write_safetensors_atomic;
use plannable_model::{Checkpoint, Precision, PredictorConfig};

/// What [`bench_predictor`] measures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PredictorBench {
    /// libtorch (and PyTorch) intra-op threads.
    pub threads: usize,
    /// Timed repetitions per case (the median is reported).
    pub repeats: usize,
    /// Width of a latent token.
    pub latent_dim: usize,
    /// Visual tokens per state to measure (1 = pooled, 32 = 2x4x4).
    pub token_counts: Vec<usize>,
    /// Rollout horizons K of the decisions.
    pub horizons: Vec<usize>,
    /// CEM candidates per iteration.
    pub candidates: usize,
    /// CEM iterations per decision.
    pub iterations: usize,
    /// History states.
    pub history: usize,
    /// Windows per training step.
    pub micro_batch: usize,
    /// Recursive rollout steps of a training window.
    pub h_train: usize,
    /// The arithmetic of the Rust decisions: each is timed, taking turns.
    pub precisions: Vec<Precision>,
}

impl PredictorBench {
    /// The protocol's sizes: 100 candidates x K x 3 iterations for K = 5 and
    /// 30, pooled and 32-token 1024-d latents, training micro-batches of 16
    /// windows at H_train 5; 3 repeats.
    pub fn protocol(threads: usize) -> PredictorBench {
        PredictorBench {
            threads,
            repeats: 3,
            latent_dim: 1024,
            token_counts: vec![1, 32],
            horizons: vec![5, 30],
            candidates: 100,
            iterations: 3,
            history: 4,
            micro_batch: 16,
            h_train: 5,
            precisions: vec![Precision::Fp32],
        }
    }

    /// Every case of [`PredictorBench::protocol`], shrunk to seconds: one
    /// repeat, decisions of 4 candidates x K x 1 iteration.
    pub fn quick(threads: usize) -> PredictorBench {
        PredictorBench {
            repeats: 1,
            candidates: 4,
            iterations: 1,
            ..PredictorBench::protocol(threads)
        }
    }

    /// The baseline predictor for latents of `tokens` tokens.
    fn model(&self, tokens: usize) -> PredictorConfig {
        PredictorConfig {
            history: self.history,
            ..PredictorConfig::baseline(self.latent_dim, tokens)
        }
    }
}

/// One decision case: Rust and PyTorch medians.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DecisionRow {
    /// Visual tokens per state.
    pub tokens: usize,
    /// Rollout horizon K.
    pub horizon: usize,
    /// Analytic FLOPs of one decision.
    pub flops: f64,
    /// Rust (tch) milliseconds per decision, one per precision of the
    /// bench ([`PredictorBench::precisions`]).
    pub rust_ms: Vec<f64>,
    /// PyTorch eager milliseconds per decision (KV-cached, fp32).
    pub pytorch_ms: f64,
    /// PyTorch eager milliseconds per decision re-running the last
    /// `history` states at every imagined step (no cache, fp32).
    pub pytorch_rerun_ms: f64,
}

/// One training case: Rust and PyTorch medians per step.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrainRow {
    /// Visual tokens per state.
    pub tokens: usize,
    /// Rust (tch) milliseconds per step.
    pub rust_ms: f64,
    /// PyTorch eager milliseconds per step.
    pub pytorch_ms: f64,
}

/// How far the PyTorch reference's rollout is from the Rust one on the same
/// weights and inputs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckRow {
    /// Visual tokens per state.
    pub tokens: usize,
    /// Rollout horizon of the check.
    pub horizon: usize,
    /// The largest absolute difference.
    pub max_abs_diff: f64,
    /// The largest absolute value of the Rust rollout.
    pub max_abs: f64,
    /// The largest difference of the re-running rollout's first step to the
    /// Rust rollout's (the same prediction; later steps differ by design).
    #[serde(default)]
    pub rerun_first_step_diff: Option<f64>,
}

/// The benchmark's results.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PredictorBenchReport {
    /// What was measured.
    pub bench: PredictorBench,
    /// The PyTorch version the reference ran on.
    pub pytorch: String,
    /// The CPU, in one line (model, bf16/AVX features, measured matmul
    /// peak in fp32 and bf16 at the bench's thread count).
    pub cpu: String,
    /// One row per token count and horizon.
    pub decisions: Vec<DecisionRow>,
    /// One row per token count.
    pub training: Vec<TrainRow>,
    /// One row per token count.
    pub checks: Vec<CheckRow>,
}

/// What the reference script prints, one JSON object a line.
#[derive(Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
enum ReferenceLine {
    /// First, the PyTorch version.
    Torch { version: String },
    /// The wall milliseconds of one decision or training step.
    Time { ms: f64 },
    /// The sameness check of one model.
    Check(CheckRow),
}

/// What can go wrong running the benchmark.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A file of the benchmark's work folder could not be written.
    #[error("cannot write {path}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The reference script failed or printed something unexpected.
    #[error("the PyTorch reference `{python} {script}` {problem}")]
    Reference {
        /// The interpreter.
        python: PathBuf,
        /// The script.
        script: PathBuf,
        /// What went wrong, with the end of its stderr.
        problem: String,
    },
}

impl plannable_core::Classify for BenchError {
    /// The reference side failing is a runtime failure.
    fn is_input_error(&self) -> bool {
        false
    }
}

/// The CPU line and the measured matmul peak line of the header
/// ([`crate::matmul::header_lines`]), joined.
fn cpu_line() -> String {
    crate::matmul::header_lines().join("; ")
}

/// A work folder removed when dropped.
struct WorkDir(PathBuf);

impl Drop for WorkDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The horizon of the sameness check: the longest one measured.
fn check_horizon(bench: &PredictorBench) -> usize {
    bench.horizons.iter().copied().max().unwrap_or(1)
}

/// Writes the checkpoint of `tokens` tokens (seed 0) and the check's inputs
/// and Rust rollout into `dir/tokens-<n>/`; returns the checkpoint.
fn prepare_model(
    bench: &PredictorBench,
    tokens: usize,
    dir: &Path,
) -> Result<Checkpoint, BenchError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| BenchError::Io { path, source }
    };
    let folder = dir.join(format!("tokens-{tokens}"));
    let cfg = bench.model(tokens);
    let checkpoint = Checkpoint::random_init(cfg.clone(), 0, Device::Cpu)
        .expect("the baseline configuration is valid");
    checkpoint.save(&folder).map_err(|e| BenchError::Io {
        path: folder.clone(),
        source: std::io::Error::other(e.to_string()),
    })?;
    let options = (Kind::Float, Device::Cpu);
    let (n, d, a, h) = (
        tokens as i64,
        cfg.latent_dim as i64,
        cfg.action_dim as i64,
        cfg.history as i64,
    );
    let history_latents = Tensor::randn([1, h, n, d], options);
    let history_actions = Tensor::randn([1, h - 1, a], options);
    let candidates = Tensor::randn([3, check_horizon(bench) as i64, a], options).clamp(-1.0, 1.0);
    let expected = tch::no_grad(|| {
        checkpoint
            .predictor
            .rollout(&history_latents, &history_actions, &candidates)
    });
    let named = [
        ("history_latents", history_latents),
        ("history_actions", history_actions),
        ("candidates", candidates),
        ("expected", expected),
    ]
    .map(|(name, t)| (name.to_string(), t));
    let path = folder.join("check.safetensors");
    write_safetensors_atomic(&path, &named).map_err(io(&path))?;
    Ok(checkpoint)
}

/// The reference script running beside the benchmark, answering one
/// request (a JSON line on its stdin) with one JSON line.
struct Reference {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    python: PathBuf,
    script: PathBuf,
    stderr: PathBuf,
}

impl Reference {
    /// Starts the script on the models in `dir`; returns it and its PyTorch version.
    fn start(
        bench: &PredictorBench,
        python: &Path,
        script: &Path,
        dir: &Path,
    ) -> Result<(Reference, String), BenchError> {
        let stderr = dir.join("reference.stderr");
        let log = std::fs::File::create(&stderr).map_err(|source| BenchError::Io {
            path: stderr.clone(),
            source,
        })?;
        let spawned = Command::new(python)
            .arg(script)
            .arg("--models")
            .arg(dir)
            .args(["--threads", &bench.threads.to_string()])
            .args(["--candidates", &bench.candidates.to_string()])
            .args(["--iterations", &bench.iterations.to_string()])
            .args(["--micro-batch", &bench.micro_batch.to_string()])
            .args(["--h-train", &bench.h_train.to_string()])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn();
        let fail = |problem: String| BenchError::Reference {
            python: python.to_path_buf(),
            script: script.to_path_buf(),
            problem,
        };
        let mut child = spawned.map_err(|e| fail(format!("could not start: {e}")))?;
        let stdin = child.stdin.take().expect("piped");
        let stdout = BufReader::new(child.stdout.take().expect("piped"));
        let mut reference = Reference {
            child,
            stdin,
            stdout,
            python: python.to_path_buf(),
            script: script.to_path_buf(),
            stderr,
        };
        match reference.read()? {
            ReferenceLine::Torch { version } => Ok((reference, version)),
            other => Err(reference.error(format!("began with {other:?}"))),
        }
    }

    /// A failure, with the end of the script's stderr.
    fn error(&mut self, problem: String) -> BenchError {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let stderr = std::fs::read_to_string(&self.stderr).unwrap_or_default();
        let tail: Vec<&str> = stderr.lines().rev().take(5).collect();
        let tail: Vec<&str> = tail.into_iter().rev().collect();
        BenchError::Reference {
            python: self.python.clone(),
            script: self.script.clone(),
            problem: format!("{problem}; its stderr ends: {}", tail.join(" | ")),
        }
    }

    /// The script's next line.
    fn read(&mut self) -> Result<ReferenceLine, BenchError> {
        let mut line = String::new();
        match self.stdout.read_line(&mut line) {
            Ok(0) | Err(_) => Err(self.error("stopped answering".to_string())),
            Ok(_) => serde_json::from_str(&line)
                .map_err(|e| self.error(format!("printed `{}`: {e}", line.trim()))),
        }
    }

    /// Sends `request` and reads the answer.
    fn ask(&mut self, request: serde_json::Value) -> Result<ReferenceLine, BenchError> {
        if let Err(e) = writeln!(self.stdin, "{request}").and_then(|()| self.stdin.flush()) {
            return Err(self.error(format!("did not take a request: {e}")));
        }
        self.read()
    }

    /// The milliseconds of one timed repetition of `request`.
    fn time(&mut self, request: serde_json::Value) -> Result<f64, BenchError> {
        match self.ask(request.clone())? {
            ReferenceLine::Time { ms } if ms > 0.0 && ms.is_finite() => Ok(ms),
            other => Err(self.error(format!("answered {request} with {other:?}"))),
        }
    }

    /// The sameness check of the model of `tokens` tokens.
    fn check(&mut self, tokens: usize) -> Result<CheckRow, BenchError> {
        let request = json!({"op": "check", "tokens": tokens});
        match self.ask(request.clone())? {
            ReferenceLine::Check(row) => Ok(row),
            other => Err(self.error(format!("answered {request} with {other:?}"))),
        }
    }

    /// Medians in milliseconds of `repeats` turns of `rust` (seconds) and
    /// of the script's time for `request` (milliseconds), taken alternately.
    fn take_turns(
        &mut self,
        repeats: usize,
        request: serde_json::Value,
        mut rust: impl FnMut() -> f64,
    ) -> Result<(f64, f64), BenchError> {
        let (mut ours, mut theirs) = (Vec::new(), Vec::new());
        for _ in 0..repeats.max(1) {
            ours.push(rust() * 1e3);
            theirs.push(self.time(request.clone())?);
        }
        Ok((median(ours), median(theirs)))
    }

    /// Closes its stdin, which ends the script.
    fn finish(mut self) {
        drop(self.stdin);
        let _ = self.child.wait();
    }
}

/// Runs the benchmark (see the module documentation) with the reference
/// `script` in the interpreter `python`. Sets libtorch's thread count.
pub fn bench_predictor(
    bench: &PredictorBench,
    python: &Path,
    script: &Path,
) -> Result<PredictorBenchReport, BenchError> {
    tch::set_num_threads(bench.threads as i32);
    let work = WorkDir(
        std::env::temp_dir().join(format!("plannable-bench-predictor-{}", std::process::id())),
    );
    std::fs::create_dir_all(&work.0).map_err(|source| BenchError::Io {
        path: work.0.clone(),
        source,
    })?;
    let mut models = Vec::new();
    for &tokens in &bench.token_counts {
        models.push((tokens, prepare_model(bench, tokens, &work.0)?));
    }
    let (mut reference, pytorch) = Reference::start(bench, python, script, &work.0)?;
    let mut report = PredictorBenchReport {
        bench: bench.clone(),
        pytorch,
        cpu: cpu_line(),
        decisions: Vec::new(),
        training: Vec::new(),
        checks: Vec::new(),
    };
    for (tokens, checkpoint) in &models {
        let tokens = *tokens;
        report.checks.push(reference.check(tokens)?);
        // The same weights (seed 0) once per precision.
        let mut predictors = Vec::new();
        for &precision in &bench.precisions {
            let mut copy = Checkpoint::random_init(bench.model(tokens), 0, Device::Cpu)
                .expect("the baseline configuration is valid");
            copy.predictor.set_precision(precision);
            predictors.push(copy);
        }
        for &horizon in &bench.horizons {
            let cases: Vec<DecisionCase> = predictors
                .iter()
                .map(|c| {
                    DecisionCase::new(
                        &c.predictor,
                        bench.history,
                        horizon,
                        bench.candidates,
                        bench.iterations,
                    )
                })
                .collect();
            cases.iter().for_each(DecisionCase::imagine);
            let requests = ["decision", "decision-rerun"]
                .map(|op| json!({"op": op, "tokens": tokens, "horizon": horizon}));
            let mut ours = vec![Vec::new(); cases.len()];
            let mut theirs = vec![Vec::new(); requests.len()];
            for _ in 0..bench.repeats.max(1) {
                for (case, times) in cases.iter().zip(ours.iter_mut()) {
                    times.push(case.time() * 1e3);
                }
                for (request, times) in requests.iter().zip(theirs.iter_mut()) {
                    times.push(reference.time(request.clone())?);
                }
            }
            let rust_ms: Vec<f64> = ours.into_iter().map(median).collect();
            let theirs: Vec<f64> = theirs.into_iter().map(median).collect();
            report.decisions.push(DecisionRow {
                tokens,
                horizon,
                flops: bench.iterations as f64
                    * rollout_flops(
                        checkpoint.predictor.config(),
                        bench.history,
                        horizon,
                        bench.candidates,
                    ),
                rust_ms,
                pytorch_ms: theirs[0],
                pytorch_rerun_ms: theirs[1],
            });
        }
        // Training runs in fp32 whatever the decisions ran in.
        let mut case =
            TrainStepCase::new(checkpoint, bench.history, bench.h_train, bench.micro_batch);
        case.step();
        let request = json!({"op": "train", "tokens": tokens});
        let (rust_ms, pytorch_ms) = reference.take_turns(bench.repeats, request, || case.time())?;
        report.training.push(TrainRow {
            tokens,
            rust_ms,
            pytorch_ms,
        });
    }
    reference.finish();
    Ok(report)
}

/// The cells comparing the two sides of a row: Rust's time in ms and its
/// `rate` (per second, from a time in ms), then PyTorch's, then the ratio.
fn versus(rust_ms: f64, pytorch_ms: f64, rate: impl Fn(f64) -> f64) -> String {
    format!(
        "{rust_ms:.1} | {:.1} | {pytorch_ms:.1} | {:.1} | {:.2}",
        rate(rust_ms),
        rate(pytorch_ms),
        rust_ms / pytorch_ms
    )
}

/// A Markdown table of Rust against PyTorch: the `leading` columns (with
/// their `alignment` cells), then [`versus`]'s, rates in `unit`; each of
/// `rows` the cells of one row.
fn versus_table(
    leading: &str,
    alignment: &str,
    unit: &str,
    rows: impl Iterator<Item = String>,
) -> String {
    let mut s = format!(
        "| {leading} | Rust ms | Rust {unit} | PyTorch ms | PyTorch {unit} | Rust / PyTorch |\n\
         |{alignment}|---:|---:|---:|---:|---:|\n"
    );
    for row in rows {
        let _ = writeln!(s, "| {row} |");
    }
    s
}

impl PredictorBenchReport {
    /// The results as Markdown tables, with what was measured.
    pub fn table(&self) -> String {
        let b = &self.bench;
        let latents = |tokens: usize| match tokens {
            1 => format!("pooled (1 x {})", b.latent_dim),
            n => format!("{n} tokens x {}", b.latent_dim),
        };
        let mut s = String::new();
        let _ = writeln!(
            s,
            "Baseline predictor (width 256, depth 4, heads 4, history {}) on the CPU ({}), {} threads; \
             Rust and PyTorch {} eager (the reference) taking turns, median of {} repetitions; \
             ratio < 1: Rust faster.\n",
            b.history,
            self.cpu,
            b.threads,
            self.pytorch,
            b.repeats
        );
        let _ = writeln!(
            s,
            "One CEM decision's predictor work ({} candidates x K x {} iterations): PyTorch fp32 \
             re-running the last {} states from scratch at every imagined step (no cache, as common \
             research planners do), PyTorch fp32 KV-cached (the same rollout as Rust's), and Rust's \
             KV-cached rollout in each precision, with its ratio to both; GFLOP counts the cached \
             work:\n",
            b.candidates, b.iterations, b.history
        );
        let mut header =
            "| latents | K | GFLOP | PyTorch re-run ms | PyTorch KV ms | PyTorch KV GFLOP/s |"
                .to_string();
        let mut rule = "|---|---:|---:|---:|---:|---:|".to_string();
        for p in &b.precisions {
            let _ = write!(
                header,
                " Rust {p} ms | Rust {p} GFLOP/s | Rust {p} / KV | Rust {p} / re-run |"
            );
            rule.push_str("---:|---:|---:|---:|");
        }
        let _ = writeln!(s, "{header}\n{rule}");
        for r in &self.decisions {
            let rate = |ms: f64| r.flops / (ms * 1e-3) / 1e9;
            let _ = write!(
                s,
                "| {} | {} | {:.2} | {:.1} | {:.1} | {:.1} |",
                latents(r.tokens),
                r.horizon,
                r.flops / 1e9,
                r.pytorch_rerun_ms,
                r.pytorch_ms,
                rate(r.pytorch_ms)
            );
            for &ms in &r.rust_ms {
                let _ = write!(
                    s,
                    " {ms:.1} | {:.1} | {:.3} | {:.3} |",
                    rate(ms),
                    ms / r.pytorch_ms,
                    ms / r.pytorch_rerun_ms
                );
            }
            s.push('\n');
        }
        let (Some(&short), Some(&long)) = (b.horizons.first(), b.horizons.last()) else {
            return s;
        };
        if long > short {
            let mut costs = Vec::new();
            for &tokens in &b.token_counts {
                let ms = |k: usize| {
                    self.decisions
                        .iter()
                        .find(|r| r.tokens == tokens && r.horizon == k)
                        .map(|r| r.rust_ms.clone())
                };
                if let (Some(a), Some(z)) = (ms(short), ms(long)) {
                    for (p, (a, z)) in b.precisions.iter().zip(a.iter().zip(&z)) {
                        costs.push(format!("{} {p} {:.2}", latents(tokens), z / a));
                    }
                }
            }
            let _ = writeln!(
                s,
                "\nRust decision cost K = {long} / K = {short}: {}.",
                costs.join("; ")
            );
        }
        let _ = writeln!(
            s,
            "\nTraining step (micro-batch {}, H_train {}: recursive rollout, backward, AdamW):\n",
            b.micro_batch, b.h_train
        );
        let rate = |ms: f64| b.micro_batch as f64 / (ms * 1e-3);
        let training = self.training.iter().map(|r| {
            let times = versus(r.rust_ms, r.pytorch_ms, rate);
            format!("{} | {times}", latents(r.tokens))
        });
        s.push_str(&versus_table("latents", "---", "samples/s", training));
        s.push_str("\nSame model: the reference's rollout of the Rust weights and inputs differs by at most\n");
        for c in &self.checks {
            let _ = write!(
                s,
                "- {:.1e} for {} (K = {}; largest |z| {:.2})",
                c.max_abs_diff,
                latents(c.tokens),
                c.horizon,
                c.max_abs
            );
            match c.rerun_first_step_diff {
                Some(d) => {
                    let _ = writeln!(s, "; the re-running rollout's first step by {d:.1e}");
                }
                None => s.push('\n'),
            }
        }
        s
    }
}
