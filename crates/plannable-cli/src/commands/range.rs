//! `plannable range`: the plannable range of one or more checkpoints on the
//! expert episodes of a latent cache.

use clap::Args;
use plannable_eval::range::candidates::Alternatives;
use plannable_eval::range::{run_range, Horizons, RangeConfig};
use plannable_model::Distance;
use plannable_report::range::{range_table, write_range_report};
use plannable_report::result_folder::diagnostic_manifest;

use super::diagnostic::{lookaheads, progress_bar, DiagnosticInputs};
use crate::exit::{CliResult, UsageError};

/// Arguments of `plannable range`.
#[derive(Args)]
pub struct RangeArgs {
    #[command(flatten)]
    inputs: DiagnosticInputs,
    /// Target lookaheads L (control steps).
    #[arg(long, default_value = "1,2,3,5,10,20")]
    lookahead: String,
    /// Rollout horizons K: one (5), a sweep on matched windows (5,10,20,30),
    /// or `matched` for K = L.
    #[arg(long, default_value = "5")]
    horizon: String,
    /// Alternatives to the expert: `random` (standard Gaussian, clipped) or
    /// `perturbed:SIGMA` (the expert's blocks plus noise).
    #[arg(long, default_value = "random")]
    alternatives: String,
    /// How many alternatives M per window.
    #[arg(long, default_value_t = 100)]
    candidates: usize,
    /// The distance inside J: cosine or squared-euclidean.
    #[arg(long, default_value = "cosine")]
    score: String,
    /// Use the same windows at every lookahead (those reaching the farthest target).
    #[arg(long)]
    fixed_windows: bool,
    /// Percentile thresholds P* is read at, each in (0, 100].
    #[arg(long, default_value = "5,10,20", value_delimiter = ',')]
    thresholds: Vec<f64>,
}

impl RangeArgs {
    fn config(&self) -> Result<RangeConfig, UsageError> {
        let lookaheads = lookaheads(&self.lookahead)?;
        let distance = Distance::parse(&self.score).ok_or_else(|| {
            UsageError(format!(
                "--score: expected cosine or squared-euclidean, got `{}`",
                self.score
            ))
        })?;
        Ok(RangeConfig {
            lookaheads,
            horizons: Horizons::parse(&self.horizon).map_err(UsageError)?,
            alternatives: Alternatives::parse(&self.alternatives).map_err(UsageError)?,
            candidates: self.candidates,
            distance,
            fixed_windows: self.fixed_windows,
            thresholds: self.thresholds.clone(),
            seed: self.inputs.seed,
            ..RangeConfig::default()
        })
    }
}

/// Measures, prints the range table and writes the result folder.
pub fn run(args: RangeArgs) -> CliResult {
    let cfg = args.config()?;
    let (cache, models) = args.inputs.load()?;
    let (bar, on_progress) = progress_bar("range");
    let result = run_range(&cache, &models, &cfg, on_progress)?;
    bar.finish_and_clear();
    let manifest = diagnostic_manifest("range", &cfg, &cache, &result.models, result.seconds)?;
    let written = write_range_report(&result, &manifest, &args.inputs.out)?;
    print!("{}", range_table(&result).to_markdown());
    println!(
        "{} windows x lookaheads in {:.1} s; wrote {} files to {}",
        result.windows.len(),
        result.seconds,
        written.len(),
        args.inputs.out.display()
    );
    Ok(())
}
