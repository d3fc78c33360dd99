//! `plannable train`.

use crate::exit::{CliResult, Failure};
use crate::progress;
use clap::Args;
use indicatif::ProgressBar;
use plannable_core::fsutil::write_atomic;
use plannable_model::train::{
    train, EpochRecord, RunMode, StepProgress, TrainConfig, TrainError, TrainMonitor, TrainSummary,
    TRAIN_LOG_FILE,
};
use plannable_model::{size_preset, SIZE_PRESETS};
use plannable_report::chart::svg_to_png;
use plannable_report::line_chart::{LineChart, Series};
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `plannable train` (the rest of the protocol's settings are
/// [`TrainConfig::default`]).
#[derive(Args)]
pub struct TrainArgs {
    /// The latent cache folder (written by `plannable encode`).
    #[arg(long, value_name = "DIR")]
    latents: PathBuf,
    /// The output folder: checkpoint, statistics and training log.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Recursive rollout steps per window (H_train).
    #[arg(long, value_name = "H", default_value_t = TrainConfig::default().h_train)]
    h_train: usize,
    /// The most epochs (early stopping after --patience epochs without
    /// improvement may end sooner).
    #[arg(long, value_name = "N", default_value_t = TrainConfig::default().epochs)]
    epochs: usize,
    /// A predictor size of the capacity ladder, named by its parameters at
    /// 1024-d pooled latents: baseline (256 wide, 4 blocks, 4 heads), 13m,
    /// 40m, 85m, 165m, 305m (instead of --width, --depth and --heads).
    #[arg(long, value_name = "SIZE", conflicts_with_all = ["width", "depth", "heads"],
          value_parser = clap::builder::PossibleValuesParser::new(SIZE_PRESETS.map(|p| p.0)))]
    size: Option<String>,
    /// Predictor width.
    #[arg(long, value_name = "N", default_value_t = TrainConfig::default().width)]
    width: usize,
    /// Predictor blocks.
    #[arg(long, value_name = "N", default_value_t = TrainConfig::default().depth)]
    depth: usize,
    /// Attention heads.
    #[arg(long, value_name = "N", default_value_t = TrainConfig::default().heads)]
    heads: usize,
    /// Hidden width of each block's MLP as a multiple of the width.
    #[arg(long, value_name = "N", default_value_t = TrainConfig::default().mlp_ratio)]
    mlp_ratio: usize,
    /// Peak learning rate of AdamW (after the 5% linear warm-up; cosine decay to 1e-5).
    #[arg(long, value_name = "LR", default_value_t = TrainConfig::default().lr)]
    lr: f64,
    /// AdamW weight decay.
    #[arg(long, value_name = "W", default_value_t = TrainConfig::default().weight_decay)]
    weight_decay: f64,
    /// Windows per optimiser step (the effective batch), gathered as
    /// micro-batches of at most 16 windows with gradient accumulation.
    #[arg(long, value_name = "N", default_value_t = TrainConfig::default().batch)]
    batch: usize,
    /// Validation epochs without improvement before stopping early.
    #[arg(long, value_name = "N", default_value_t = TrainConfig::default().patience)]
    patience: usize,
    /// Seed of the initial weights and the window order.
    #[arg(long, default_value_t = TrainConfig::default().seed)]
    seed: u64,
    /// cpu, cuda or cuda:N.
    #[arg(long, default_value_t = TrainConfig::default().device)]
    device: String,
    /// libtorch threads (default: libtorch's choice). A run repeats bit for
    /// bit, and resumes to the same bytes, for the same thread count.
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Continue the run in --out from its resume state (saved after every
    /// epoch) with the same settings; a finished run is left as it is, a
    /// folder without a resume state starts a new run.
    #[arg(long)]
    resume: bool,
}

/// Trains (or resumes), showing a progress bar and each epoch's losses
/// beside the no-motion baseline, and reports where the outputs went.
pub fn run(args: TrainArgs) -> CliResult {
    let cfg = train_config(&args);
    let mode = if args.resume {
        RunMode::Resume
    } else {
        RunMode::New
    };
    let mut monitor = Monitor::default();
    let result = train(&args.latents, &args.out, &cfg, mode, &mut monitor);
    if let Some(bar) = monitor.bar.take() {
        bar.finish_and_clear();
    }
    let summary = result.map_err(|e| {
        let hint = match &e {
            TrainError::RunExists { .. } => {
                Some("pass --resume to continue it, or choose another --out")
            }
            TrainError::NoWindow { .. } => Some("lower --h-train"),
            _ => None,
        };
        let failure = Failure::from(e);
        match hint {
            Some(hint) => failure.hint(hint),
            None => failure,
        }
    })?;
    if summary.resumed_after == summary.epochs_run && summary.finished {
        println!(
            "the run in {} had already finished after {} epochs; nothing to do",
            args.out.display(),
            summary.epochs_run
        );
    } else if summary.resumed_after > 0 {
        println!(
            "resumed after epoch {} of the run in {}",
            summary.resumed_after,
            args.out.display()
        );
    }
    report(&summary);
    if summary.resumed_after < summary.epochs_run {
        let svg = args.out.join("loss_curve.svg");
        write_atomic(&svg, loss_curve(&summary.epochs).to_svg().as_bytes())?;
        svg_to_png(&svg)?;
    }
    println!(
        "checkpoint: {} (log: {}; loss curve: {})",
        args.out.display(),
        args.out.join(TRAIN_LOG_FILE).display(),
        args.out.join("loss_curve.png").display()
    );
    Ok(())
}

