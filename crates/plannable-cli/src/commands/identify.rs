//! `plannable identify`: action identification (can the world model tell the
//! recorded action sequence from uniform random ones?) of one or more
//! checkpoints on the expert episodes of a latent cache.

use clap::Args;
use plannable_eval::identify::run_identify;
use plannable_report::identify::{identify_table, write_identify_report};
use plannable_results::diagnostics::identify::IdentifyConfig;

use super::diagnostic::{flagged, print_done, DiagnosticInputs};
use crate::exit::CliResult;

/// Arguments of `plannable identify`.
#[derive(Args)]
pub struct IdentifyArgs {
    #[command(flatten)]
    inputs: DiagnosticInputs,
    /// Target lookaheads L (control steps).
    #[arg(long, value_delimiter = ',', default_values_t = IdentifyConfig::default().lookaheads)]
    lookahead: Vec<usize>,
    /// How many uniform random alternatives M compete with the recorded
    /// sequence at each window (chance 1 / (M + 1)).
    #[arg(long, default_value_t = IdentifyConfig::default().alternatives)]
    alternatives: usize,
    /// The rollout horizon K of the fixed protocol (the unrolled one uses K = L).
    #[arg(long, default_value_t = IdentifyConfig::default().fixed_horizon)]
    fixed_horizon: usize,
}

impl IdentifyArgs {
    fn config(&self) -> IdentifyConfig {
        IdentifyConfig {
            lookaheads: self.lookahead.clone(),
            alternatives: self.alternatives,
            fixed_horizon: self.fixed_horizon,
            seed: self.inputs.seed,
            ..IdentifyConfig::default()
        }
    }
}

/// Measures, prints the identification table and writes the result folder.
pub fn run(args: IdentifyArgs) -> CliResult {
    let cfg = args.config();
    cfg.validate().map_err(flagged)?;
    let run = args.inputs.open("identify")?;
    let measured = run_identify(&run.cache, &run.models, &cfg, run.progress());
    let (result, files) = run.finish(measured, &args.inputs.out, write_identify_report)?;
    println!(
        "top-1 identification rate (%), chance {:.2}%",
        100.0 * result.findings.chance
    );
    print!("{}", identify_table(&result).to_markdown());
    let counted = format!("{} windows x lookaheads", result.findings.windows.len());
    print_done(&counted, result.seconds, files, &args.inputs.out);
    Ok(())
}
