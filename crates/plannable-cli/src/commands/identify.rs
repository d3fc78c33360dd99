//! `plannable identify`: action identification (can the world model tell the
//! recorded action sequence from uniform random ones?) of one or more
//! checkpoints on the expert episodes of a latent cache.

use clap::Args;
use plannable_eval::identify::{run_identify, IdentifyConfig};
use plannable_report::identify::{identify_table, write_identify_report};
use plannable_report::result_folder::diagnostic_manifest;

use super::diagnostic::{lookaheads, progress_bar, DiagnosticInputs};
use crate::exit::{CliResult, UsageError};

/// Arguments of `plannable identify`.
#[derive(Args)]
pub struct IdentifyArgs {
    #[command(flatten)]
    inputs: DiagnosticInputs,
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
}

impl IdentifyArgs {
    fn config(&self) -> Result<IdentifyConfig, UsageError> {
        let lookaheads = lookaheads(&self.lookahead)?;
        Ok(IdentifyConfig {
            lookaheads,
            alternatives: self.alternatives,
            fixed_horizon: self.fixed_horizon,
            seed: self.inputs.seed,
            ..IdentifyConfig::default()
        })
    }
}

/// Measures, prints the identification table and writes the result folder.
pub fn run(args: IdentifyArgs) -> CliResult {
    let cfg = args.config()?;
    let (cache, models) = args.inputs.load()?;
    let (bar, on_progress) = progress_bar("identify");
    let result = run_identify(&cache, &models, &cfg, on_progress)?;
    bar.finish_and_clear();
    let manifest = diagnostic_manifest("identify", &cfg, &cache, &result.models, result.seconds)?;
    let written = write_identify_report(&result, &manifest, &args.inputs.out)?;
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
        args.inputs.out.display()
    );
    Ok(())
}
