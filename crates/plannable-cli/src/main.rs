//! `plannable`: the command-line face of the toolkit. Argument parsing,
//! progress and error reporting only; the work happens in the library crates.

mod args;
mod commands;
mod exit;
mod experiment;
mod progress;
mod slurm;

use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// Latent world models on frozen visual encoders: collect Meta-World episodes,
/// encode them, train a predictor, measure its plannable range, and plan.
#[derive(Parser)]
#[command(name = "plannable", version, about, long_about = None)]
struct Cli {
    /// The Python virtualenv holding Meta-World (default: $PLANNABLE_VENV, else
    /// the checkout's .venv/).
    #[arg(long, global = true, value_name = "DIR")]
    venv: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Check the installation: Python, Meta-World, MuJoCo, rendering, libtorch, CUDA.
    Doctor,
    /// List the 50 Meta-World v3 tasks and the named task sets.
    Tasks,
    /// Run the expert gate: the scripted expert's success rate per task.
    Gate(commands::gate::GateArgs),
    /// Collect rendered episodes (scripted expert or random actions) into a LeRobot v3 dataset.
    Collect(commands::collect::CollectArgs),
    /// Describe a LeRobot dataset (v2.0, v2.1 or v3.0): version, fps, features, cameras.
    Inspect(commands::inspect::InspectArgs),
    /// Encode a collected dataset with a frozen encoder into a latent cache.
    Encode(commands::encode::EncodeArgs),
    /// Convert an official encoder checkpoint (.pt/.pth/.npz) into a weights folder.
    ConvertWeights(commands::convert::ConvertArgs),
    /// Train the action-conditioned predictor on a latent cache.
    Train(commands::train::TrainArgs),
    /// Train the built-in proposal policy (flow-matching action chunks on
    /// state and task, by behaviour cloning; not a VLA) on a collected dataset.
    TrainPolicy(commands::train_policy::TrainPolicyArgs),
    /// Serve a built-in policy over openpi's websocket protocol (for `plan
    /// --policy ws://HOST:PORT` and openpi's own clients).
    ServePolicy(commands::serve_policy::ServePolicyArgs),
    /// The plannable range: expert percentile by target lookahead, P*, dispersion.
    Range(commands::range::RangeArgs),
    /// Action identification: is the recorded action sequence imagined closest to the real future?
    Identify(commands::identify::IdentifyArgs),
    /// Prediction error in mm: the object position decoded from imagined states, against baselines.
    Probe(commands::probe::ProbeArgs),
    /// Plan in closed loop with CEM + MPC and append one result line per
    /// episode: `plan sim` (exact dynamics, the default) or `plan model`.
    Plan(Box<commands::plan::PlanArgs>),
    /// Combine results files of one condition (e.g. the shards of a run).
    Merge(commands::merge::MergeArgs),
    /// Success per task and pooled, with Wilson 95% intervals, by task group.
    Summary(commands::summary::SummaryArgs),
    /// Pair two conditions episode by episode: gains/losses, McNemar, sign test, task bootstrap.
    Compare(commands::compare::CompareArgs),
    /// One HTML page (index.html) showing every figure and table under a results folder.
    Report(commands::report::ReportArgs),
    /// Run an experiment file's stages in order (experiments/*.toml), or
    /// write them as Slurm jobs.
    Run(commands::run::RunArgs),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(commands::bench::BenchCommand),
}

/// `plannable ... | head` ends quietly when the reader closes the pipe, as
/// Unix tools do. Rust ignores SIGPIPE (so that a closed pipe to a simulator
/// worker is an error the pool handles, not a silent death), and `print!`
/// then panics on a closed stdout: that panic, and only that one, exits
/// with status 141 (128 + SIGPIPE, what a shell reports for a tool the
/// signal ended) and no message. Every other panic is reported as before.
fn quiet_on_closed_stdout() {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or_default();
        if message.starts_with("failed printing to stdout") && message.contains("Broken pipe") {
            std::process::exit(141);
        }
        report(info);
    }));
}

/// Makes libtorch's OpenMP threads sleep at their barriers instead of
/// spinning: unless `OMP_WAIT_POLICY` is set, re-executes this program with
/// `OMP_WAIT_POLICY=PASSIVE` (libgomp reads it once, when libtorch loads,
/// before `main`). Spinning threads on a machine with more runnable threads
/// than cores (other work, the simulator worker, several jobs) hold a core
/// while the thread they wait for is descheduled: with two threads on two
/// busy cores a training step took 30 times as long as with one (see
/// docs/bench.md, "Predictor"). The child processes (simulator workers, the
/// benchmarks' PyTorch references) inherit the setting.
fn passive_openmp() {
    if std::env::var_os("OMP_WAIT_POLICY").is_some() {
        return;
    }
    #[cfg(unix)]
    if let Ok(exe) = std::env::current_exe() {
        use std::os::unix::process::CommandExt;
        // `exec` returns only on failure; then run on as we are.
        let _ = std::process::Command::new(exe)
            .args(std::env::args_os().skip(1))
            .env("OMP_WAIT_POLICY", "PASSIVE")
            .exec();
    }
}

fn main() -> std::process::ExitCode {
    passive_openmp();
    quiet_on_closed_stdout();
    let args = commands::plan::critic_flag_as_subcommand(std::env::args_os().collect())
        .unwrap_or_else(|e| e.exit());
    let cli = Cli::parse_from(args);
    progress::init_logging();
    let venv = cli.venv.as_deref();
    let result = match cli.command {
        Command::Doctor => commands::doctor::run(venv),
        Command::Tasks => commands::tasks::run(),
        Command::Gate(args) => commands::gate::run(venv, args),
        Command::Collect(args) => commands::collect::run(venv, args),
        Command::Encode(args) => commands::encode::run(args),
        Command::Inspect(args) => commands::inspect::run(args),
        Command::ConvertWeights(args) => commands::convert::run(venv, args),
        Command::Train(args) => commands::train::run(args),
        Command::TrainPolicy(args) => commands::train_policy::run(args),
        Command::ServePolicy(args) => commands::serve_policy::run(args),
        Command::Range(args) => commands::range::run(args),
        Command::Identify(args) => commands::identify::run(args),
        Command::Probe(args) => commands::probe::run(args),
        Command::Plan(args) => commands::plan::run(venv, *args),
        Command::Merge(args) => commands::merge::run(args),
        Command::Summary(args) => commands::summary::run(args),
        Command::Compare(args) => commands::compare::run(args),
        Command::Report(args) => commands::report::run(args),
        Command::Bench(cmd) => commands::bench::run(venv, cmd),
        Command::Run(args) => commands::run::run(venv, args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("error: {}", failure.message());
            failure.exit_code()
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::{CommandFactory, Parser};

    #[test]
    fn the_command_line_definition_is_consistent() {
        super::Cli::command().debug_assert();
    }

    #[test]
    fn every_default_value_parses() {
        for line in [
            "gate",
            "collect --tasks reach --out d",
            "encode --dataset d --out c",
            "train --latents c --out m",
            "plan sim --tasks reach --out r",
            "plan model --tasks reach --checkpoint m --out r",
            "bench sim",
            "bench plan",
            "bench control-step",
            "bench encoder --encoder pixels",
        ] {
            let args = std::iter::once("plannable").chain(line.split(' '));
            if let Err(e) = super::Cli::try_parse_from(args) {
                panic!("{line}: {e}");
            }
        }
    }
}
