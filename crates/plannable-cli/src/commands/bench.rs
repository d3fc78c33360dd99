//! `plannable bench ...`.

use crate::exit::{flag, CliResult, Failure, UsageError};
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
    /// Histories/s of an encoder in Rust beside its PyTorch reference (transformers).
    Encoder(crate::commands::bench_encoder::EncoderBenchArgs),
    /// The predictor's CEM-decision and training-step times beside the same model in PyTorch eager.
    Predictor(PredictorBenchArgs),
    /// One learned-model control step (encode + plan + step) and the share of each part.
    ControlStep(crate::commands::bench_control_step::ControlStepArgs),
}

/// Arguments of `plannable bench predictor`.
#[derive(Args)]
pub struct PredictorBenchArgs {
    /// libtorch and PyTorch threads (default: the number of cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Timed repetitions per case, the median reported (default 3; 1 with --quick).
    #[arg(long)]
    repeats: Option<usize>,
    /// Every case in seconds: one repeat, decisions of 4 candidates x K x 1 iteration.
    #[arg(long)]
    quick: bool,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// Arguments of `plannable bench plan`.
#[derive(Args)]
pub struct PlanBenchArgs {
    /// Task to measure on.
    #[arg(long, default_value = "door-open")]
    task: String,
    /// Decisions per worker.
    #[arg(long, default_value_t = 10)]
    decisions: usize,
    /// CEM candidates.
    #[arg(long, default_value_t = 100)]
    candidates: usize,
    /// Rollout horizon K (blocks).
    #[arg(long, default_value_t = 5)]
    horizon: usize,
    /// CEM iterations.
    #[arg(long, default_value_t = 3)]
    iterations: usize,
    /// Worker counts to measure, comma-separated.
    #[arg(long, default_value = "1,2")]
    jobs: String,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// Arguments of `plannable bench sim`.
#[derive(Args)]
pub struct SimArgs {
    /// Task to measure on.
    #[arg(long, default_value = "door-open")]
    task: String,
    /// Env steps per timed loop.
    #[arg(long, default_value_t = 2000)]
    steps: usize,
    /// Candidates per branch rollout.
    #[arg(long, default_value_t = 100)]
    candidates: usize,
    /// Rollout horizon of each candidate, in control steps (2 env steps each).
    #[arg(long, default_value_t = 5)]
    horizon: usize,
    /// Branch rollouts to time.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// Runs a benchmark and prints its table.
pub fn run(venv: Option<&Path>, cmd: BenchCommand) -> CliResult {
    match cmd {
        BenchCommand::Encoder(args) => crate::commands::bench_encoder::run(venv, args),
        BenchCommand::ControlStep(args) => crate::commands::bench_control_step::run(venv, args),
        BenchCommand::Predictor(args) => bench_predictor_command(venv, args),
        BenchCommand::Sim(args) => {
            let python = PythonEnv::discover(venv)?;
            let cfg = SimBenchConfig {
                task: Task::parse(&args.task)?,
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
            let python = PythonEnv::discover(venv)?;
            let cem = CemConfig {
                candidates: args.candidates,
                horizon: args.horizon,
                iterations: args.iterations,
                ..CemConfig::default()
            };
            cem.validate().map_err(flag)?;
            let jobs: Vec<usize> = args
                .jobs
                .split(',')
                .map(|j| j.trim().parse::<usize>().ok().filter(|&j| j > 0))
                .collect::<Option<_>>()
                .ok_or_else(|| {
                    UsageError(format!(
                        "--jobs `{}` is not a list of worker counts such as 1,2",
                        args.jobs
                    ))
                })?;
            let rows = bench_plan(
                &python,
                Task::parse(&args.task)?,
                &cem,
                args.decisions,
                &jobs,
            )?;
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
fn bench_predictor_command(venv: Option<&Path>, args: PredictorBenchArgs) -> CliResult {
    use plannable_bench::predictor_reference::{bench_predictor, PredictorBench};
    let threads = args.threads.unwrap_or_else(plannable_sim::default_jobs);
    let mut bench = if args.quick {
        PredictorBench::quick(threads)
    } else {
        PredictorBench::protocol(threads)
    };
    bench.repeats = args.repeats.unwrap_or(bench.repeats);
    if threads == 0 || bench.repeats == 0 {
        return Err(UsageError("--threads and --repeats must be at least 1".into()).into());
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

fn write_json(out: Option<&Path>, value: &impl serde::Serialize) -> CliResult {
    if let Some(out) = out {
        crate::exit::write_json(out, value)?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
