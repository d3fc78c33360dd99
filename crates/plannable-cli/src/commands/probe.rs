//! `plannable probe`: the prediction-error probe (how far, in mm, is the
//! object where the world model imagines it?) of one or more checkpoints on
//! the validation episodes of a latent cache.

use clap::Args;
use plannable_eval::probe::{run_probe, ProbeConfig};
use plannable_report::probe::{probe_table, write_probe_report};
use plannable_report::result_folder::diagnostic_manifest;

use super::diagnostic::{lookaheads, progress_bar, DiagnosticInputs};
use crate::exit::{CliResult, UsageError};

/// Arguments of `plannable probe`.
#[derive(Args)]
pub struct ProbeArgs {
    #[command(flatten)]
    inputs: DiagnosticInputs,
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
}

impl ProbeArgs {
    fn config(&self) -> Result<ProbeConfig, UsageError> {
        let lookaheads = lookaheads(&self.lookahead)?;
        Ok(ProbeConfig {
            lookaheads,
            max_rows: self.max_rows,
            max_components: self.max_components,
            alpha: self.alpha,
            min_displacement_mm: self.min_displacement,
            seed: self.inputs.seed,
        })
    }
}

/// Measures, prints the error table and writes the result folder.
pub fn run(args: ProbeArgs) -> CliResult {
    let cfg = args.config()?;
    let (cache, models) = args.inputs.load()?;
    let (bar, on_progress) = progress_bar("probe");
    let device = models[0].predictor().device();
    let result = run_probe(&cache, &models, &cfg, device, on_progress)?;
    bar.finish_and_clear();
    let manifest = diagnostic_manifest("probe", &cfg, &cache, &result.models, result.seconds)?;
    let written = write_probe_report(&result, &manifest, &args.inputs.out)?;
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
        args.inputs.out.display()
    );
    Ok(())
}
