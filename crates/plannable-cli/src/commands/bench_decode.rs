//! `plannable bench decode`: frames/s of decoding a LeRobot dataset's
//! videos (`read_frames`, the system ffmpeg) beside PyAV in-process, round
//! by round.

use crate::args::at_least_one;
use crate::exit::CliResult;
use clap::Args;
use plannable_bench::decode::{time_pyav, time_read_frames, video_cameras, DecodeTiming};
use plannable_data::lerobot::LeRobotDataset;
use plannable_encoders::python_tools::PythonTools;
use plannable_sim::PythonEnv;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Arguments of `plannable bench decode`.
#[derive(Args)]
pub struct DecodeBenchArgs {
    /// The LeRobot dataset whose video cameras are decoded (every episode).
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// Timed passes over the dataset per round and side.
    #[arg(long, value_name = "N", default_value_t = 3, value_parser = at_least_one::<usize>)]
    repeats: usize,
    /// Rounds, each timing plannable then PyAV.
    #[arg(long, value_name = "N", default_value_t = 2, value_parser = at_least_one::<usize>)]
    rounds: usize,
    /// Only plannable's decoding (no PyAV reference).
    #[arg(long)]
    no_reference: bool,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// What `--out` records.
#[derive(Serialize)]
struct Report {
    dataset: PathBuf,
    cameras: Vec<String>,
    cpu: plannable_core::cpu::CpuReport,
    plannable: Vec<DecodeTiming>,
    pyav: Vec<DecodeTiming>,
}

/// Frames/s of the timings together.
fn rate(timings: &[DecodeTiming]) -> (f64, f64) {
    let frames: usize = timings.iter().map(|t| t.frames).sum();
    let spans: usize = timings.iter().map(|t| t.spans).sum();
    let seconds: f64 = timings.iter().map(|t| t.seconds).sum();
    (
        frames as f64 / seconds.max(1e-12),
        1e3 * seconds / spans.max(1) as f64,
    )
}

/// Runs the benchmark and prints its table.
pub fn run(venv: Option<&Path>, args: DecodeBenchArgs) -> CliResult {
    let ds = LeRobotDataset::open(&args.dataset)?;
    let cameras = video_cameras(&ds);
    if cameras.is_empty() {
        return Err(crate::exit::UsageError(format!(
            "{}: the dataset has no video feature to decode",
            args.dataset.display()
        ))
        .into());
    }
    let tools = (!args.no_reference)
        .then(|| -> CliResult<PythonTools> {
            Ok(PythonTools {
                python: PythonEnv::discover(venv)?.python,
                path: PythonEnv::source_root().join("python"),
            })
        })
        .transpose()?;
    let cpu = plannable_core::cpu::detect();
    println!("{}", cpu.line());
    let (mut plannable, mut pyav) = (Vec::new(), Vec::new());
    for _ in 0..args.rounds {
        plannable.push(time_read_frames(&ds, args.repeats)?);
        if let Some(tools) = &tools {
            pyav.push(time_pyav(tools, &args.dataset, args.repeats)?);
        }
    }
    println!(
        "Decoding {} ({} episodes x {} video cameras), {} rounds of {} passes, taking turns:",
        args.dataset.display(),
        ds.episodes().len(),
        cameras.len(),
        args.rounds,
        args.repeats
    );
    println!("| decoder | frames/s | ms per episode and camera |");
    println!("|---|---:|---:|");
    let (fps, ms) = rate(&plannable);
    println!("| plannable read_frames (ffmpeg) | {fps:.0} | {ms:.1} |");
    if !pyav.is_empty() {
        let (fps, ms) = rate(&pyav);
        println!("| PyAV in-process | {fps:.0} | {ms:.1} |");
    }
    let report = Report {
        dataset: args.dataset,
        cameras,
        cpu,
        plannable,
        pyav,
    };
    super::bench::write_json(args.out.as_deref(), &report)
}
