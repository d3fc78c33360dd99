//! `plannable bench encoder`: histories/s of one encoder in Rust (fp32 and
//! bf16), beside its PyTorch reference (transformers, fp32 and bf16
//! autocast) timed in the same run on the same weights, the two sides
//! taking turns round by round. The header names the CPU, its bf16
//! features, the measured matmul peak and the load average.

use crate::args::at_least_one;
use crate::commands::encode::apply_precision;
use crate::exit::UsageError;
use crate::exit::{CliResult, WithContext};
use clap::Args;
use plannable_bench::encoder::{
    prepare_random_weights, time_encode, time_reference, ReferenceTiming,
};
use plannable_encoders::python_tools::PythonTools;
use plannable_encoders::{zoo, Precision, HISTORY_FRAMES};
use plannable_sim::PythonEnv;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Arguments of `plannable bench encoder`.
#[derive(Args)]
pub struct EncoderBenchArgs {
    /// The encoder, as `plannable encode --encoder` takes it.
    #[arg(long)]
    encoder: String,
    /// Its weights folder. Without it, random weights with the released ViT-L
    /// configuration are written to a temporary folder (timing only: not
    /// pretrained, and said so in the output).
    #[arg(long, value_name = "DIR")]
    weights: Option<PathBuf>,
    /// Histories per encode call.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = at_least_one::<usize>)]
    batch: usize,
    /// Timed calls per round and implementation, after one warm-up call.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = at_least_one::<usize>)]
    repeats: usize,
    /// Rounds: in each, every Rust precision, then the reference in every
    /// precision (so the two sides take turns under the same load).
    #[arg(long, value_name = "N", default_value_t = 2, value_parser = at_least_one::<usize>)]
    rounds: usize,
    /// The precisions timed, comma-separated: `fp32` and/or `bf16` (Rust:
    /// `plannable encode --precision`; the reference: fp32, and its fp32
    /// model under `torch.autocast(dtype=torch.bfloat16)`).
    #[arg(
        long,
        value_name = "LIST",
        default_value = "fp32,bf16",
        value_delimiter = ','
    )]
    precision: Vec<Precision>,
    /// cpu, cuda or cuda:N (for both implementations).
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Time the Rust encoder only.
    #[arg(long)]
    no_reference: bool,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// One timed implementation.
#[derive(Serialize)]
struct Row {
    implementation: String,
    /// `fp32` or `bf16`.
    precision: String,
    /// What one call covers.
    covers: &'static str,
    seconds_per_call: f64,
    /// Each timed call's seconds, in order (round by round).
    calls: Vec<f64>,
    histories_per_second: f64,
    /// History frames (16 per history) per second.
    frames_per_second: f64,
    /// Throughput over the reference's fp32 preprocessing + model, if timed.
    vs_reference_fp32: Option<f64>,
}

impl Row {
    fn new(
        implementation: String,
        precision: &str,
        covers: &'static str,
        seconds: &[f64],
        batch: usize,
    ) -> Row {
        let mean = seconds.iter().sum::<f64>() / seconds.len().max(1) as f64;
        let histories = batch as f64 / mean;
        Row {
            implementation,
            precision: precision.to_string(),
            covers,
            seconds_per_call: mean,
            calls: seconds.to_vec(),
            histories_per_second: histories,
            frames_per_second: histories * HISTORY_FRAMES as f64,
            vs_reference_fp32: None,
        }
    }
}

/// What `--out` records.
#[derive(Serialize)]
struct Report {
    encoder: String,
    name: String,
    weights: String,
    random_weights: bool,
    batch: usize,
    repeats: usize,
    rounds: usize,
    device: String,
    cpu: plannable_core::cpu::CpuReport,
    matmul_peak: plannable_bench::matmul::MatmulPeak,
    load_average_before: String,
    load_average_after: String,
    rows: Vec<Row>,
    reference_note: Option<String>,
}

