//! `plannable plan sim|model|policy`: closed-loop planning with the
//! exact-dynamics or the learned critic (searching with CEM or selecting
//! among a policy's proposals), or the proposal policy alone. Each is a
//! subcommand, so clap refuses the
//! flags that do not apply to it; `plan --critic sim|model` (the spelling
//! scripts use) is read as the subcommand it names, and `plan` alone as
//! `plan sim` ([`critic_flag_as_subcommand`]).

use crate::args::{at_least_one, tasks, CemArgs, Tasks};
use crate::exit::{flag, CliResult, Failure, UsageError, WithContext};
use crate::progress;
use clap::{Args, Subcommand, ValueEnum};
use plannable_core::protocol::{EPISODE_ENV_STEPS, EVAL_SEED_BASE};
use plannable_model::{Distance, ModelSpec, PredictorChoice};
use plannable_plan::closed_loop::{LoopConfig, PlanEpisode};
use plannable_plan::model_run::{
    identify_world_model, run_model_condition, threads_per_job, ModelCondition,
};
use plannable_plan::run::{run_sim_condition, PlanReport, PlanSettings, RunScope, SimCondition};
use plannable_plan::select::{ControllerSpec, PolicyBaseline};
use plannable_plan::video::VideoSettings;
use plannable_plan::world_model::WorldModelError;
use plannable_plan::{Feedback, GoalReset, ModelLoopConfig, TargetSpec, WorldModelSpec};
use plannable_policy::wire::ObservationKeys;
use plannable_policy::{PolicyIdentity, PolicySpec};
use plannable_results::EpisodeOutcome;
use plannable_results::{Condition, Shard};
use plannable_sim::{default_jobs, PythonEnv};
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// Arguments of `plannable plan`: the critic, as a subcommand.
#[derive(Args)]
#[command(
    subcommand_required = true,
    after_help = "`plan --critic sim|model FLAGS` is the same as `plan sim|model FLAGS`, \
                  and `plan FLAGS` is `plan sim FLAGS`."
)]
pub struct PlanArgs {
    #[command(subcommand)]
    critic: PlanCommand,
}

/// The critic that scores the candidates.
#[derive(Subcommand)]
enum PlanCommand {
    /// The exact-dynamics reference: real-simulator rollouts, scored by the
    /// 7-d state distance to the target.
    Sim(SimPlanArgs),
    /// The learned world model: the checkpoint's encoder and predictor,
    /// scored in latent space.
    Model(ModelPlanArgs),
    /// The proposal policy alone (the selection baselines): no critic
    /// chooses; the executed block is scored by exact dynamics for the trace.
    Policy(PolicyPlanArgs),
}

/// `plan --critic sim|model FLAGS` as `plan sim|model FLAGS`, and `plan
/// FLAGS` without a critic as `plan sim FLAGS`; any other command line
/// (`plan` alone, `plan --help`) as it is. Only the global `--venv DIR` may
/// come before `plan`. A `--critic` that names neither critic is refused.
pub fn critic_flag_as_subcommand(mut args: Vec<OsString>) -> Result<Vec<OsString>, clap::Error> {
    let mut i = 1;
    loop {
        match args.get(i).and_then(|a| a.to_str()) {
            Some("--venv") => i += 2,
            Some(a) if a.starts_with("--venv=") => i += 1,
            Some("plan") => break,
            _ => return Ok(args),
        }
    }
    let at = i + 1;
    match args.get(at).map(|a| a.to_str()) {
        None => return Ok(args),
        Some(Some(first))
            if PlanCommand::has_subcommand(first) || ["help", "-h", "--help"].contains(&first) =>
        {
            return Ok(args)
        }
        Some(_) => {}
    }
    let critic = args[at..]
        .iter()
        .position(|a| a == "--critic" || a.to_str().is_some_and(|a| a.starts_with("--critic=")))
        .map(|k| at + k);
    let name = match critic {
        None => OsString::from("sim"),
        Some(k) => {
            let flag = args.remove(k);
            match flag.to_str().and_then(|f| f.strip_prefix("--critic=")) {
                Some(name) => name.into(),
                None if k < args.len() => args.remove(k),
                // `--critic` without a value: left for clap to refuse.
                None => {
                    args.insert(k, flag);
                    OsString::from("sim")
                }
            }
        }
    };
    if !name.to_str().is_some_and(PlanCommand::has_subcommand) {
        return Err(clap::Error::raw(
            clap::error::ErrorKind::InvalidValue,
            format!(
                "invalid value '{}' for '--critic': expected sim, model or policy\n",
                name.to_string_lossy()
            ),
        ));
    }
    args.insert(at, name);
    Ok(args)
}

