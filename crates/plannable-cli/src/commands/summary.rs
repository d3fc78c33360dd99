//! `plannable summary`.

use crate::exit::CliResult;
use clap::Args;
use plannable_core::fsutil::write_atomic;
use plannable_report::chart::{success_chart, svg_to_png};
use plannable_report::summary::summarise;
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
    let table = summary.table();
    let markdown = format!("{}\nConditions:\n{}", table.to_markdown(), summary.legend());
    print!("{markdown}");
    let with_ext = |ext: &str| PathBuf::from(format!("{}.{ext}", prefix.display()));
    write_atomic(&with_ext("md"), markdown.as_bytes())?;
    write_atomic(&with_ext("csv"), table.to_csv().as_bytes())?;
    crate::exit::write_json(&with_ext("json"), &summary)?;
    let mut written = vec![with_ext("md"), with_ext("csv"), with_ext("json")];
    if args.plot {
        let svg = success_chart(&summary, "Success per task (Wilson 95% intervals)");
        write_atomic(&with_ext("svg"), svg.as_bytes())?;
        written.push(with_ext("svg"));
        written.push(svg_to_png(&with_ext("svg"))?);
    }
    let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    println!("wrote {}", names.join(", "));
    Ok(())
}
