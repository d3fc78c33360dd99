//! `plannable collect`.

use crate::args::{at_least_one, tasks, Tasks};
use crate::exit::CliResult;
use crate::progress;
use clap::Args;
use plannable_collect::{collect, CollectConfig, Mode, RandomActions};
use plannable_sim::{default_jobs, PythonEnv, RenderSettings};
use std::path::{Path, PathBuf};

/// Arguments of `plannable collect`.
#[derive(Args)]
pub struct CollectArgs {
    /// Tasks and task sets, comma-separated (e.g. `main16`, `door-open,push`;
    /// `plannable tasks` lists them).
    #[arg(long, value_name = "TASKS", value_parser = tasks)]
    tasks: Tasks,
    /// Collection modes, comma-separated: `expert` (the scripted policy) and/or `random`.
    #[arg(
        long,
        value_enum,
        value_name = "MODE,...",
        value_delimiter = ',',
        default_values_t = [Mode::Expert]
    )]
    mode: Vec<Mode>,
    /// Episodes per task for each mode.
    #[arg(long, value_name = "N", default_value_t = 10)]
    episodes: u64,
    /// Episodes per task in random mode (default: --episodes).
    #[arg(long, value_name = "N")]
    random_episodes: Option<u64>,
    /// Reset seed of episode 0; episode e uses seed-base + e. The evaluation
    /// episodes use 10000 + e, so collect training data with another base.
    #[arg(long, default_value_t = CollectConfig::default().seed_base)]
    seed_base: u64,
    /// Env-step limit per episode (200 = 100 control steps).
    #[arg(long, value_name = "N", default_value_t = CollectConfig::default().max_steps, value_parser = at_least_one::<usize>)]
    max_steps: usize,
    /// Keep stepping after the first success, up to --max-steps.
    #[arg(long)]
    no_stop_on_success: bool,
    /// How random-mode actions are drawn.
    #[arg(long, value_enum, default_value_t = CollectConfig::default().random_actions)]
    random_actions: RandomActions,
    /// Seed of the random-action streams.
    #[arg(long, default_value_t = CollectConfig::default().action_seed)]
    action_seed: u64,
    /// Image size in pixels (square).
    #[arg(long, value_name = "PIXELS", default_value_t = RenderSettings::default().width, value_parser = at_least_one::<u32>)]
    image_size: u32,
    /// MuJoCo camera.
    #[arg(long, default_value_t = RenderSettings::default().camera)]
    camera: String,
    /// Render with MuJoCo's default scene quality (multisampling, shadows,
    /// reflections: about ten times slower) instead of the fast settings.
    #[arg(long)]
    full_quality: bool,
    /// Parallel worker processes (default: the number of cores).
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// The dataset folder (created, or resumed if it holds this collection).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

/// Collects, resuming what the folder already holds, and reports throughput.
pub fn run(venv: Option<&Path>, args: CollectArgs) -> CliResult {
    let tasks = args.tasks.0;
    let episodes = args
        .mode
        .iter()
        .map(|&mode| match mode {
            Mode::Expert => (mode, args.episodes),
            Mode::Random => (mode, args.random_episodes.unwrap_or(args.episodes)),
        })
        .collect();
    let cfg = CollectConfig {
        tasks: tasks.iter().map(|t| t.name().to_string()).collect(),
        episodes,
        seed_base: args.seed_base,
        max_steps: args.max_steps,
        stop_on_success: !args.no_stop_on_success,
        random_actions: args.random_actions,
        action_seed: args.action_seed,
        render: RenderSettings {
            width: args.image_size,
            height: args.image_size,
            camera: args.camera.clone(),
            fast: !args.full_quality,
        },
    };
    let python = PythonEnv::discover(venv)?;
    let jobs = args.jobs.unwrap_or_else(default_jobs);
    let bar = progress::bar(0, "collect");
    let report = collect(&python, &tasks, &cfg, &args.out, jobs, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    println!(
        "collected {} episodes ({} already present, {} planned) into {}",
        report.collected,
        report.skipped,
        report.planned,
        args.out.display()
    );
    if report.expert_failures > 0 {
        println!(
            "note: the scripted expert failed {} of this run's expert episodes (kept, marked plannable/expert_success = false)",
            report.expert_failures
        );
    }
    println!(
        "throughput: {:.2} episodes/s, {:.0} env steps/s, {:.0} frames/s ({} jobs, {:.1} s)",
        report.episodes_per_second(),
        report.env_steps_per_second(),
        report.frames_per_second(),
        jobs,
        report.seconds
    );
    Ok(())
}