/// Where targets come from.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum TargetKind {
    /// The demonstration state --lookahead control steps past the nearest one.
    Subgoal,
    /// The final point of an expert rollout.
    GoalImage,
}

/// What both critics take: the episodes, the target, the search and the
/// results file.
#[derive(Args)]
struct RunArgs {
    /// Tasks and task sets, comma-separated (e.g. `main16`, `door-open,push`;
    /// `plannable tasks` lists them).
    #[arg(long, value_name = "TASKS", value_parser = tasks)]
    tasks: Tasks,
    /// Evaluation episodes per task (e = 0..N, reset seed seed-base + e).
    #[arg(long, value_name = "N", default_value_t = 20, value_parser = at_least_one::<u64>)]
    episodes: u64,
    /// Reset seed of episode 0.
    #[arg(long, default_value_t = EVAL_SEED_BASE)]
    seed_base: u64,
    /// Target: demonstration subgoals or the goal (final expert point).
    #[arg(long, value_enum, default_value_t = TargetKind::Subgoal)]
    target: TargetKind,
    /// Target lookahead L in control steps (subgoals).
    #[arg(long, value_name = "L", default_value_t = 5)]
    lookahead: usize,
    /// Which reset the goal comes from (--target goal-image; default same).
    #[arg(long, value_enum)]
    goal_reset: Option<GoalReset>,
    #[command(flatten)]
    cem: CemArgs,
    /// Env-action limit per episode (200 = 100 control steps).
    #[arg(long, value_name = "N", default_value_t = EPISODE_ENV_STEPS, value_parser = at_least_one::<usize>)]
    max_steps: usize,
    /// Seed of the planner's random streams (one per task and episode).
    #[arg(long, default_value_t = 0)]
    plan_seed: u64,
    /// Parallel worker processes (default: the number of cores).
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// Run only this deterministic slice of the episodes, i/n with 0 <= i < n
    /// (default: all of them, 0/1).
    #[arg(long, value_name = "I/N", value_parser = Shard::parse)]
    shard: Option<Shard>,
    /// The results file (JSONL, one line per episode); a rerun resumes it.
    #[arg(long, value_name = "FILE", required_unless_present = "resume")]
    out: Option<PathBuf>,
    /// Resume this existing results file (same as --out, but it must exist).
    #[arg(long, value_name = "FILE", conflicts_with = "out", value_parser = existing_file)]
    resume: Option<PathBuf>,
    /// Film episodes into MP4 files in this folder (TASK-eE.mp4): the camera
    /// beside the current target's demonstration frame, with the step, the
    /// plan's score and the 7-d distances to the goal and the target.
    #[arg(long, value_name = "DIR")]
    video: Option<PathBuf>,
    /// With --video, film episodes 0..N of every task.
    #[arg(long, value_name = "N", default_value_t = 1, requires = "video", value_parser = at_least_one::<u64>)]
    video_episodes: u64,
}

/// A `--resume` file, which must exist.
fn existing_file(path: &str) -> Result<PathBuf, UsageError> {
    let path = PathBuf::from(path);
    if path.is_file() {
        Ok(path)
    } else {
        Err(UsageError(
            "no such results file; start a run with --out".into(),
        ))
    }
}

