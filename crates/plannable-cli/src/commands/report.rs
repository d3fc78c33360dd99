//! `plannable report`: one HTML page for a folder of results.

use clap::Args;
use plannable_report::html::write_report;
use std::path::PathBuf;

use crate::exit::{CliResult, UsageError};

/// Arguments of `plannable report`.
#[derive(Args)]
pub struct ReportArgs {
    /// The folder of results (e.g. out/demo); index.html is written into it.
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// The page title.
    #[arg(long, default_value = "plannable results")]
    title: String,
}

/// Writes DIR/index.html showing every figure and table under DIR.
pub fn run(args: ReportArgs) -> CliResult {
    if !args.dir.is_dir() {
        return Err(UsageError(format!(
            "{}: not a folder; give the folder of results to index",
            args.dir.display()
        ))
        .into());
    }
    let path = write_report(&args.dir, &args.title)?;
    println!("wrote {}", path.display());
    Ok(())
}
