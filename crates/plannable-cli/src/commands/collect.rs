//! `plannable collect`.

use crate::exit::{CliResult, UsageError};
use crate::progress;
use clap::{Args, ValueEnum};
use plannable_collect::{collect, CollectConfig};
use plannable_collect::{Mode, RandomActions};
use plannable_sim::{default_jobs, parse_task_list, PythonEnv, RenderSettings};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// How random-mode actions are drawn.
#[derive(Clone, Copy, ValueEnum)]
enum RandomKind {
    /// Uniform in [-1, 1], independently per env step and dimension.
    Uniform,
    /// Standard Gaussian clipped to [-1, 1].
    Gaussian,
}

/// Arguments of `plannable collect`.
#[derive(Args)]
pub struct CollectArgs {
    /// Tasks and task sets, comma-separated (e.g. `main16`, `door-open,push`).
    #[arg(long)]
    tasks: String,
    /// Collection modes, comma-separated: `expert` (the scripted policy) and/or `random`.
    #[arg(long, default_value = "expert")]
    mode: String,
    /// Episodes per task for each mode.
    #[arg(long, default_value_t = 10)]
    episodes: u64,
    /// Episodes per task in random mode (default: --episodes).
    #[arg(long)]
    random_episodes: Option<u64>,
    /// Reset seed of episode 0; episode e uses seed-base + e. The evaluation
    /// episodes use 10000 + e, so collect training data with another base.
    #[arg(long, default_value_t = plannable_core::protocol::EVAL_SEED_BASE)]
    seed_base: u64,
    /// Env-step limit per episode (200 = 100 control steps).
    #[arg(long, default_value_t = plannable_core::protocol::EPISODE_ENV_STEPS)]
    max_steps: usize,
    /// Keep stepping after the first success, up to --max-steps.
    #[arg(long)]
    no_stop_on_success: bool,
    /// How random-mode actions are drawn.
    #[arg(long, value_enum, default_value = "uniform")]
    random_actions: RandomKind,
    /// Seed of the random-action streams.
    #[arg(long, default_value_t = 0)]
    action_seed: u64,
    /// Image size in pixels (square).
    #[arg(long, default_value_t = 256)]
    image_size: u32,
    /// MuJoCo camera.
    #[arg(long, default_value = "corner")]
    camera: String,
    /// Render with MuJoCo's default scene quality (multisampling, shadows,
    /// reflections: about ten times slower) instead of the fast settings.
    #[arg(long)]
    full_quality: bool,
    /// Parallel worker processes (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// The dataset folder (created, or resumed if it holds this collection).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

/// Collects, resuming what the folder already holds, and reports throughput.
pub fn run(venv: Option<&Path>, args: CollectArgs) -> CliResult {
    let tasks = parse_task_list(&args.tasks)?;
    let mut episodes = BTreeMap::new();
    for mode in args
        .mode
        .split(',')
        .map(str::trim)
        .filter(|m| !m.is_empty())
    {
        let (mode, n) = match mode {
            "expert" => (Mode::Expert, args.episodes),
            "random" => (
                Mode::Random,
                args.random_episodes.unwrap_or(args.episodes),
            ),
            other => {
                return Err(UsageError(format!(
                    "--mode `{other}` is not a collection mode (expected expert, random or expert,random)"
                ))
                .into())
            }
        };
        episodes.insert(mode, n);
    }
    if episodes.is_empty() {
        return Err(UsageError(
            "--mode names no collection mode (expected expert and/or random)".into(),
        )
        .into());
    }
    if args.max_steps == 0 || args.image_size == 0 {
        return Err(UsageError("--max-steps and --image-size must be at least 1".into()).into());
    }
    let cfg = CollectConfig {
        tasks: tasks.iter().map(|t| t.name().to_string()).collect(),
        episodes,
        seed_base: args.seed_base,
        max_steps: args.max_steps,
        stop_on_success: !args.no_stop_on_success,
        random_actions: match args.random_actions {
            RandomKind::Uniform => RandomActions::Uniform,
            RandomKind::Gaussian => RandomActions::Gaussian,
        },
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