impl RunArgs {
    /// The plan, the episodes it runs and the results file.
    fn settings(
        self,
        controller: (ControllerSpec, Option<PolicySpec>),
    ) -> CliResult<(PlanSettings, RunScope, PathBuf)> {
        let (controller, policy) = controller;
        let cem = self.cem.config()?;
        let target = match (self.target, self.goal_reset) {
            (TargetKind::Subgoal, Some(_)) => {
                return Err(UsageError(
                    "--goal-reset applies to --target goal-image, not to subgoals".into(),
                )
                .into())
            }
            (TargetKind::Subgoal, None) => TargetSpec::Subgoal {
                lookahead: self.lookahead,
            },
            (TargetKind::GoalImage, reset) => TargetSpec::Goal {
                reset: reset.unwrap_or_default(),
            },
        };
        let out = self
            .out
            .or(self.resume)
            .ok_or_else(|| UsageError("name the results file with --out FILE".into()))?;
        let plan = PlanSettings {
            budget: controller.budget(&cem),
            controller,
            target,
            cem,
            episode_loop: LoopConfig {
                max_steps: self.max_steps,
                plan_seed: self.plan_seed,
            },
            seed_base: self.seed_base,
        };
        let scope = RunScope {
            tasks: self.tasks.0,
            episodes: self.episodes,
            shard: self.shard.unwrap_or(Shard::ALL),
            jobs: self.jobs.unwrap_or_else(default_jobs),
            video: self.video.map(|dir| VideoSettings {
                dir,
                episodes: self.video_episodes,
            }),
            policy,
        };
        Ok((plan, scope, out))
    }
}

/// Arguments of `plannable plan sim`.
#[derive(Args)]
struct SimPlanArgs {
    #[command(flatten)]
    run: RunArgs,
    #[command(flatten)]
    select: SelectArgs,
    /// With --controller select, the policy sees a new observation every N
    /// control steps; in between the critic re-scores its held proposals
    /// (the simulator always knows the state).
    #[arg(long, value_name = "N", default_value_t = 1)]
    observe_every: usize,
}

/// Arguments of `plannable plan model`.
#[derive(Args)]
struct ModelPlanArgs {
    #[command(flatten)]
    run: RunArgs,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    select: SelectArgs,
}

/// Arguments of `plannable plan policy`.
#[derive(Args)]
struct PolicyPlanArgs {
    #[command(flatten)]
    run: RunArgs,
    /// Which baseline: one chunk's first two actions, or the first action of
    /// each of two independent draws (the policy queried once per env step).
    #[arg(long, value_enum, default_value_t = PolicyBaseline::Chunk)]
    baseline: PolicyBaseline,
    /// The policy sees a new observation every N control steps and executes
    /// its chunk in between (the chunk baseline).
    #[arg(long, value_name = "N", default_value_t = 1)]
    observe_every: usize,
    #[command(flatten)]
    policy: PolicyArgs,
}

/// What searches with a critic.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ControllerKind {
    /// The cross-entropy method over the critic.
    Cem,
    /// The critic picks the best of a policy's proposals (--policy).
    Select,
}

/// The controller flags of the critics.
#[derive(Args)]
struct SelectArgs {
    /// The controller: CEM, or selection among --num-proposals chunks of --policy.
    #[arg(long, value_enum, default_value_t = ControllerKind::Cem)]
    controller: ControllerKind,
    /// With --controller select: action chunks proposed per control step.
    #[arg(long, value_name = "N", default_value_t = 8)]
    num_proposals: usize,
    #[command(flatten)]
    policy: PolicyArgs,
}

