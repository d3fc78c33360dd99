//! `plannable bench ...`.

use crate::args::{at_least_one, CemArgs};
use crate::exit::{CliResult, Failure, WithContext};
use clap::{Args, Subcommand};
use plannable_bench::plan::bench_plan;
use plannable_bench::sim::{bench_sim, SimBenchConfig};
use plannable_plan::CemConfig;
use plannable_sim::{PythonEnv, RenderSettings, Task};
use std::path::{Path, PathBuf};

/// The benchmarks.
#[derive(Subcommand)]
pub enum BenchCommand {
    /// Env steps/s through the worker vs plain Python, and branch-rollout throughput.
    Sim(SimArgs),
    /// Decisions/s of the exact-dynamics planner on one and on several workers.
    Plan(PlanBenchArgs),
    /// Frames/s of decoding a LeRobot dataset's videos beside PyAV in-process.
    Decode(crate::commands::bench_decode::DecodeBenchArgs),
    /// Histories/s of an encoder in Rust beside its PyTorch reference (transformers).
    Encoder(crate::commands::bench_encoder::EncoderBenchArgs),
    /// The predictor's CEM-decision and training-step times beside the same model in PyTorch eager.
    Predictor(PredictorBenchArgs),
    /// One learned-model control step (encode + plan + step) and the share of each part.
    ControlStep(crate::commands::bench_control_step::ControlStepArgs),
    /// CEM decisions/s with M episodes' candidates in one predictor call (lockstep batching).
    Lockstep(crate::commands::bench_lockstep::LockstepArgs),
    /// Proposals through openpi's protocol: msgpack-numpy beside openpi-client's, loopback requests beside in-process proposals.
    Policy(PolicyBenchArgs),
}

/// Arguments of `plannable bench policy`.
#[derive(Args)]
pub struct PolicyBenchArgs {
    /// The built-in policy folder (`plannable train-policy`).
    #[arg(long, value_name = "DIR")]
    checkpoint: PathBuf,
    /// Timings per figure, the median reported.
    #[arg(long, value_name = "N", default_value_t = 100, value_parser = at_least_one::<usize>)]
    repeats: usize,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// The task every simulator benchmark measures on unless told otherwise.
pub const BENCH_TASK: &str = "door-open";

/// Arguments of `plannable bench predictor`.
#[derive(Args)]
pub struct PredictorBenchArgs {
    /// libtorch and PyTorch threads (default: the number of cores).
    #[arg(long, value_name = "N", value_parser = at_least_one::<usize>)]
    threads: Option<usize>,
    /// Timed repetitions per case, the median reported (default 3; 1 with --quick).
    #[arg(long, value_name = "N", value_parser = at_least_one::<usize>)]
    repeats: Option<usize>,
    /// Every case in seconds: one repeat, decisions of 4 candidates x K x 1 iteration.
    #[arg(long)]
    quick: bool,
    /// Arithmetic of the Rust decisions, comma-separated to time several
    /// taking turns: fp32, or bf16 matmuls and attention (layer norms and
    /// latents f32); the PyTorch references and training stay fp32.
    #[arg(
        long,
        value_name = "fp32|bf16,...",
        value_delimiter = ',',
        default_value = "fp32"
    )]
    precision: Vec<plannable_model::Precision>,
    /// Visual tokens per state to measure, comma-separated (default 1,32:
    /// pooled and 2x4x4).
    #[arg(long, value_name = "N,...", value_delimiter = ',', value_parser = at_least_one::<usize>)]
    tokens: Vec<usize>,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// Arguments of `plannable bench plan`.
#[derive(Args)]
pub struct PlanBenchArgs {
    /// Task to measure on.
    #[arg(long, default_value = BENCH_TASK, value_parser = Task::parse)]
    task: Task,
    /// Decisions per worker.
    #[arg(long, value_name = "N", default_value_t = 10)]
    decisions: usize,
    #[command(flatten)]
    cem: CemArgs,
    /// Worker counts to measure, comma-separated.
    #[arg(
        long,
        value_name = "N,...",
        value_delimiter = ',',
        default_value = "1,2",
        value_parser = at_least_one::<usize>
    )]
    jobs: Vec<usize>,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// Arguments of `plannable bench sim`.
