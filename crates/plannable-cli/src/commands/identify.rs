//! `plannable identify`: action identification (can the world model tell the
//! recorded action sequence from uniform random ones?) of one or more
//! checkpoints on the expert episodes of a latent cache.

use clap::Args;
use plannable_data::latents::LatentCache;
use plannable_eval::identify::{run_identify, IdentifyConfig};
use plannable_eval::range::parse_positive_list;
use plannable_eval::world_model::load_models;
use plannable_model::parse_device;
use plannable_report::identify::{identify_table, write_identify_report};
use plannable_report::result_folder::diagnostic_manifest;
use std::path::PathBuf;

use crate::exit::UsageError;
use crate::progress;

/// Arguments of `plannable identify`.
#[derive(Args)]
pub struct IdentifyArgs {
    /// A predictor checkpoint folder (written by `plannable train`), as DIR
    /// or LABEL=DIR, or `random-init` for the untrained control. Repeat (or
    /// separate with commas) to put several on the same axes.
    #[arg(
        long = "checkpoint",
        required = true,
        value_delimiter = ',',
        value_name = "[LABEL=]DIR"
    )]
    checkpoints: Vec<String>,
    /// The latent cache whose successful expert episodes are measured.
    #[arg(long, value_name = "DIR")]
    cache: PathBuf,
    /// The result folder.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Target lookaheads L (control steps).
    #[arg(long, default_value = "1,2,3,5,10,15,20")]
    lookahead: String,
    /// How many uniform random alternatives M compete with the recorded
    /// sequence at each window (chance 1 / (M + 1)).
    #[arg(long, default_value_t = 15)]
    alternatives: usize,
    /// The rollout horizon K of the fixed protocol (the unrolled one uses K = L).
    #[arg(long, default_value_t = 5)]
    fixed_horizon: usize,
    /// Seed of the alternatives (and of random-init weights).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    device: String,
}

impl IdentifyArgs {
    fn config(&self) -> Result<IdentifyConfig, UsageError> {
        let lookaheads = parse_positive_list(&self.lookahead)
            .map_err(|e| UsageError(format!("--lookahead: {e}")))?;
        Ok(IdentifyConfig {
            lookaheads,
            alternatives: self.alternatives,
            fixed_horizon: self.fixed_horizon,
            seed: self.seed,
            ..IdentifyConfig::default()
        })
    }
}

/// Measures, prints the identification table and writes the result folder.
pub fn run(args: IdentifyArgs) -> anyhow::Result<()> {
    let cfg = args.config()?;
    let device = parse_device(&args.device)?;
    let cache = LatentCache::open(&args.cache)?;
    let models = load_models(&args.checkpoints, &cache, args.seed as i64, device)?;
    let bar = progress::bar(0, "identify");
    let result = run_identify(&cache, &models, &cfg, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let manifest = diagnostic_manifest("identify", &cfg, &cache, &result.models, result.seconds)?;
    let written = write_identify_report(&result, &manifest, &args.out)?;
    println!(
        "top-1 identification rate (%), chance {:.2}%",
        100.0 * result.chance
    );
    print!("{}", identify_table(&result).to_markdown());
    println!(
        "{} windows x lookaheads in {:.1} s; wrote {} files to {}",
        result.windows.len(),
        result.seconds,
        written.len(),
        args.out.display()
    );
    Ok(())
}
