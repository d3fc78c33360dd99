//! `plannable train`.

use clap::Args;
use plannable_data::fsutil::write_atomic;
use plannable_model::train::{train, EpochRecord, TrainConfig, TRAIN_LOG_FILE};
use plannable_report::chart::svg_to_png;
use plannable_report::line_chart::{LineChart, Series};
use std::path::PathBuf;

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
    #[arg(long, default_value_t = 5)]
    h_train: usize,
    /// The most epochs (early stopping with patience 3 may end sooner).
    #[arg(long, default_value_t = 40)]
    epochs: usize,
    /// Predictor width.
    #[arg(long, default_value_t = 256)]
    width: usize,
    /// Predictor blocks.
    #[arg(long, default_value_t = 4)]
    depth: usize,
    /// Attention heads.
    #[arg(long, default_value_t = 4)]
    heads: usize,
    /// Seed of the initial weights and the window order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    device: String,
}

/// Trains, printing each epoch's losses beside the no-motion baseline, and
/// reports where the outputs went.
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let cfg = TrainConfig {
        h_train: args.h_train,
        epochs: args.epochs,
        width: args.width,
        depth: args.depth,
        heads: args.heads,
        seed: args.seed,
        device: args.device,
        ..TrainConfig::default()
    };
    let mut epochs: Vec<EpochRecord> = Vec::new();
    let summary = train(&args.latents, &args.out, &cfg, |r| {
        epochs.push(r.clone());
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
    })?;
    println!(
        "best validation loss {:.5} at epoch {} of {} ({}); no-motion baseline {:.5}",
        summary.best_val_loss,
        summary.best_epoch,
        summary.epochs_run,
        if summary.stopped_early {
            "stopped early"
        } else {
            "all epochs"
        },
        summary.no_motion_val_loss
    );
    println!(
        "{} parameters, {} training / {} validation windows",
        summary.parameters, summary.train_windows, summary.val_windows
    );
    let svg = args.out.join("loss_curve.svg");
    write_atomic(&svg, loss_curve(&epochs).to_svg().as_bytes())?;
    let png = svg_to_png(&svg)?;
    println!(
        "checkpoint: {} (log: {}; loss curve: {})",
        args.out.display(),
        args.out.join(TRAIN_LOG_FILE).display(),
        png.display()
    );
    Ok(())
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
