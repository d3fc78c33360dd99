//! `plannable plan`, with either critic.

use crate::exit::{flag, CliResult, Failure, UsageError, WithContext};
use crate::progress;
use clap::{Args, ValueEnum};
use plannable_model::{ModelSpec, PredictorChoice};
use plannable_plan::closed_loop::{LoopConfig, PlanEpisode};
use plannable_plan::model_run::{
    identify_world_model, run_model_condition, threads_per_job, ModelCondition,
};
use plannable_plan::run::{run_sim_condition, PlanReport, PlanSettings, RunScope, SimCondition};
use plannable_plan::world_model::WorldModelError;
use plannable_plan::{CemConfig, Feedback, GoalReset, ModelLoopConfig, TargetSpec, WorldModelSpec};
use plannable_results::EpisodeOutcome;
use plannable_results::{Condition, Shard};
use plannable_sim::{default_jobs, parse_task_list, PythonEnv};
use std::path::{Path, PathBuf};

/// What scores the candidates.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum CriticKind {
    /// The exact-dynamics reference: real-simulator rollouts, 7-d state distance.
    Sim,
    /// The learned world model: the checkpoint's encoder and predictor.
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

/// Where the learned critic's latent states come from.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum FeedbackKind {
    /// Encode the real observation (every --observe-every control steps).
    Mpc,
    /// Pure imagination: encode only the first observation.
    None,
}

/// The score's distance.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum DistanceKind {
    /// 1 - cosine similarity (the protocol's score).
    Cosine,
    /// Squared Euclidean distance.
    SquaredEuclidean,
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
    #[arg(long, default_value_t = plannable_core::protocol::EVAL_SEED_BASE)]
    seed_base: u64,
    /// Target: demonstration subgoals or the goal (final expert point).
    #[arg(long, value_enum, default_value = "subgoal")]
    target: TargetKind,
    /// Target lookahead L in control steps (subgoals).
    #[arg(long, default_value_t = 5)]
    lookahead: usize,
    /// Which reset the goal comes from (--target goal-image; default same).
    #[arg(long, value_enum)]
    goal_reset: Option<ResetKind>,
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
    #[command(flatten)]
    model: ModelArgs,
}

/// The learned critic's flags (`--critic model`).
#[derive(Args)]
struct ModelArgs {
    /// The predictor checkpoint folder written by `plannable train` (its
    /// config.json names the encoder and latents it was trained on), or
    /// `random-init:DIR` for the untrained control of that checkpoint's
    /// shape, encoder and statistics.
    #[arg(long, value_name = "DIR|random-init:DIR")]
    checkpoint: Option<ModelSpec>,
    /// Seed of the random-init predictor's weights.
    #[arg(long)]
    init_seed: Option<u64>,
    /// The encoder's weights folder (for checkpoints trained on a pretrained encoder's latents).
    #[arg(long, value_name = "DIR")]
    encoder_weights: Option<PathBuf>,
    /// Feedback: encode real observations (mpc) or imagine after the first (none).
    #[arg(long, value_enum)]
    feedback: Option<FeedbackKind>,
    /// With --feedback mpc, encode a new observation every N control steps, imagining in between.
    #[arg(long, value_name = "N")]
    observe_every: Option<usize>,
    /// The score's distance between imagined and target latents.
    #[arg(long, value_enum)]
    distance: Option<DistanceKind>,
    /// cpu, cuda or cuda:N (encoder and predictor).
    #[arg(long)]
    device: Option<String>,
    /// libtorch intra-op threads per worker job (default: cores / jobs, at least 1).
    #[arg(long)]
    threads: Option<usize>,
}

impl ModelArgs {
    /// The learned-critic flags that were given.
    fn given(&self) -> Vec<&'static str> {
        [
            ("--checkpoint", self.checkpoint.is_some()),
            ("--init-seed", self.init_seed.is_some()),
            ("--encoder-weights", self.encoder_weights.is_some()),
            ("--feedback", self.feedback.is_some()),
            ("--observe-every", self.observe_every.is_some()),
            ("--distance", self.distance.is_some()),
            ("--device", self.device.is_some()),
            ("--threads", self.threads.is_some()),
        ]
        .into_iter()
        .filter_map(|(flag, given)| given.then_some(flag))
        .collect()
    }
}

