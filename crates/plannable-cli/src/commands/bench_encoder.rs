//! `plannable bench encoder`: histories/s of one encoder in Rust, beside its
//! PyTorch reference (transformers) timed in the same run on the same weights.

use crate::args::at_least_one;
use crate::exit::{CliResult, WithContext};
use clap::Args;
use plannable_bench::encoder::{
    prepare_random_weights, time_encode, time_reference, ReferenceTiming,
};
use plannable_encoders::python_tools::PythonTools;
use plannable_encoders::{zoo, HISTORY_FRAMES};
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
    /// Timed calls, after one warm-up call.
    #[arg(long, value_name = "N", default_value_t = 2, value_parser = at_least_one::<usize>)]
    repeats: usize,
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
    /// What one call covers.
    covers: &'static str,
    seconds_per_call: f64,
    histories_per_second: f64,
    /// History frames (16 per history) per second.
    frames_per_second: f64,
}

impl Row {
    fn new(implementation: String, covers: &'static str, seconds: &[f64], batch: usize) -> Row {
        let mean = seconds.iter().sum::<f64>() / seconds.len().max(1) as f64;
        let histories = batch as f64 / mean;
        Row {
            implementation,
            covers,
            seconds_per_call: mean,
            histories_per_second: histories,
            frames_per_second: histories * HISTORY_FRAMES as f64,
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
    device: String,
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
    let loaded = plannable_encoders::zoo::load(&args.encoder, weights.as_deref(), device)?;
    let ([t, h, w], d) = loaded.encoder.output_shape();
    let name = loaded.encoder.name().to_string();
    eprintln!("timing {name} (Rust) ...");
    let seconds = time_encode(loaded.encoder.as_ref(), args.batch, args.repeats, device)?;
    let torch = plannable_model::TorchInfo::probe();
    let mut rows = vec![Row::new(
        format!(
            "plannable (Rust), libtorch {}, {} threads",
            torch.version, torch.threads
        ),
        "preprocessing + model",
        &seconds,
        args.batch,
    )];
    drop(loaded);
    let mut reference_note = None;
    if let Some(tools) = tools.as_ref().filter(|_| !args.no_reference) {
        eprintln!("timing the PyTorch reference ...");
        match time_reference(
            tools,
            &args.encoder,
            weights.as_deref(),
            args.batch,
            args.repeats,
            &args.device,
        )? {
            ReferenceTiming::Timed {
                reference,
                torch,
                threads,
                seconds,
                model_seconds,
            } => {
                let name = format!("{reference}, torch {torch}, {threads} threads");
                rows.push(Row::new(
                    name.clone(),
                    "preprocessing + model",
                    &seconds,
                    args.batch,
                ));
                rows.push(Row::new(name, "model only", &model_seconds, args.batch));
            }
            ReferenceTiming::Unavailable { unavailable } => reference_note = Some(unavailable),
        }
    }
    let random = args.weights.is_none() && !zoo::is_weight_free(&args.encoder);
    println!(
        "Encoder {name} ({t}x{h}x{w} tokens of {d} per history), batch {}, {} timed call(s) after one warm-up, device {}:",
        args.batch, args.repeats, args.device
    );
    if random {
        println!(
            "weights: random, with the released ViT-L configuration (timing only; not pretrained)"
        );
    }
    println!("| implementation | covers | s/call | histories/s | frames/s |");
    println!("|---|---|---:|---:|---:|");
    for r in &rows {
        println!(
            "| {} | {} | {:.3} | {:.3} | {:.1} |",
            r.implementation,
            r.covers,
            r.seconds_per_call,
            r.histories_per_second,
            r.frames_per_second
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
            device: args.device.clone(),
            rows,
            reference_note,
        };
        crate::exit::write_json(out, &report)?;
        println!("wrote {}", out.display());
    }
    drop(scratch);
    Ok(())
}
