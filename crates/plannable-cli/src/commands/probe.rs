//! `plannable probe`: the prediction-error probe (how far, in mm, is the
//! object where the world model imagines it?) of one or more checkpoints on
//! the validation episodes of a latent cache.

use clap::Args;
use plannable_eval::probe::run_probe;
use plannable_report::probe::{probe_table, write_probe_report};
use plannable_results::diagnostics::probe::ProbeConfig;

use super::diagnostic::{flagged, print_done, DiagnosticInputs};
use crate::exit::CliResult;

/// Arguments of `plannable probe`.
#[derive(Args)]
pub struct ProbeArgs {
    #[command(flatten)]
    inputs: DiagnosticInputs,
    /// Target lookaheads L (control steps): the recorded blocks are rolled
    /// out L steps.
    #[arg(long, value_delimiter = ',', default_values_t = ProbeConfig::default().lookaheads)]
    lookahead: Vec<usize>,
    /// The most training states the decoder is fitted on (sampled with --seed).
    #[arg(long, default_value_t = ProbeConfig::default().max_rows)]
    max_rows: usize,
    /// The most principal components the decoder keeps.
    #[arg(long, default_value_t = ProbeConfig::default().max_components)]
    max_components: usize,
    /// The decoder's ridge penalty.
    #[arg(long, default_value_t = ProbeConfig::default().alpha)]
    alpha: f64,
    /// A transition counts only if the object moves more than this many mm
    /// between t and t + L.
    #[arg(
        long,
        default_value_t = ProbeConfig::default().min_displacement_mm,
        value_name = "MM"
    )]
    min_displacement: f64,
}

impl ProbeArgs {
    fn config(&self) -> ProbeConfig {
        ProbeConfig {
            lookaheads: self.lookahead.clone(),
            max_rows: self.max_rows,
            max_components: self.max_components,
            alpha: self.alpha,
            min_displacement_mm: self.min_displacement,
            seed: self.inputs.seed,
        }
    }
}

/// Measures, prints the error table and writes the result folder.
pub fn run(args: ProbeArgs) -> CliResult {
    let cfg = args.config();
    cfg.validate().map_err(flagged)?;
    let run = args.inputs.open("probe")?;
    let device = run.device;
    let measured = run_probe(&run.cache, &run.models, &cfg, device, run.progress());
    let (result, files) = run.finish(measured, &args.inputs.out, write_probe_report)?;
    println!(
        "mean object-position error (mm) of validation transitions moving more than {} mm",
        cfg.min_displacement_mm
    );
    print!("{}", probe_table(&result).to_markdown());
    let counted = format!("{} transitions", result.findings.transitions.len());
    print_done(&counted, result.seconds, files, &args.inputs.out);
    Ok(())
}
