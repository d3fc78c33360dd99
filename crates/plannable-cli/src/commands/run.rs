//! `plannable run FILE [--scale demo|cpu|paper]`: an experiment file's
//! stages in order, each a `plannable` command run by this same binary.
//! Before anything runs, every stage's command line is parsed as the CLI
//! parses it (so a file naming a flag that does not exist fails at once,
//! and `--dry-run` checks a file without running it) and the plan is
//! printed with its estimated cost. Stages resume where they stopped; a
//! stage with `done_when` is skipped once that path exists. `--slurm`
//! writes the stages as a chain of sbatch jobs instead (crate::slurm).

use crate::exit::{CliResult, Failure, UsageError, WithContext};
use crate::experiment::{Experiment, PlannedStage, SCALES};
use crate::slurm::{shell_quote, write_slurm, SlurmSettings};
use clap::{Args, Parser};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// Arguments of `plannable run`.
#[derive(Args)]
pub struct RunArgs {
    /// The experiment file (experiments/*.toml).
    file: PathBuf,
    /// The scale: demo (minutes on 2 cores), cpu (about an hour on 2
    /// cores) or paper (the protocol's full counts, for GPUs).
    #[arg(long, default_value = "demo", value_parser = clap::builder::PossibleValuesParser::new(SCALES))]
    scale: String,
    /// The output folder (default: out/NAME-SCALE).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print the plan (stages, commands, estimated cost) and stop.
    #[arg(long)]
    dry_run: bool,
    /// Write the stages as Slurm jobs (OUT/slurm/submit.sh) instead of running them.
    #[arg(long)]
    slurm: bool,
    /// With --slurm, also submit them (sbatch must be on PATH).
    #[arg(long, requires = "slurm")]
    slurm_submit: bool,
    /// With --slurm, the partition.
    #[arg(long, requires = "slurm")]
    partition: Option<String>,
    /// With --slurm, GPUs per task.
    #[arg(long, value_name = "N", requires = "slurm")]
    gpus_per_task: Option<u32>,
    /// With --slurm, CPUs per task.
    #[arg(long, value_name = "N", default_value_t = 4)]
    cpus_per_task: u32,
    /// With --slurm, the time limit of every job.
    #[arg(long, default_value = "24:00:00")]
    time: String,
    /// With --slurm, array tasks (shards) of each closed-loop stage.
    #[arg(long, value_name = "N", default_value_t = 8, value_parser = crate::args::at_least_one::<usize>)]
    shards: usize,
}

/// Parses `args` as the CLI would (without running anything); the error is
/// clap's first line.
fn check_command(args: &[String]) -> Result<(), String> {
    if args.first().is_some_and(|a| a == "run") {
        return Err("a stage cannot run another experiment".into());
    }
    let line: Vec<std::ffi::OsString> = std::iter::once("plannable".into())
        .chain(args.iter().map(Into::into))
        .collect();
    let line = crate::commands::plan::critic_flag_as_subcommand(line)
        .map_err(|e| first_line(&e.to_string()))?;
    crate::Cli::try_parse_from(line)
        .map(drop)
        .map_err(|e| first_line(&e.to_string()))
}

fn first_line(text: &str) -> String {
    text.lines()
        .next()
        .unwrap_or_default()
        .trim_start_matches("error: ")
        .to_string()
}

/// The plan as printed: one line per stage, and the total estimate.
fn print_plan(exp: &Experiment, scale: &str, out: &Path, stages: &[PlannedStage]) {
    let total: f64 = stages.iter().filter_map(|s| s.minutes).sum();
    let unknown = stages.iter().filter(|s| s.minutes.is_none()).count();
    println!(
        "experiment {} ({}{}), scale {scale}, {} stages into {}; estimated {:.0} min{}",
        exp.name,
        exp.title,
        exp.protocol
            .as_deref()
            .map_or(String::new(), |p| format!("; {p}")),
        stages.len(),
        out.display(),
        total,
        if unknown > 0 {
            format!(" plus {unknown} stages without an estimate")
        } else {
            String::new()
        }
    );
    for (i, s) in stages.iter().enumerate() {
        let done = s.done_when.as_ref().is_some_and(|p| p.exists());
        println!(
            "  {}. {} ({}{}): plannable {}",
            i + 1,
            s.name,
            s.minutes
                .map_or("no estimate".to_string(), |m| format!("~{m} min")),
            if done { ", done" } else { "" },
            s.args
                .iter()
                .map(|a| shell_quote(a))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
}

/// Runs, plans or writes the experiment.
pub fn run(venv: Option<&Path>, args: RunArgs) -> CliResult {
    let exp = Experiment::read(&args.file)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("out/{}-{}", exp.name, args.scale)));
    let stages = exp
        .plan(&args.scale, &out)
        .map_err(|e| UsageError(format!("{}: {e}", args.file.display())))?;
    for stage in &stages {
        check_command(&stage.args).map_err(|e| {
            UsageError(format!(
                "{}: stage {:?}: {e}",
                args.file.display(),
                stage.name
            ))
        })?;
    }
    print_plan(&exp, &args.scale, &out, &stages);
    if args.dry_run {
        return Ok(());
    }
    let binary = std::env::current_exe().context("the plannable binary's path")?;
    if args.slurm {
        let settings = SlurmSettings {
            partition: args.partition,
            gpus_per_task: args.gpus_per_task,
            cpus_per_task: args.cpus_per_task,
            time: args.time,
            shards: args.shards,
            binary,
            workdir: std::env::current_dir().context("the working folder")?,
        };
        let dir = out.join("slurm");
        let submit = write_slurm(&dir, &exp.name, &stages, &settings)
            .context(format!("--out {}", out.display()))?;
        println!(
            "wrote the Slurm jobs; submit them with {}",
            submit.display()
        );
        if args.slurm_submit {
            let status = Command::new("bash")
                .arg(&submit)
                .status()
                .context("running submit.sh")?;
            if !status.success() {
                return Err(Failure::runtime(anyhow::anyhow!(
                    "{} failed ({status}); is sbatch on PATH?",
                    submit.display()
                )));
            }
        }
        return Ok(());
    }
    std::fs::create_dir_all(&out).context(format!("--out {}", out.display()))?;
    let start = Instant::now();
    for (i, stage) in stages.iter().enumerate() {
        let header = format!("== {}/{} {}", i + 1, stages.len(), stage.name);
        if stage.done_when.as_ref().is_some_and(|p| p.exists()) {
            println!("{header}: done, skipped");
            continue;
        }
        println!("{header} ({:.0} s so far)", start.elapsed().as_secs_f64());
        let mut cmd = Command::new(&binary);
        if let Some(venv) = venv {
            cmd.arg("--venv").arg(venv);
        }
        let status = cmd.args(&stage.args).status().context("starting a stage")?;
        if !status.success() {
            return Err(Failure::runtime(anyhow::anyhow!(
                "stage {:?} of {} failed ({status}); rerun the same command to resume",
                stage.name,
                args.file.display()
            )));
        }
    }
    println!(
        "experiment {} finished in {:.0} s; results in {}",
        exp.name,
        start.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}