/// A temporary folder for random weights, removed when dropped.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs the benchmark and prints its table.
pub fn run(venv: Option<&Path>, args: EncoderBenchArgs) -> CliResult {
    let device = plannable_model::parse_device(&args.device).context("--device")?;
    let needs_python =
        !args.no_reference || (args.weights.is_none() && !zoo::is_weight_free(&args.encoder));
    let tools = if needs_python {
        Some(PythonTools {
            python: PythonEnv::discover(venv)?.python,
            path: PythonEnv::source_root().join("python"),
        })
    } else {
        None
    };
    let mut scratch = None;
    let weights = match (&args.weights, &tools) {
        (Some(dir), _) => Some(dir.clone()),
        (None, _) if zoo::is_weight_free(&args.encoder) => None,
        (None, Some(tools)) => {
            let dir = std::env::temp_dir().join(format!(
                "plannable-bench-{}-{}",
                args.encoder,
                std::process::id()
            ));
            let dir = scratch.insert(Scratch(dir)).0.clone();
            eprintln!(
                "writing random {} weights with the released ViT-L configuration to {} ...",
                args.encoder,
                dir.display()
            );
            prepare_random_weights(tools, &args.encoder, &dir)?;
            Some(dir)
        }
        (None, None) => unreachable!("python is discovered when weights must be written"),
    };
    let mut precisions = args.precision.clone();
    precisions.dedup();
    if precisions.is_empty() {
        return Err(UsageError("--precision: name fp32 and/or bf16".into()).into());
    }
    let cpu = plannable_core::cpu::detect();
    let peak = plannable_bench::matmul::measure();
    let load_before = plannable_core::cpu::load_average();
    // One loaded encoder per precision (bf16 rounds the stored weights).
    let mut loaded = Vec::new();
    for &precision in &precisions {
        let mut l = plannable_encoders::zoo::load(&args.encoder, weights.as_deref(), device)?;
        apply_precision(l.encoder.as_mut(), precision)?;
        loaded.push((precision, l));
    }
    let ([t, h, w], d) = loaded[0].1.encoder.output_shape();
    let name = loaded[0].1.encoder.name().to_string();
    let reference_tools = tools.as_ref().filter(|_| !args.no_reference);
    let reference_precisions: Vec<&str> = precisions.iter().map(|p| p.name()).collect();
    let mut rust_seconds = vec![Vec::new(); precisions.len()];
    let mut reference_runs: std::collections::BTreeMap<String, (Vec<f64>, Vec<f64>)> =
        Default::default();
    let mut reference_name = None;
    let mut reference_note = None;
    for round in 1..=args.rounds {
        for (i, (precision, l)) in loaded.iter().enumerate() {
            eprintln!(
                "round {round}/{}: timing {name} (Rust, {precision}) ...",
                args.rounds
            );
            rust_seconds[i].extend(time_encode(
                l.encoder.as_ref(),
                args.batch,
                args.repeats,
                device,
            )?);
        }
        let Some(tools) = reference_tools.filter(|_| reference_note.is_none()) else {
            continue;
        };
        eprintln!(
            "round {round}/{}: timing the PyTorch reference ({}) ...",
            args.rounds,
            reference_precisions.join(", ")
        );
        match time_reference(
            tools,
            &args.encoder,
            weights.as_deref(),
            args.batch,
            args.repeats,
            &args.device,
            &reference_precisions,
        )? {
            ReferenceTiming::Timed {
                reference,
                torch,
                threads,
                runs,
            } => {
                reference_name = Some(format!("{reference}, torch {torch}, {threads} threads"));
                for (precision, run) in runs {
                    let entry = reference_runs.entry(precision).or_default();
                    entry.0.extend(run.seconds);
                    entry.1.extend(run.model_seconds);
                }
            }
            ReferenceTiming::Unavailable { unavailable } => reference_note = Some(unavailable),
        }
    }
    drop(loaded);
    let torch = plannable_model::TorchInfo::probe();
    let mut rows = Vec::new();
    for (precision, seconds) in precisions.iter().zip(&rust_seconds) {
        rows.push(Row::new(
            format!(
                "plannable (Rust), libtorch {}, {} threads",
                torch.version, torch.threads
            ),
            precision.name(),
            "preprocessing + model",
            seconds,
            args.batch,
        ));
    }
    if let Some(reference) = &reference_name {
        for precision in &reference_precisions {
            let Some((whole, alone)) = reference_runs.get(*precision) else {
                continue;
            };
            let shown = match *precision {
                "bf16" => "bf16 (autocast)",
                other => other,
            };
            rows.push(Row::new(
                reference.clone(),
                shown,
                "preprocessing + model",
                whole,
                args.batch,
            ));
            rows.push(Row::new(
                reference.clone(),
                shown,
                "model only",
                alone,
                args.batch,
            ));
        }
    }
    let baseline = reference_runs
        .get("fp32")
        .map(|(whole, _)| whole.iter().sum::<f64>() / whole.len().max(1) as f64);
    if let Some(base) = baseline.filter(|b| *b > 0.0) {
        for r in &mut rows {
            r.vs_reference_fp32 = Some(base / r.seconds_per_call);
        }
    }
    let load_after = plannable_core::cpu::load_average();
    let random = args.weights.is_none() && !zoo::is_weight_free(&args.encoder);
    println!(
        "Encoder {name} ({t}x{h}x{w} tokens of {d} per history), batch {}, {} round(s) of {} timed call(s) after one warm-up each, device {}:",
        args.batch, args.rounds, args.repeats, args.device
    );
    println!("{}", cpu.line());
    println!("{}", peak.line());
    println!("load average (1, 5, 15 min): {load_before} before, {load_after} after");
    if random {
        println!(
            "weights: random, with the released ViT-L configuration (timing only; not pretrained)"
        );
    }
    println!("| implementation | precision | covers | s/call | histories/s | frames/s | x transformers fp32 |");
    println!("|---|---|---|---:|---:|---:|---:|");
    for r in &rows {
        println!(
            "| {} | {} | {} | {:.3} | {:.3} | {:.1} | {} |",
            r.implementation,
            r.precision,
            r.covers,
            r.seconds_per_call,
            r.histories_per_second,
            r.frames_per_second,
            r.vs_reference_fp32
                .map_or_else(|| "-".to_string(), |x| format!("{x:.2}"))
        );
    }
    if let Some(note) = &reference_note {
        println!("no PyTorch reference: {note}");
    }
    if let Some(out) = &args.out {
        let report = Report {
            encoder: args.encoder.clone(),
            name,
            weights: weights
                .as_ref()
                .map_or_else(|| "none".into(), |w| w.display().to_string()),
            random_weights: random,
            batch: args.batch,
            repeats: args.repeats,
            rounds: args.rounds,
            device: args.device.clone(),
            cpu,
            matmul_peak: peak,
            load_average_before: load_before,
            load_average_after: load_after,
            rows,
            reference_note,
        };
        crate::exit::write_json(out, &report)?;
        println!("wrote {}", out.display());
    }
    drop(scratch);
    Ok(())
}
