//! `plannable gate`.

use crate::args::{tasks, Tasks};
use crate::exit::CliResult;
use crate::progress;
use clap::Args;
use plannable_collect::{run_gate, GateConfig};
use plannable_sim::{default_jobs, Pool, PythonEnv};
use std::path::{Path, PathBuf};

/// Arguments of `plannable gate` (the defaults are [`GateConfig::default`],
/// PROTOCOL.md section 2's gate).
#[derive(Args)]
pub struct GateArgs {
    /// Tasks and task sets, comma-separated (e.g. `main16`, `door-open,push`;
    /// `plannable tasks` lists them).
    #[arg(long, value_name = "TASKS", default_value = "protocol24", value_parser = tasks)]
    tasks: Tasks,
    /// Gate episodes per task.
    #[arg(long, value_name = "N", default_value_t = GateConfig::default().episodes)]
    episodes: u64,
    /// Reset seed of gate episode 0 (episode e uses seed-base + e).
    #[arg(long, default_value_t = GateConfig::default().seed_base)]
    seed_base: u64,
    /// Env-step limit per episode.
    #[arg(long, value_name = "N", default_value_t = GateConfig::default().max_steps)]
    max_steps: usize,
    /// Success rate a task needs to pass, in (0, 1].
    #[arg(long, default_value_t = GateConfig::default().pass_rate)]
    pass_rate: f64,
    /// Parallel worker processes (default: the number of cores).
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// Runs the gate and prints one line per task.
pub fn run(venv: Option<&Path>, args: GateArgs) -> CliResult {
    if !(args.pass_rate > 0.0 && args.pass_rate <= 1.0) {
        return Err(crate::exit::UsageError(format!(
            "--pass-rate {} is outside (0, 1]",
            args.pass_rate
        ))
        .into());
    }
    let tasks = args.tasks.0;
    let python = PythonEnv::discover(venv)?;
    let pool = Pool::new(python, None, args.jobs.unwrap_or_else(default_jobs));
    let cfg = GateConfig {
        episodes: args.episodes,
        seed_base: args.seed_base,
        max_steps: args.max_steps,
        pass_rate: args.pass_rate,
    };
    let bar = progress::bar(tasks.len() as u64 * args.episodes, "gate");
    let results = run_gate(&pool, &tasks, &cfg, || bar.inc(1))?;
    bar.finish_and_clear();
    println!("| task | solved | median steps | gate | failed episodes |");
    println!("|---|---|---|---|---|");
    for r in &results {
        println!(
            "| {} | {}/{} | {} | {} | {:?} |",
            r.task,
            r.successes,
            r.episodes,
            r.median_steps
                .map(|m| format!("{m:.0}"))
                .unwrap_or("-".into()),
            if r.passed { "pass" } else { "FAIL" },
            r.failed_episodes
        );
    }
    let passed = results.iter().filter(|r| r.passed).count();
    println!(
        "{passed}/{} tasks pass the gate at {:.0}%",
        results.len(),
        100.0 * args.pass_rate
    );
    if let Some(out) = &args.out {
        crate::exit::write_json(out, &results)?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