/// The run's settings: the flags, the protocol's values for the rest; the
/// micro-batch is the protocol's 16 windows or the whole batch when smaller.
fn train_config(args: &TrainArgs) -> TrainConfig {
    let (width, depth, heads) = args
        .size
        .as_deref()
        .and_then(size_preset)
        .unwrap_or((args.width, args.depth, args.heads));
    TrainConfig {
        h_train: args.h_train,
        epochs: args.epochs,
        width,
        depth,
        heads,
        mlp_ratio: args.mlp_ratio,
        lr: args.lr,
        weight_decay: args.weight_decay,
        batch: args.batch,
        micro_batch: TrainConfig::default().micro_batch.min(args.batch),
        patience: args.patience,
        seed: args.seed,
        device: args.device.clone(),
        threads: args.threads,
        ..TrainConfig::default()
    }
}

/// Prints the best validation loss against the no-motion baseline.
fn report(summary: &TrainSummary) {
    println!(
        "best validation loss {:.5} at epoch {} of {} ({}); no-motion baseline {:.5} ({:.1}% of it)",
        summary.best_val_loss,
        summary.best_epoch,
        summary.epochs_run,
        if summary.stopped_early {
            "stopped early"
        } else {
            "all epochs"
        },
        summary.no_motion_val_loss,
        100.0 * summary.best_val_loss / summary.no_motion_val_loss
    );
    println!(
        "{} parameters, {} training / {} validation windows",
        summary.parameters, summary.train_windows, summary.val_windows
    );
}

/// A progress bar over each epoch's training windows (samples/s and the
/// current loss), and one line per finished epoch.
#[derive(Default)]
struct Monitor {
    bar: Option<ProgressBar>,
    /// When the epoch's first step ended, and its windows.
    first_step: Option<(Instant, usize)>,
}

impl TrainMonitor for Monitor {
    fn step(&mut self, p: &StepProgress) {
        let bar = self.bar.get_or_insert_with(|| {
            progress::bar(p.windows as u64, &format!("epoch {}/{}", p.epoch, p.epochs))
        });
        bar.set_position(p.windows_done as u64);
        let message = match self.first_step {
            None => {
                self.first_step = Some((Instant::now(), p.windows_done));
                format!("loss {:.5}", p.loss)
            }
            Some((at, done)) => {
                let rate = (p.windows_done - done) as f64 / at.elapsed().as_secs_f64().max(1e-9);
                format!("{rate:.0} samples/s, loss {:.5}", p.loss)
            }
        };
        bar.set_message(message);
    }

    fn epoch(&mut self, r: &EpochRecord) -> ControlFlow<()> {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
        self.first_step = None;
        eprintln!(
            "epoch {:>3}  train {:.5}  val {:.5}  no-motion {:.5}  lr {:.2e}  {:.1}s{}",
            r.epoch,
            r.train_loss,
            r.val_loss,
            r.no_motion_val_loss,
            r.lr,
            r.seconds,
            if r.improved { "  (kept)" } else { "" }
        );
        ControlFlow::Continue(())
    }
}

/// Training and validation loss by epoch, with the no-motion baseline dashed.
fn loss_curve(epochs: &[EpochRecord]) -> LineChart {
    let series = |label: &str, dashed: bool, f: fn(&EpochRecord) -> f64| Series {
        label: label.to_string(),
        points: epochs.iter().map(|r| (r.epoch as f64, f(r))).collect(),
        dashed,
    };
    LineChart {
        title: "Predictor training (recursive loss: MSE + cosine distance)".into(),
        x_label: "epoch".into(),
        y_label: "loss (log scale)".into(),
        series: vec![
            series("train", false, |r| r.train_loss),
            series("validation", false, |r| r.val_loss),
            series("no-motion baseline (validation)", true, |r| {
                r.no_motion_val_loss
            }),
        ],
        log_y: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        train: TrainArgs,
    }

    fn parse(extra: &[&str]) -> TrainArgs {
        let args = ["train", "--latents", "l", "--out", "o"];
        Cli::parse_from(args.iter().chain(extra)).train
    }

    #[test]
    fn the_optimiser_flags_default_to_the_protocol() {
        assert_eq!(train_config(&parse(&[])), TrainConfig::default());
        let a = parse(&[
            "--lr",
            "3e-4",
            "--weight-decay",
            "0",
            "--batch",
            "8",
            "--mlp-ratio",
            "2",
            "--patience",
            "5",
        ]);
        let c = train_config(&a);
        assert_eq!(
            (
                c.lr,
                c.weight_decay,
                c.batch,
                c.micro_batch,
                c.mlp_ratio,
                c.patience
            ),
            (3e-4, 0.0, 8, 8, 2, 5)
        );
    }
}
