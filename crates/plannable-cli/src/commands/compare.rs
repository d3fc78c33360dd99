//! `plannable compare`.

use crate::exit::{CliResult, UsageError};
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
    /// Also write the comparison as JSON to this file, and the printed
    /// headline and per-task table as Markdown beside it (FILE with the
    /// extension `.md`, which `plannable report` shows).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// Pairs the episodes, prints the statistics and the per-task table.
pub fn run(args: CompareArgs) -> CliResult {
    let a = read_records(&args.a)?;
    let b = read_records(&args.b)?;
    let cmp = compare(&a, &b).map_err(|e| UsageError(e.to_string()))?;
    let markdown = format!("{}\n{}", cmp.headline(), cmp.table().to_markdown());
    // The files first: a reader that closes stdout early loses no file.
    let written = match &args.out {
        Some(out) => {
            let md = out.with_extension("md");
            if md == *out {
                return Err(UsageError(format!(
                    "--out {}: expected a JSON file name (its Markdown goes beside it as .md)",
                    out.display()
                ))
                .into());
            }
            crate::exit::write_json(out, &cmp)?;
            plannable_core::fsutil::write_atomic(&md, markdown.as_bytes())?;
            Some(format!("wrote {} and {}", out.display(), md.display()))
        }
        None => None,
    };
    print!("{markdown}");
    if let Some(written) = written {
        println!("{written}");
    }
    Ok(())
}
