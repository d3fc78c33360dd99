//! `plannable train`.

use clap::Args;
use plannable_model::train::{train, TrainConfig, TRAIN_LOG_FILE};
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
    let summary = train(&args.latents, &args.out, &cfg, |r| {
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
    println!(
        "checkpoint: {} (log: {})",
        args.out.display(),
        args.out.join(TRAIN_LOG_FILE).display()
    );
    Ok(())
}
