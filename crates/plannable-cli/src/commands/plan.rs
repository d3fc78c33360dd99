//! `plannable plan`.

use crate::exit::UsageError;
use crate::progress;
use clap::{Args, ValueEnum};
use plannable_plan::closed_loop::LoopConfig;
use plannable_plan::run::{run_sim_condition, SimCondition};
use plannable_plan::{CemConfig, Condition, GoalReset, Shard, TargetSpec};
use plannable_sim::{default_jobs, parse_task_list, PythonEnv};
use std::path::{Path, PathBuf};

/// What scores the candidates.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum CriticKind {
    /// The exact-dynamics reference: real-simulator rollouts, 7-d state distance.
    Sim,
    /// The learned world model (encoder + predictor checkpoint).
    Model,
}

/// Where targets come from.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum TargetKind {
    /// The expert state `--lookahead` control steps past the nearest one.
    Subgoal,
    /// The final point of an expert rollout.
    GoalImage,
}

/// Which reset a goal comes from.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ResetKind {
    /// The episode's own reset.
    Same,
    /// Another reset of the task (the next episode's seed).
    Other,
}

/// Arguments of `plannable plan`.
#[derive(Args)]
pub struct PlanArgs {
    /// The critic that scores candidates.
    #[arg(long, value_enum, default_value = "sim")]
    critic: CriticKind,
    /// Tasks and task sets, comma-separated (e.g. `main16`).
    #[arg(long)]
    tasks: String,
    /// Evaluation episodes per task (e = 0..N, reset seed seed-base + e).
    #[arg(long, default_value_t = 20)]
    episodes: u64,
    /// Reset seed of episode 0.
    #[arg(long, default_value_t = plannable_data::seeding::DEFAULT_SEED_BASE)]
    seed_base: u64,
    /// Target: demonstration subgoals or the goal (final expert point).
    #[arg(long, value_enum, default_value = "subgoal")]
    target: TargetKind,
    /// Target lookahead L in control steps (subgoals).
    #[arg(long, default_value_t = 5)]
    lookahead: usize,
    /// Which reset the goal comes from (--target goal-image).
    #[arg(long, value_enum, default_value = "same")]
    goal_reset: ResetKind,
    /// Rollout horizon K: control steps (blocks of two env actions) per candidate.
    #[arg(long, default_value_t = 5)]
    horizon: usize,
    /// CEM candidates per iteration.
    #[arg(long, default_value_t = 100)]
    candidates: usize,
    /// CEM elites.
    #[arg(long, default_value_t = 10)]
    elites: usize,
    /// CEM iterations per decision.
    #[arg(long, default_value_t = 3)]
    iterations: usize,
    /// Start every decision from zero instead of the shifted previous solution.
    #[arg(long)]
    no_warm_start: bool,
    /// Env-action limit per episode.
    #[arg(long, default_value_t = 200)]
    max_steps: usize,
    /// Seed of the planner's random streams.
    #[arg(long, default_value_t = 0)]
    plan_seed: u64,
    /// Parallel worker processes (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Run only this deterministic slice of the episodes, i/n with 0 <= i < n.
    #[arg(long, default_value = "0/1")]
    shard: String,
    /// The results file (JSONL, one line per episode); a rerun resumes it.
    #[arg(long, value_name = "FILE", required_unless_present = "resume")]
    out: Option<PathBuf>,
    /// Resume this existing results file (same as --out, but it must exist).
    #[arg(long, value_name = "FILE", conflicts_with = "out")]
    resume: Option<PathBuf>,
}

/// Runs the condition and reports where its results went.
pub fn run(venv: Option<&Path>, args: PlanArgs) -> anyhow::Result<()> {
    if args.critic == CriticKind::Model {
        return Err(UsageError(
            "--critic model needs the learned predictor, which this build does not have yet; use --critic sim (the exact-dynamics reference)".into(),
        )
        .into());
    }
    let tasks = parse_task_list(&args.tasks)?;
    let shard = Shard::parse(&args.shard)?;
    let cem = CemConfig {
        candidates: args.candidates,
        elites: args.elites,
        iterations: args.iterations,
        horizon: args.horizon,
        init_std: 1.0,
        warm_start: !args.no_warm_start,
    };
    cem.validate().map_err(UsageError)?;
    if args.max_steps == 0 || args.episodes == 0 {
        return Err(UsageError("--max-steps and --episodes must be at least 1".into()).into());
    }
    let target = match args.target {
        TargetKind::Subgoal => TargetSpec::Subgoal {
            lookahead: args.lookahead,
        },
        TargetKind::GoalImage => TargetSpec::Goal {
            reset: match args.goal_reset {
                ResetKind::Same => GoalReset::Same,
                ResetKind::Other => GoalReset::Other,
            },
        },
    };
    let out = match (&args.out, &args.resume) {
        (Some(out), _) => out.clone(),
        (None, Some(resume)) if resume.is_file() => resume.clone(),
        (None, Some(resume)) => {
            return Err(UsageError(format!(
                "--resume {} does not exist; start a run with --out",
                resume.display()
            ))
            .into())
        }
        (None, None) => unreachable!("clap requires --out or --resume"),
    };
    let condition = SimCondition {
        critic: "sim",
        budget: cem.budget(),
        target,
        cem,
        episode_loop: LoopConfig {
            max_steps: args.max_steps,
            plan_seed: args.plan_seed,
        },
        seed_base: args.seed_base,
    };
    let python = PythonEnv::discover(venv)?;
    let jobs = args.jobs.unwrap_or_else(default_jobs);
    println!(
        "condition {}: exact dynamics, {}, CEM {} (candidates x rollout steps x iterations), {} tasks x {} episodes{}",
        Condition::of(&condition).hash,
        condition.target.label(),
        condition.budget,
        tasks.len(),
        args.episodes,
        if shard.count > 1 {
            format!(", shard {}/{}", shard.index, shard.count)
        } else {
            String::new()
        }
    );
    let bar = progress::bar(0, "plan");
    let mut solved = 0;
    let report = run_sim_condition(
        &python,
        &tasks,
        args.episodes,
        shard,
        jobs,
        &condition,
        &out,
        |ep, o, done, total| {
            solved += usize::from(o.success);
            bar.set_length(total as u64);
            bar.set_position(done as u64);
            bar.set_message(format!("{solved} solved"));
            if let Some(why) = &o.omitted {
                bar.println(format!("omitted {} episode {}: {why}", ep.task, ep.episode));
            }
        },
    )?;
    bar.finish_and_clear();
    let evaluated = report.ran - report.omitted;
    println!(
        "ran {} episodes ({} already in the file, {} omitted: expert failed): {}/{} solved",
        report.ran, report.skipped, report.omitted, report.successes, evaluated
    );
    println!("results in {}", out.display());
    Ok(())
}
