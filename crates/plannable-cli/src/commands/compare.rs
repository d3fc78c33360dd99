//! `plannable compare`.

use crate::exit::CliResult;
use clap::Args;
use plannable_report::compare::compare;
use plannable_results::episodes::read_records;
use std::path::PathBuf;

/// Arguments of `plannable compare`.
#[derive(Args)]
pub struct CompareArgs {
    /// The baseline condition's results.
    #[arg(value_name = "A")]
    a: PathBuf,
    /// The treatment condition's results.
    #[arg(value_name = "B")]
    b: PathBuf,
    /// Also write the comparison as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// Pairs the episodes, prints the statistics and the per-task table.
pub fn run(args: CompareArgs) -> CliResult {
    let a = read_records(&args.a)?;
    let b = read_records(&args.b)?;
    let cmp = compare(&a, &b).map_err(|e| crate::exit::UsageError(e.to_string()))?;
    print!("{}", cmp.headline());
    println!();
    print!("{}", cmp.table().to_markdown());
    if let Some(out) = &args.out {
        crate::exit::write_json(out, &cmp)?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
