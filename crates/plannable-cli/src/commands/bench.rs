//! `plannable bench ...`.

use clap::{Args, Subcommand};
use plannable_sim::bench::{bench_sim, SimBenchConfig};
use plannable_sim::{PythonEnv, RenderSettings, Task};
use std::path::{Path, PathBuf};

/// The benchmarks.
#[derive(Subcommand)]
pub enum BenchCommand {
    /// Env steps/s through the worker vs plain Python, and branch-rollout throughput.
    Sim(SimArgs),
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
pub fn run(venv: Option<&Path>, cmd: BenchCommand) -> anyhow::Result<()> {
    match cmd {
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
            if let Some(out) = &args.out {
                plannable_data::fsutil::write_atomic(out, &serde_json::to_vec_pretty(&report)?)?;
                println!("wrote {}", out.display());
            }
            Ok(())
        }
    }
}