#[derive(Args)]
pub struct SimArgs {
    /// Task to measure on.
    #[arg(long, default_value = BENCH_TASK, value_parser = Task::parse)]
    task: Task,
    /// Env steps per timed loop.
    #[arg(long, value_name = "N", default_value_t = 2000)]
    steps: usize,
    /// Candidates per branch rollout (as many as a CEM iteration's).
    #[arg(long, value_name = "N", default_value_t = CemConfig::default().candidates)]
    candidates: usize,
    /// Rollout horizon K of each candidate, in control steps (2 env steps each).
    #[arg(long, value_name = "K", default_value_t = CemConfig::default().horizon)]
    horizon: usize,
    /// Branch rollouts to time.
    #[arg(long, value_name = "N", default_value_t = 5)]
    repeats: usize,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// Runs a benchmark and prints its table.
pub fn run(venv: Option<&Path>, cmd: BenchCommand) -> CliResult {
    match cmd {
        BenchCommand::Decode(args) => crate::commands::bench_decode::run(venv, args),
        BenchCommand::Encoder(args) => crate::commands::bench_encoder::run(venv, args),
        BenchCommand::ControlStep(args) => crate::commands::bench_control_step::run(venv, args),
        BenchCommand::Lockstep(args) => crate::commands::bench_lockstep::run(args),
        BenchCommand::Predictor(args) => bench_predictor_command(venv, args),
        BenchCommand::Policy(args) => bench_policy_command(venv, args),
        BenchCommand::Sim(args) => {
            let python = PythonEnv::discover(venv)?;
            let cfg = SimBenchConfig {
                task: args.task,
                steps: args.steps,
                candidates: args.candidates,
                blocks: args.horizon,
                branch_repeats: args.repeats,
                render: RenderSettings::default(),
            };
            let report = bench_sim(&python, &cfg)?;
            println!(
                "Meta-World throughput on {} (one worker, one core each):",
                report.task
            );
            println!("| what | rate | unit/s |");
            println!("|---|---:|---|");
            for r in &report.rows {
                println!("| {} | {:.0} | {} |", r.what, r.per_second, r.unit);
            }
            write_json(args.out.as_deref(), &report)
        }
        BenchCommand::Plan(args) => {
            let cem = args.cem.config()?;
            let python = PythonEnv::discover(venv)?;
            let rows = bench_plan(&python, args.task, &cem, args.decisions, &args.jobs)?;
            println!(
                "Exact-dynamics planner, CEM {} on {} (subgoal L=5):",
                cem.budget(),
                args.task
            );
            println!(
                "| jobs | decisions | decisions/s | ms/decision (one worker) | simulate | ipc |"
            );
            println!("|---:|---:|---:|---:|---:|---:|");
            for r in &rows {
                println!(
                    "| {} | {} | {:.2} | {:.0} | {:.1}% | {:.1}% |",
                    r.jobs,
                    r.decisions,
                    r.decisions_per_second,
                    r.ms_per_decision,
                    100.0 * r.simulate_share,
                    100.0 * r.ipc_share
                );
            }
            write_json(args.out.as_deref(), &rows)
        }
    }
}

/// `plannable bench predictor`: Rust and the PyTorch reference script
/// (`bench/predictor_reference.py`, in the project's Python) side by side.
fn bench_policy_command(venv: Option<&Path>, args: PolicyBenchArgs) -> CliResult {
    let python = PythonEnv::discover(venv)?;
    let r = plannable_bench::policy::bench_policy(&args.checkpoint, &python.python, args.repeats)
        .context("--checkpoint")?;
    let ms = |s: f64| s * 1e3;
    println!("{} ({} repeats, medians)", r.cpu, r.repeats);
    println!("| part | plannable (Rust) | openpi-client (Python) |");
    println!("|---|---:|---:|");
    println!(
        "| msgpack-numpy encode of one request ({} bytes: 224x224x3 image, state, prompt, noise) | {:.3} ms | {:.3} ms |",
        r.request_bytes,
        ms(r.rust_encode_s),
        ms(r.openpi_encode_s)
    );
    println!(
        "| msgpack-numpy decode | {:.3} ms | {:.3} ms |",
        ms(r.rust_decode_s),
        ms(r.openpi_decode_s)
    );
    println!("| part | time | proposals/s |");
    println!("|---|---:|---:|");
    println!(
        "| one proposal in-process | {:.3} ms | {:.0} |",
        ms(r.in_process_s),
        r.in_process_per_s
    );
    println!(
        "| one request/response to serve-policy on loopback | {:.3} ms | {:.0} |",
        ms(r.websocket_s),
        r.websocket_per_s
    );
    write_json(args.out.as_deref(), &r)
}

fn bench_predictor_command(venv: Option<&Path>, args: PredictorBenchArgs) -> CliResult {
    use plannable_bench::predictor_reference::{bench_predictor, PredictorBench};
    let threads = args.threads.unwrap_or_else(plannable_sim::default_jobs);
    let mut bench = if args.quick {
        PredictorBench::quick(threads)
    } else {
        PredictorBench::protocol(threads)
    };
    bench.repeats = args.repeats.unwrap_or(bench.repeats);
    bench.precisions = args.precision;
    if !args.tokens.is_empty() {
        bench.token_counts = args.tokens;
    }
    let python = PythonEnv::discover(venv)?;
    let script = PythonEnv::source_root().join("bench/predictor_reference.py");
    if !script.is_file() {
        return Err(Failure::runtime(anyhow::anyhow!(
            "the PyTorch reference script {} is missing (it ships with the plannable checkout)",
            script.display()
        )));
    }
    let report = bench_predictor(&bench, &python.python, &script)?;
    print!("{}", report.table());
    write_json(args.out.as_deref(), &report)
}

pub(crate) fn write_json(out: Option<&Path>, value: &impl serde::Serialize) -> CliResult {
    if let Some(out) = out {
        crate::exit::write_json(out, value)?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
