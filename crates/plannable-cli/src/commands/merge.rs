//! `plannable merge`.

use crate::exit::CliResult;
use clap::Args;
use std::path::PathBuf;

/// Arguments of `plannable merge`.
#[derive(Args)]
pub struct MergeArgs {
    /// Results files of one condition (e.g. every shard of a run).
    #[arg(required = true, value_name = "RESULTS")]
    inputs: Vec<PathBuf>,
    /// The merged results file.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
}

/// Merges and reports the count.
pub fn run(args: MergeArgs) -> CliResult {
    let n = plannable_results::episodes::merge(&args.inputs, &args.out)?;
    println!(
        "merged {n} episodes from {} files into {}",
        args.inputs.len(),
        args.out.display()
    );
    Ok(())
}
