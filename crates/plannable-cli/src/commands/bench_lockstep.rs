//! `plannable bench lockstep`: CEM decisions/s of the learned critic with
//! `M` episodes' candidates in one predictor call.

use crate::args::{at_least_one, CemArgs};
use crate::exit::{CliResult, UsageError};
use clap::Args;
use plannable_bench::lockstep::{bench_lockstep, LockstepBenchConfig};
use plannable_model::{size_preset, PredictorConfig};
use std::path::PathBuf;

/// Arguments of `plannable bench lockstep`.
#[derive(Args)]
pub struct LockstepArgs {
    /// Group sizes M to time, comma-separated (1: one episode at a time, as
    /// without `plan model --lockstep`).
    #[arg(
        long,
        value_name = "M,...",
        value_delimiter = ',',
        default_value = "1,4,16",
        value_parser = at_least_one::<usize>
    )]
    lockstep: Vec<usize>,
    /// Width of a latent token (1024: pooled ViT-L latents).
    #[arg(long, value_name = "D", default_value_t = 1024, value_parser = at_least_one::<usize>)]
    latent_dim: usize,
    /// Tokens per latent state (1: pooled; 32: 2x4x4 of a two-frame tubelet encoder).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = at_least_one::<usize>)]
    tokens_per_state: usize,
    /// Predictor size preset (baseline, 13m, 40m, 85m, 165m, 305m).
    #[arg(long, default_value = "baseline")]
    size: String,
    #[command(flatten)]
    cem: CemArgs,
    /// Decisions timed per episode (after one warm-up decision).
    #[arg(long, value_name = "N", default_value_t = 3, value_parser = at_least_one::<usize>)]
    decisions: usize,
    /// libtorch intra-op threads (default 1: results are then bit-identical
    /// to one episode at a time).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = at_least_one::<usize>)]
    threads: usize,
    /// Also encode an observation history (pooled) before every decision
    /// with this encoder (zoo name), through the group like the candidates;
    /// by default the encoder is left out.
    #[arg(long, value_name = "ENCODER")]
    encoder: Option<String>,
    /// The encoder's weights folder, if it has weights.
    #[arg(long, value_name = "DIR", requires = "encoder")]
    encoder_weights: Option<PathBuf>,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// `plannable bench lockstep`.
pub fn run(args: LockstepArgs) -> CliResult {
    let (width, depth, heads) = size_preset(&args.size)
        .ok_or_else(|| UsageError(format!("--size {}: no such preset", args.size)))?;
    let cfg = LockstepBenchConfig {
        predictor: PredictorConfig {
            width,
            depth,
            heads,
            ..PredictorConfig::baseline(args.latent_dim, args.tokens_per_state)
        },
        cem: args.cem.config()?,
        lockstep: args.lockstep,
        decisions: args.decisions,
        threads: args.threads,
        encoder: args
            .encoder
            .clone()
            .map(|name| (name, args.encoder_weights.clone())),
    };
    let cpu = plannable_core::cpu::detect().line();
    let load_before = plannable_core::cpu::load_average();
    let rows = bench_lockstep(&cfg)?;
    println!(
        "CEM decisions of the learned critic, {} predictor (untrained), {}x{} latents, CEM {}, {} libtorch thread(s), {}",
        args.size,
        args.tokens_per_state,
        args.latent_dim,
        cfg.cem.budget(),
        cfg.threads,
        match &args.encoder {
            Some(name) => format!("an observation encoded with {name} (pooled) before every decision"),
            None => "no encoder".into(),
        }
    );
    println!("{cpu}");
    println!(
        "load average {load_before} before, {} after",
        plannable_core::cpu::load_average()
    );
    println!(
        "{:>8} {:>13} {:>10} {:>11} {:>14} {:>15} {:>17}",
        "lockstep",
        "rows per call",
        "decisions",
        "decisions/s",
        "x lockstep 1",
        "same decisions",
        "encoder calls/dec"
    );
    let base = rows
        .iter()
        .find(|r| r.lockstep == 1)
        .map(|r| r.decisions_per_s);
    for r in &rows {
        println!(
            "{:>8} {:>13} {:>10} {:>11.2} {:>14} {:>15} {:>17.2}",
            r.lockstep,
            r.rows_per_call,
            r.decisions,
            r.decisions_per_s,
            base.map_or("-".into(), |b| format!("{:.2}", r.decisions_per_s / b)),
            if r.same_decisions { "yes" } else { "NO" },
            r.encoder_calls_per_decision
        );
    }
    super::bench::write_json(args.out.as_deref(), &rows)
}