/// Runs the condition and reports where its results went.
pub fn run(venv: Option<&Path>, args: PlanArgs) -> CliResult {
    let tasks = parse_task_list(&args.tasks)?;
    let shard = Shard::parse(&args.shard).context("--shard")?;
    let cem = CemConfig {
        candidates: args.candidates,
        elites: args.elites,
        iterations: args.iterations,
        horizon: args.horizon,
        init_std: 1.0,
        warm_start: !args.no_warm_start,
    };
    cem.validate().map_err(flag)?;
    if args.max_steps == 0 || args.episodes == 0 {
        return Err(UsageError("--max-steps and --episodes must be at least 1".into()).into());
    }
    let target = match (args.target, args.goal_reset) {
        (TargetKind::Subgoal, Some(_)) => {
            return Err(UsageError(
                "--goal-reset applies to --target goal-image, not to subgoals".into(),
            )
            .into())
        }
        (TargetKind::Subgoal, None) => TargetSpec::Subgoal {
            lookahead: args.lookahead,
        },
        (TargetKind::GoalImage, reset) => TargetSpec::Goal {
            reset: match reset.unwrap_or(ResetKind::Same) {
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
    let plan = PlanSettings {
        budget: cem.budget(),
        target,
        cem,
        episode_loop: LoopConfig {
            max_steps: args.max_steps,
            plan_seed: args.plan_seed,
        },
        seed_base: args.seed_base,
    };
    let jobs = args.jobs.unwrap_or_else(default_jobs);
    let scope = RunScope {
        tasks,
        episodes: args.episodes,
        shard,
        jobs,
        video: None,
    };
    match args.critic {
        CriticKind::Sim => {
            let given = args.model.given();
            if !given.is_empty() {
                return Err(UsageError(format!(
                    "{} apply to --critic model, not to the exact-dynamics critic",
                    given.join(", ")
                ))
                .into());
            }
            let python = PythonEnv::discover(venv)?;
            let condition = SimCondition {
                critic: "sim",
                plan,
            };
            let hash = Condition::of(&condition).hash;
            announce(&hash, "exact dynamics", &condition.plan, &scope);
            let report = with_progress(|on_episode| {
                Ok(run_sim_condition(
                    &python, &scope, &condition, &out, on_episode,
                )?)
            })?;
            finish(&report, &out)
        }
        CriticKind::Model => run_model(venv, args.model, plan, &scope, &out),
    }
}

/// `--critic model`: load the world model once here (to check it and to
/// name the condition), then run the episodes, each worker with its own copy.
fn run_model(
    venv: Option<&Path>,
    m: ModelArgs,
    plan: PlanSettings,
    scope: &RunScope,
    out: &Path,
) -> CliResult {
    let spec = m.checkpoint.clone().ok_or_else(|| {
        UsageError(
            "--critic model needs --checkpoint DIR (a folder written by `plannable train`)".into(),
        )
    })?;
    if matches!(spec, ModelSpec::Trained(_)) && m.init_seed.is_some() {
        return Err(
            UsageError("--init-seed applies to --checkpoint random-init:DIR".into()).into(),
        );
    }
    let (checkpoint, predictor) = spec.resolve(m.init_seed.unwrap_or(0)).ok_or_else(|| {
        UsageError(
            "--checkpoint random-init plans with the encoder and statistics of a trained checkpoint: give random-init:DIR".into(),
        )
    })?;
    let checkpoint = checkpoint.to_path_buf();
    let model_loop = ModelLoopConfig {
        feedback: match m.feedback.unwrap_or(FeedbackKind::Mpc) {
            FeedbackKind::Mpc => Feedback::Mpc,
            FeedbackKind::None => Feedback::None,
        },
        observe_every: m.observe_every.unwrap_or(1),
        distance: match m.distance.unwrap_or(DistanceKind::Cosine) {
            DistanceKind::Cosine => plannable_model::Distance::Cosine,
            DistanceKind::SquaredEuclidean => plannable_model::Distance::SquaredEuclidean,
        },
    };
    model_loop.validate().map_err(flag)?;
    if m.threads == Some(0) {
        return Err(UsageError("--threads must be at least 1".into()).into());
    }
    let device =
        plannable_model::parse_device(m.device.as_deref().unwrap_or("cpu")).context("--device")?;
    let spec = WorldModelSpec {
        checkpoint,
        predictor,
        encoder_weights: m.encoder_weights,
        device,
    };
    let threads = m
        .threads
        .unwrap_or_else(|| threads_per_job(default_jobs(), scope.jobs));
    let world_model = identify_world_model(&spec, threads).map_err(|e| {
        let about_weights = matches!(
            e,
            WorldModelError::NeedsWeights { .. }
                | WorldModelError::NoWeights { .. }
                | WorldModelError::Encoder(_)
                | WorldModelError::EncoderMismatch { .. }
                | WorldModelError::WeightsMismatch { .. }
        );
        let failure = Failure::from(e);
        if about_weights {
            failure.context("--encoder-weights")
        } else {
            failure
        }
    })?;
    let python = PythonEnv::discover(venv)?;
    let condition = ModelCondition {
        critic: "model",
        world_model,
        model_loop,
        plan,
    };
    let hash = Condition::of(&condition).hash;
    let wm = &condition.world_model;
    let critic = format!(
        "learned model ({} {}, {} predictor {}, {}{})",
        wm.encoder,
        wm.tokens,
        match wm.predictor {
            PredictorChoice::Trained => "trained".to_string(),
            PredictorChoice::RandomInit { seed } => format!("random-init seed {seed}"),
        },
        &wm.checkpoint_sha256[..12],
        match condition.model_loop.feedback {
            Feedback::Mpc => format!("MPC every {}", condition.model_loop.observe_every),
            Feedback::None => "no feedback".to_string(),
        },
        format_args!(", {threads} libtorch threads per job"),
    );
    announce(&hash, &critic, &condition.plan, scope);
    let report = with_progress(|on_episode| {
        Ok(run_model_condition(
            &python, scope, &spec, threads, &condition, out, on_episode,
        )?)
    })?;
    finish(&report, out)
}

fn announce(hash: &str, critic: &str, plan: &PlanSettings, scope: &RunScope) {
    println!(
        "condition {hash}: {critic}, {}, CEM {} (candidates x rollout steps x iterations), {} tasks x {} episodes{}",
        plan.target.label(),
        plan.budget,
        scope.tasks.len(),
        scope.episodes,
        if scope.shard.count > 1 {
            format!(", shard {}/{}", scope.shard.index, scope.shard.count)
        } else {
            String::new()
        }
    );
}

/// Runs `body` with a progress bar fed by its per-episode callback.
fn with_progress(
    body: impl FnOnce(
        &mut dyn FnMut(&PlanEpisode, &EpisodeOutcome, usize, usize),
    ) -> CliResult<PlanReport>,
) -> CliResult<PlanReport> {
    let bar = progress::bar(0, "plan");
    let mut solved = 0;
    let report = body(&mut |ep, o, done, total| {
        solved += usize::from(o.success);
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        bar.set_message(format!("{solved} solved"));
        if let Some(why) = &o.omitted {
            bar.println(format!("omitted {} episode {}: {why}", ep.task, ep.episode));
        }
    })?;
    bar.finish_and_clear();
    Ok(report)
}

fn finish(report: &PlanReport, out: &Path) -> CliResult {
    let evaluated = report.ran - report.omitted;
    println!(
        "ran {} episodes ({} already in the file, {} omitted: expert failed): {}/{} solved",
        report.ran, report.skipped, report.omitted, report.successes, evaluated
    );
    println!("results in {}", out.display());
    Ok(())
}