/// Where proposals come from.
#[derive(Args)]
struct PolicyArgs {
    /// The proposal policy: a policy server speaking openpi's protocol
    /// (`ws://HOST:PORT`: a pi0 server, or `plannable serve-policy`), or a
    /// built-in policy folder (`plannable train-policy`), run in-process.
    #[arg(long, value_name = "ws://HOST:PORT|DIR")]
    policy: Option<String>,
    /// Scale of the proposals' initial noise (1: the policy's own
    /// distribution; other values need a source that takes its noise from
    /// the planner).
    #[arg(long, value_name = "T", default_value_t = 1.0)]
    temperature: f32,
    /// Seconds to wait for the policy server to connect or reply.
    #[arg(long, value_name = "S", default_value_t = 30.0)]
    policy_timeout: f64,
    #[command(flatten)]
    keys: ObservationKeyArgs,
}

/// The keys of an openpi request (default: openpi's LIBERO names).
#[derive(Args)]
pub struct ObservationKeyArgs {
    /// Request key of the 224x224x3 uint8 camera image.
    #[arg(long, value_name = "KEY", default_value_t = ObservationKeys::default().image)]
    image_key: String,
    /// Request key of the 7-d float32 state.
    #[arg(long, value_name = "KEY", default_value_t = ObservationKeys::default().state)]
    state_key: String,
    /// Request key of the task instruction.
    #[arg(long, value_name = "KEY", default_value_t = ObservationKeys::default().prompt)]
    prompt_key: String,
}

impl ObservationKeyArgs {
    /// The keys asked for.
    pub fn keys(&self) -> ObservationKeys {
        ObservationKeys {
            image: self.image_key.clone(),
            state: self.state_key.clone(),
            prompt: self.prompt_key.clone(),
        }
    }
}

impl PolicyArgs {
    /// The policy named by --policy, opened once to check it and record its identity.
    fn open(&self, why: &str) -> CliResult<(PolicySpec, PolicyIdentity)> {
        let text = self
            .policy
            .as_deref()
            .ok_or_else(|| UsageError(format!("{why} needs --policy DIR")))?;
        if self.policy_timeout.is_nan() || self.policy_timeout <= 0.0 {
            return Err(UsageError(format!(
                "--policy-timeout {} must be a positive number of seconds",
                self.policy_timeout
            ))
            .into());
        }
        let timeout = std::time::Duration::from_secs_f64(self.policy_timeout);
        let spec = PolicySpec::parse(text, self.keys.keys(), timeout);
        let identity = spec.open().context("--policy")?.identity();
        Ok((spec, identity))
    }
}

impl SelectArgs {
    /// The controller and, for selection, its policy, which sees a new
    /// observation every `observe_every` control steps.
    fn controller(&self, observe_every: usize) -> CliResult<(ControllerSpec, Option<PolicySpec>)> {
        if self.controller == ControllerKind::Cem {
            if self.policy.policy.is_some() {
                return Err(UsageError(
                    "--policy applies to --controller select (CEM searches without a policy)"
                        .into(),
                )
                .into());
            }
            return Ok((ControllerSpec::Cem, None));
        }
        let (spec, policy) = self.policy.open("--controller select")?;
        let controller = ControllerSpec::Select {
            num_proposals: self.num_proposals,
            temperature: self.policy.temperature,
            observe_every,
            policy,
        };
        controller.validate().map_err(flag)?;
        Ok((controller, Some(spec)))
    }
}

