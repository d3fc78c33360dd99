//! `plannable bench control-step`: one learned-model control step's wall
//! time and the share of each part.

use crate::args::{at_least_one, CemArgs};
use crate::commands::bench::BENCH_TASK;
use crate::exit::{CliResult, WithContext};
use clap::Args;
use plannable_bench::control_step::{bench_control_step, ControlStepBenchConfig};
use plannable_encoders::TokenSpec;
use plannable_sim::{PythonEnv, Task};
use std::path::{Path, PathBuf};

/// Arguments of `plannable bench control-step`.
#[derive(Args)]
pub struct ControlStepArgs {
    /// Task to measure on (episode 0's reset).
    #[arg(long, default_value = BENCH_TASK, value_parser = Task::parse)]
    task: Task,
    /// The encoder (zoo name, as `plannable encode --encoder` takes it).
    #[arg(long, default_value = "pixels")]
    encoder: String,
    /// The encoder's weights folder, if it has weights.
    #[arg(long, value_name = "DIR")]
    encoder_weights: Option<PathBuf>,
    /// Trained checkpoints to measure instead of the untrained baseline
    /// (repeatable; each with its own encoder or privileged state, pooling
    /// and predictor size; `--encoder-weights` for a pretrained encoder's).
    #[arg(long, value_name = "DIR")]
    checkpoint: Vec<PathBuf>,
    /// Token poolings to measure, comma-separated (`pooled`, `TxHxW`).
    #[arg(
        long,
        value_name = "TOKENS,...",
        value_delimiter = ',',
        default_value = "pooled,2x4x4"
    )]
    tokens: Vec<TokenSpec>,
    #[command(flatten)]
    cem: CemArgs,
    /// Control steps timed per pooling (after two warm-up steps).
    #[arg(long, value_name = "N", default_value_t = 10, value_parser = at_least_one::<usize>)]
    steps: usize,
    /// cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// libtorch intra-op threads (default: libtorch's own choice).
    #[arg(long, value_name = "N", value_parser = at_least_one::<usize>)]
    threads: Option<usize>,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// `plannable bench control-step`: one learned-model control step's wall
/// time (encode + plan + step) and the share of each part.
pub fn run(venv: Option<&Path>, args: ControlStepArgs) -> CliResult {
    let cem = args.cem.config()?;
    let cfg = ControlStepBenchConfig {
        task: args.task,
        encoder: args.encoder,
        encoder_weights: args.encoder_weights,
        tokens: args.tokens,
        checkpoints: args.checkpoint,
        cem,
        steps: args.steps,
        device: plannable_model::parse_device(&args.device).context("--device")?,
        threads: args.threads,
    };
    let python = PythonEnv::discover(venv)?;
    let rows = bench_control_step(&python, &cfg)?;
    println!(
        "One learned-model control step on {} (MPC, subgoal L=5, CEM {}, {}):",
        cfg.task,
        cfg.cem.budget(),
        args.device
    );
    let parts: Vec<&str> = rows
        .first()
        .map(|r| r.shares.iter().map(|(p, _)| p.as_str()).collect())
        .unwrap_or_default();
    println!(
        "| model | predictor | encoder | tokens | N x D | threads | ms/step | predictor GFLOP/s | {} |",
        parts.join(" | ")
    );
    println!(
        "|---|---|---|---|---|---:|---:|---:|{}",
        "---:|".repeat(parts.len())
    );
    for r in &rows {
        let shares: Vec<String> = r
            .shares
            .iter()
            .map(|(_, s)| format!("{:.1}%", 100.0 * s))
            .collect();
        println!(
            "| {} | {} | {} | {} | {} x {} | {} | {:.0} | {:.1} | {} |",
            r.model,
            r.predictor,
            r.encoder,
            r.tokens,
            r.tokens_per_state,
            r.latent_dim,
            r.threads,
            r.ms_per_step,
            r.predict_gflop_per_s,
            shares.join(" | ")
        );
    }
    if let Some(out) = &args.out {
        crate::exit::write_json(out, &rows)?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
