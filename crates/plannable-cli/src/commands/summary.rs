//! `plannable summary`.

use crate::exit::CliResult;
use clap::Args;
use plannable_report::summary::{summarise, write_summary};
use plannable_results::episodes::read_records;
use std::path::PathBuf;

/// Arguments of `plannable summary`.
#[derive(Args)]
pub struct SummaryArgs {
    /// Results files (JSONL), of one or more conditions.
    #[arg(required = true, value_name = "RESULTS")]
    inputs: Vec<PathBuf>,
    /// Output prefix: writes PREFIX.md, PREFIX.csv, PREFIX.json (and PREFIX.svg
    /// with --plot). Default: the first results file without its extension,
    /// plus `.summary`.
    #[arg(long, value_name = "PREFIX")]
    out: Option<PathBuf>,
    /// Also draw the success-per-task bar chart with Wilson error bars (SVG and PNG).
    #[arg(long)]
    plot: bool,
}

/// Prints the table and writes it beside the results.
pub fn run(args: SummaryArgs) -> CliResult {
    let mut records = Vec::new();
    for path in &args.inputs {
        records.extend(read_records(path)?);
    }
    if records.is_empty() {
        return Err(crate::exit::UsageError(format!(
            "{} holds no results",
            args.inputs[0].display()
        ))
        .into());
    }
    let summary = summarise(&records);
    let prefix = args
        .out
        .clone()
        .unwrap_or_else(|| args.inputs[0].with_extension("summary"));
    print!("{}", summary.markdown());
    let written = write_summary(&summary, &prefix, args.plot)?;
    let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    println!("wrote {}", names.join(", "));
    Ok(())
}