/// The learned critic's own flags.
#[derive(Args)]
struct ModelArgs {
    /// The predictor checkpoint folder written by `plannable train` (its
    /// config.json names the encoder and latents it was trained on), or
    /// `random-init:DIR` for the untrained control of that checkpoint's
    /// shape, encoder and statistics.
    #[arg(long, value_name = "DIR|random-init:DIR")]
    checkpoint: ModelSpec,
    /// Seed of the random-init predictor's weights (default 0).
    #[arg(long, value_name = "SEED")]
    init_seed: Option<u64>,
    /// The encoder's weights folder (for checkpoints trained on a pretrained encoder's latents).
    #[arg(long, value_name = "DIR")]
    encoder_weights: Option<PathBuf>,
    /// Feedback: encode real observations (mpc) or imagine after the first (none).
    #[arg(long, value_enum, default_value_t = Feedback::default())]
    feedback: Feedback,
    /// With --feedback mpc, encode a new observation every N control steps,
    /// imagining in between (default 1: every control step).
    #[arg(long, value_name = "N")]
    observe_every: Option<usize>,
    /// The score's distance between imagined and target latents.
    #[arg(long, value_enum)]
    distance: Option<Distance>,
    /// cpu, cuda or cuda:N (encoder and predictor).
    #[arg(long, default_value = "cpu")]
    device: String,
    /// libtorch intra-op threads per worker job (default: cores / jobs, at least 1).
    #[arg(long, value_name = "N", value_parser = at_least_one::<usize>)]
    threads: Option<usize>,
    /// Arithmetic of the predictor's rollouts: fp32, or bf16 matmuls and
    /// attention (layer norms, softmax, the score and the latents stay f32);
    /// part of the condition (its hash) when bf16.
    #[arg(long, value_name = "fp32|bf16", default_value_t = plannable_model::Precision::Fp32)]
    precision: plannable_model::Precision,
    /// Lockstep batching: M episodes at a time score their CEM candidates in
    /// one predictor call (M x candidates rows) and encode their observations
    /// in one encoder call, deciding as they do alone
    /// (bit for bit with one libtorch thread per job, as by default with
    /// --jobs >= cores); --jobs then defaults to M and must be a multiple of
    /// it. Not part of the condition, like --jobs.
    #[arg(long, value_name = "M", default_value_t = 1, value_parser = at_least_one::<usize>)]
    lockstep: usize,
}

/// Runs the condition and reports where its results went.
pub fn run(venv: Option<&Path>, args: PlanArgs) -> CliResult {
    match args.critic {
        PlanCommand::Sim(args) => {
            let controller = args.select.controller(args.observe_every)?;
            run_sim(venv, args.run.settings(controller)?, None)
        }
        PlanCommand::Model(args) => run_model(venv, args),
        PlanCommand::Policy(args) => {
            let (spec, policy) = args.policy.open("plan policy")?;
            let controller = ControllerSpec::Policy {
                baseline: args.baseline,
                temperature: args.policy.temperature,
                observe_every: args.observe_every,
                policy,
            };
            controller.validate().map_err(flag)?;
            let settings = args.run.settings((controller, Some(spec)))?;
            run_sim(venv, settings, Some("none"))
        }
    }
}

/// `plan sim`: the exact-dynamics reference (and `plan policy`, whose
/// critic only scores the executed block: `critic` says so).
fn run_sim(
    venv: Option<&Path>,
    (plan, scope, out): (PlanSettings, RunScope, PathBuf),
    critic: Option<&'static str>,
) -> CliResult {
    let python = PythonEnv::discover(venv)?;
    let condition = SimCondition {
        critic: critic.unwrap_or("sim"),
        plan,
    };
    let hash = Condition::of(&condition).hash;
    let label = match critic {
        Some(_) => "the policy alone",
        None => "exact dynamics",
    };
    announce(&hash, label, &condition.plan, &scope);
    let report = with_progress(|on_episode| {
        Ok(run_sim_condition(
            &python, &scope, &condition, &out, on_episode,
        )?)
    })?;
    finish(&report, &out)
}

