//! `plannable probe`: the prediction-error probe (how far, in mm, is the
//! object where the world model imagines it?) of one or more checkpoints on
//! the validation episodes of a latent cache.

use clap::Args;
use plannable_data::latents::LatentCache;
use plannable_eval::probe::{run_probe, ProbeConfig};
use plannable_eval::range::parse_positive_list;
use plannable_eval::world_model::load_models;
use plannable_model::parse_device;
use plannable_report::probe::{probe_table, write_probe_report};
use plannable_report::result_folder::diagnostic_manifest;
use std::path::PathBuf;

use crate::exit::UsageError;
use crate::progress;

/// Arguments of `plannable probe`.
#[derive(Args)]
pub struct ProbeArgs {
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
    /// The latent cache: the decoder fits on its training split, the
    /// transitions come from its validation split (expert and random).
    #[arg(long, value_name = "DIR")]
    cache: PathBuf,
    /// The result folder.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Target lookaheads L (control steps): the recorded blocks are rolled
    /// out L steps.
    #[arg(long, default_value = "1,2,3,5,10,20")]
    lookahead: String,
    /// The most training states the decoder is fitted on (sampled with --seed).
    #[arg(long, default_value_t = 8000)]
    max_rows: usize,
    /// The most principal components the decoder keeps.
    #[arg(long, default_value_t = 512)]
    max_components: usize,
    /// The decoder's ridge penalty.
    #[arg(long, default_value_t = 1.0)]
    alpha: f64,
    /// A transition counts only if the object moves more than this many mm
    /// between t and t + L.
    #[arg(long, default_value_t = 5.0, value_name = "MM")]
    min_displacement: f64,
    /// Seed of the decoder's row sample (and of random-init weights).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// cpu, cuda or cuda:N (the predictor and the decoder's linear algebra).
    #[arg(long, default_value = "cpu")]
    device: String,
}

impl ProbeArgs {
    fn config(&self) -> Result<ProbeConfig, UsageError> {
        let lookaheads = parse_positive_list(&self.lookahead)
            .map_err(|e| UsageError(format!("--lookahead: {e}")))?;
        Ok(ProbeConfig {
            lookaheads,
            max_rows: self.max_rows,
            max_components: self.max_components,
            alpha: self.alpha,
            min_displacement_mm: self.min_displacement,
            seed: self.seed,
        })
    }
}

/// Measures, prints the error table and writes the result folder.
pub fn run(args: ProbeArgs) -> anyhow::Result<()> {
    let cfg = args.config()?;
    let device = parse_device(&args.device)?;
    let cache = LatentCache::open(&args.cache)?;
    let models = load_models(&args.checkpoints, &cache, args.seed as i64, device)?;
    let bar = progress::bar(0, "probe");
    let result = run_probe(&cache, &models, &cfg, device, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let manifest = diagnostic_manifest("probe", &cfg, &cache, &result.models, result.seconds)?;
    let written = write_probe_report(&result, &manifest, &args.out)?;
    println!(
        "mean object-position error (mm) of validation transitions moving more than {} mm",
        cfg.min_displacement_mm
    );
    print!("{}", probe_table(&result).to_markdown());
    println!(
        "{} transitions in {:.1} s; wrote {} files to {}",
        result.transitions.len(),
        result.seconds,
        written.len(),
        args.out.display()
    );
    Ok(())
}
