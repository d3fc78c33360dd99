//! `plannable train-policy`: behaviour cloning of the built-in proposal
//! policy (a flow-matching action-chunk policy on state and task; not a VLA).

use crate::args::at_least_one;
use crate::exit::{flag, CliResult};
use crate::progress;
use clap::Args;
use plannable_policy::{train_policy, PolicyTrainConfig};
use std::path::PathBuf;

/// Arguments of `plannable train-policy` (the defaults are
/// [`PolicyTrainConfig::default`]).
#[derive(Args)]
pub struct TrainPolicyArgs {
    /// The collected dataset (its expert episodes are cloned).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// The output folder (policy.safetensors and policy.json).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Env actions per proposed chunk.
    #[arg(long, value_name = "N", default_value_t = PolicyTrainConfig::default().horizon, value_parser = at_least_one::<usize>)]
    horizon: usize,
    /// Passes over the demonstrations.
    #[arg(long, value_name = "N", default_value_t = PolicyTrainConfig::default().epochs, value_parser = at_least_one::<usize>)]
    epochs: usize,
    /// Hidden width of the velocity network.
    #[arg(long, value_name = "N", default_value_t = PolicyTrainConfig::default().width, value_parser = at_least_one::<usize>)]
    width: usize,
    /// Hidden layers of the velocity network.
    #[arg(long, value_name = "N", default_value_t = PolicyTrainConfig::default().depth, value_parser = at_least_one::<usize>)]
    depth: usize,
    /// Samples per optimiser step.
    #[arg(long, value_name = "N", default_value_t = PolicyTrainConfig::default().batch, value_parser = at_least_one::<usize>)]
    batch: usize,
    /// AdamW learning rate.
    #[arg(long, value_name = "LR", default_value_t = PolicyTrainConfig::default().lr)]
    lr: f64,
    /// Seed of the weights, batches and noise.
    #[arg(long, default_value_t = PolicyTrainConfig::default().seed)]
    seed: u64,
}

/// A validation loss, or why there is none.
fn shown(loss: Option<f64>) -> String {
    loss.map_or("none (no validation episodes)".into(), |l| {
        format!("{l:.4}")
    })
}

/// Trains the policy and reports its losses.
pub fn run(args: TrainPolicyArgs) -> CliResult {
    let cfg = PolicyTrainConfig {
        horizon: args.horizon,
        epochs: args.epochs,
        width: args.width,
        depth: args.depth,
        batch: args.batch,
        lr: args.lr,
        seed: args.seed,
        ..PolicyTrainConfig::default()
    };
    cfg.validate().map_err(flag)?;
    let bar = progress::bar(cfg.epochs as u64, "train-policy");
    let record = train_policy(&args.data, &args.out, &cfg, tch::Device::Cpu, |e| {
        bar.set_position(e.epoch as u64);
        bar.set_message(format!(
            "loss {:.4}, validation {}",
            e.train,
            shown(e.validation)
        ));
    })?;
    bar.finish_and_clear();
    println!(
        "trained the built-in policy (flow-matching action chunks on state and task; not a VLA) on {} expert episodes ({} samples, {} held out)",
        record.episodes,
        record.train_samples,
        record.validation_samples
    );
    println!(
        "final loss {:.4}, validation {}; policy in {}",
        record.train_loss.last().copied().unwrap_or(f64::NAN),
        shown(record.validation_loss.last().copied().flatten()),
        args.out.display()
    );
    Ok(())
}