/// `plan model`: load the world model once here (to check it and to name
/// the condition), then run the episodes, each worker with its own copy.
fn run_model(venv: Option<&Path>, args: ModelPlanArgs) -> CliResult {
    let controller = args
        .select
        .controller(args.model.observe_every.unwrap_or(1))?;
    let jobs_given = args.run.jobs.is_some();
    let (plan, mut scope, out) = args.run.settings(controller)?;
    let m = args.model;
    let lockstep = m.lockstep;
    if lockstep > 1 {
        if !jobs_given {
            scope.jobs = lockstep;
        } else if !scope.jobs.is_multiple_of(lockstep) {
            return Err(UsageError(format!(
                "--jobs {} is not a multiple of --lockstep {lockstep}: the workers run in groups of {lockstep}",
                scope.jobs
            ))
            .into());
        }
    }
    if matches!(m.checkpoint, ModelSpec::Trained(_)) && m.init_seed.is_some() {
        return Err(
            UsageError("--init-seed applies to --checkpoint random-init:DIR".into()).into(),
        );
    }
    let (checkpoint, predictor) = m.checkpoint.resolve(m.init_seed.unwrap_or(0)).ok_or_else(|| {
        UsageError(
            "--checkpoint random-init plans with the encoder and statistics of a trained checkpoint: give random-init:DIR".into(),
        )
    })?;
    let checkpoint = checkpoint.to_path_buf();
    if m.feedback == Feedback::Imagination && m.observe_every.is_some() {
        return Err(UsageError(
            "--observe-every applies to --feedback mpc; --feedback none observes only the first state"
                .into(),
        )
        .into());
    }
    let model_loop = ModelLoopConfig {
        feedback: m.feedback,
        observe_every: m.observe_every.unwrap_or(1),
        distance: m.distance.unwrap_or_default(),
    };
    model_loop.validate().map_err(flag)?;
    let device = plannable_model::parse_device(&m.device).context("--device")?;
    let spec = WorldModelSpec {
        checkpoint,
        predictor,
        encoder_weights: m.encoder_weights,
        device,
        precision: m.precision,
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
            Feedback::Imagination => "no feedback".to_string(),
        },
        format_args!(
            ", {threads} libtorch threads per job, predictor in {}{}",
            m.precision,
            if lockstep > 1 {
                format!(", lockstep groups of {lockstep}")
            } else {
                String::new()
            }
        ),
    );
    announce(&hash, &critic, &condition.plan, &scope);
    let report = with_progress(|on_episode| {
        Ok(run_model_condition(
            &python, &scope, &spec, threads, lockstep, &condition, &out, on_episode,
        )?)
    })?;
    finish(&report, &out)
}

fn announce(hash: &str, critic: &str, plan: &PlanSettings, scope: &RunScope) {
    let search = match &plan.controller {
        ControllerSpec::Cem => format!(
            "CEM {} (candidates x rollout steps x iterations)",
            plan.budget
        ),
        ControllerSpec::Select {
            temperature,
            policy,
            ..
        } => format!(
            "selecting among {} of {} (temperature {temperature})",
            plan.budget, policy.source
        ),
        ControllerSpec::Policy {
            temperature,
            policy,
            ..
        } => format!(
            "{} of {} (temperature {temperature})",
            plan.budget, policy.source
        ),
    };
    println!(
        "condition {hash}: {critic}, {}, {search}, {} tasks x {} episodes{}",
        plan.target.label(),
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

#[cfg(test)]
mod tests {
    use super::*;

    fn expand(line: &str) -> String {
        let args = line.split(' ').map(OsString::from).collect();
        match critic_flag_as_subcommand(args) {
            Ok(args) => {
                let args: Vec<String> =
                    args.into_iter().map(|a| a.into_string().unwrap()).collect();
                args.join(" ")
            }
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn the_critic_flag_names_the_subcommand_and_sim_is_the_default() {
        for (given, read) in [
            ("p plan --critic model --tasks x", "p plan model --tasks x"),
            ("p plan --tasks x --critic=sim", "p plan sim --tasks x"),
            ("p --venv v plan --tasks x", "p --venv v plan sim --tasks x"),
            ("p plan --tasks x --critic", "p plan sim --tasks x --critic"),
            ("p plan model --critic sim", "p plan model --critic sim"),
            ("p plan --help", "p plan --help"),
            ("p plan", "p plan"),
            ("p range --critic model", "p range --critic model"),
            ("p --venv plan", "p --venv plan"),
        ] {
            assert_eq!(expand(given), read, "{given}");
        }
        assert_eq!(
            expand("p --venv=v plan --critic oracle"),
            "error: invalid value 'oracle' for '--critic': expected sim, model or policy\n"
        );
    }
}
