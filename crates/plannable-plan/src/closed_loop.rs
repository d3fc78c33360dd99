//! The closed-loop episode every planner shares (PROTOCOL.md section 5):
//! reset with the episode's seed, record the expert rollout of the same reset
//! (the episode is omitted, and says so, if the expert fails), then plan and
//! execute one block per control step until success or the step limit.

use crate::cem::{env_actions, Cem, CemConfig, BLOCK_DIM, ENV_STEPS_PER_BLOCK};
use crate::sim_critic::SimCritic;
use crate::targets::{neg_euclidean, target_index, GoalReset, TargetSpec};
use plannable_data::episode::{run_episode, EpisodeSpec, Mode, RandomActions};
use plannable_data::seeding::rng_for;
use plannable_sim::{Action, Env, Observation, RenderWhen, SimError, State7, Task};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// One closed-loop episode to run.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanEpisode {
    /// The task.
    pub task: Task,
    /// Episode number `e`.
    pub episode: u64,
    /// Its reset seed (`seed_base + e`).
    pub seed: u64,
}

/// Settings of the episode loop shared by every planner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopConfig {
    /// Env-action limit per episode (200 = 100 control steps).
    pub max_steps: usize,
    /// Seed of the planner's random streams (one per task and episode).
    pub plan_seed: u64,
}

/// The expert rollout of one reset, as the planner's targets use it.
#[derive(Clone, Debug)]
pub struct Demonstration {
    /// Observations at every control step (every second env step), ending
    /// with the final observation.
    pub points: Vec<Observation>,
    /// Whether the expert succeeded within the limit.
    pub success: bool,
    /// Env steps the expert took.
    pub steps: usize,
}

impl Demonstration {
    /// The 7-d states of the points.
    pub fn states(&self) -> Vec<State7> {
        self.points.iter().map(Observation::state7).collect()
    }
}

/// Runs the scripted expert from `seed` (no rendering) and keeps its
/// observation at every control step.
pub fn record_demonstration(
    env: &mut impl Env,
    task: Task,
    seed: u64,
    max_steps: usize,
) -> Result<Demonstration, SimError> {
    let spec = EpisodeSpec {
        task,
        mode: Mode::Expert,
        episode: 0,
        seed,
        max_steps,
        stop_on_success: true,
        render: false,
        random_actions: RandomActions::Uniform,
        action_seed: 0,
    };
    let rec = run_episode(env, &spec)?;
    let last = rec.obs.len() - 1;
    let mut points: Vec<Observation> = rec
        .obs
        .iter()
        .step_by(ENV_STEPS_PER_BLOCK)
        .copied()
        .collect();
    if last % ENV_STEPS_PER_BLOCK != 0 {
        points.push(rec.obs[last]);
    }
    Ok(Demonstration {
        points,
        success: rec.succeeded(),
        steps: rec.actions.len(),
    })
}

/// Chooses the block to execute at each control step.
pub trait Controller<E: Env> {
    /// The controller's error.
    type Error: From<SimError>;

    /// The block for the current state (`obs`) of `env`; `env` must be left
    /// in that state.
    fn decide(&mut self, env: &mut E, obs: &Observation) -> Result<[f32; BLOCK_DIM], Self::Error>;

    /// Time spent so far, split by part, for the episode's record.
    fn timing(&self) -> Vec<(String, Duration)>;
}

/// What one closed-loop episode did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeOutcome {
    /// Why the episode was omitted from every condition (its expert failed), if it was.
    pub omitted: Option<String>,
    /// Whether the task was solved.
    pub success: bool,
    /// Env actions executed (up to and including the successful one).
    pub steps: usize,
    /// Planning decisions made.
    pub decisions: usize,
    /// Env steps the expert demonstration took.
    pub expert_steps: usize,
    /// Wall time of the whole episode, seconds.
    pub wall_s: f64,
    /// Mean planning time per decision, seconds.
    pub plan_s_per_decision: f64,
    /// Time by part (e.g. `simulate`, `ipc`, `cem`, `execute`), seconds.
    pub timing: Vec<(String, f64)>,
    /// The executed env actions.
    pub actions: Vec<Action>,
}

/// Runs one episode: demonstration, then `controller` until success or the limit.
pub fn run_closed_loop<E: Env, C: Controller<E>>(
    env: &mut E,
    ep: &PlanEpisode,
    demo: &Demonstration,
    cfg: &LoopConfig,
    controller: &mut C,
) -> Result<EpisodeOutcome, C::Error> {
    let start = Instant::now();
    let mut out = EpisodeOutcome::not_started(demo);
    let (mut obs, _) = env.reset(ep.seed, false)?;
    let mut plan_time = Duration::ZERO;
    let mut exec_time = Duration::ZERO;
    while out.steps < cfg.max_steps {
        let t = Instant::now();
        let block = controller.decide(env, &obs)?;
        plan_time += t.elapsed();
        out.decisions += 1;
        let n = ENV_STEPS_PER_BLOCK.min(cfg.max_steps - out.steps);
        let actions = env_actions(&block[..n * 4]);
        let t = Instant::now();
        let step = env.step(&actions, RenderWhen::Never)?;
        exec_time += t.elapsed();
        let done = step.success.iter().position(|s| *s);
        let taken = done.map_or(actions.len(), |i| i + 1);
        out.actions.extend_from_slice(&actions[..taken]);
        out.steps += taken;
        obs = step.obs[taken - 1];
        if done.is_some() {
            out.success = true;
            break;
        }
    }
    out.wall_s = start.elapsed().as_secs_f64();
    out.plan_s_per_decision = plan_time.as_secs_f64() / out.decisions.max(1) as f64;
    out.timing = controller
        .timing()
        .into_iter()
        .map(|(k, d)| (k, d.as_secs_f64()))
        .chain([("execute".to_string(), exec_time.as_secs_f64())])
        .collect();
    Ok(out)
}

impl EpisodeOutcome {
    /// An episode with its demonstration recorded and nothing done yet.
    fn not_started(demo: &Demonstration) -> EpisodeOutcome {
        EpisodeOutcome {
            omitted: None,
            success: false,
            steps: 0,
            decisions: 0,
            expert_steps: demo.steps,
            wall_s: 0.0,
            plan_s_per_decision: 0.0,
            timing: Vec::new(),
            actions: Vec::new(),
        }
    }
}

/// The outcome of an episode whose expert failed: omitted from every condition.
pub fn omitted(reason: String, demo: &Demonstration) -> EpisodeOutcome {
    EpisodeOutcome {
        omitted: Some(reason),
        ..EpisodeOutcome::not_started(demo)
    }
}

/// The exact-dynamics planner: CEM over real-simulator branch rollouts,
/// targets in 7-d state space.
pub struct SimPlanner {
    cem: Cem,
    target: TargetSpec,
    demo_states: Vec<State7>,
    goal: State7,
    rng: ChaCha8Rng,
    simulate: Duration,
    branch: Duration,
}

impl SimPlanner {
    /// A planner for one episode with its demonstration (and, for a goal
    /// from another reset, that reset's final state).
    pub fn new(
        cem: CemConfig,
        target: TargetSpec,
        demo: &Demonstration,
        other_goal: Option<State7>,
        cfg: &LoopConfig,
        ep: &PlanEpisode,
    ) -> SimPlanner {
        let demo_states = demo.states();
        let goal = other_goal.unwrap_or(*demo_states.last().expect("a demonstration point"));
        SimPlanner {
            cem: Cem::new(cem),
            target,
            demo_states,
            goal,
            rng: rng_for(
                cfg.plan_seed,
                &["cem", ep.task.name(), &ep.episode.to_string()],
            ),
            simulate: Duration::ZERO,
            branch: Duration::ZERO,
        }
    }

    /// Time the critic spent so far: simulating in the worker, and in transport.
    pub fn critic_time(&self) -> (Duration, Duration) {
        (self.simulate, self.branch.saturating_sub(self.simulate))
    }

    fn target_state(&self, current: &State7) -> State7 {
        match self.target {
            TargetSpec::Goal { .. } => self.goal,
            TargetSpec::Subgoal { .. } => {
                let i = target_index(&self.target, &self.demo_states, current, |a, b| {
                    neg_euclidean(a, b)
                });
                self.demo_states[i]
            }
        }
    }
}

impl<E: Env> Controller<E> for SimPlanner {
    type Error = SimError;

    fn decide(&mut self, env: &mut E, obs: &Observation) -> Result<[f32; BLOCK_DIM], SimError> {
        let target = self.target_state(&obs.state7());
        let mut critic = SimCritic::new(env, target);
        let decision = self.cem.decide(&mut critic, &mut self.rng)?;
        self.branch += critic.elapsed;
        self.simulate += critic.simulated;
        Ok(decision.block)
    }

    fn timing(&self) -> Vec<(String, Duration)> {
        let (simulate, ipc) = self.critic_time();
        vec![("simulate".into(), simulate), ("ipc".into(), ipc)]
    }
}

/// Runs one exact-dynamics episode end to end: the demonstration, the goal
/// of another reset when asked, and the closed loop.
pub fn run_sim_episode<E: Env>(
    env: &mut E,
    ep: &PlanEpisode,
    cem: &CemConfig,
    target: &TargetSpec,
    cfg: &LoopConfig,
) -> Result<EpisodeOutcome, SimError> {
    let demo = record_demonstration(env, ep.task, ep.seed, cfg.max_steps)?;
    if !demo.success {
        return Ok(omitted(
            format!("the scripted expert failed from seed {}", ep.seed),
            &demo,
        ));
    }
    let other_goal = match target {
        TargetSpec::Goal {
            reset: GoalReset::Other,
        } => {
            let other = record_demonstration(env, ep.task, ep.seed + 1, cfg.max_steps)?;
            if !other.success {
                return Ok(omitted(
                    format!(
                        "the scripted expert of the other reset (seed {}) failed",
                        ep.seed + 1
                    ),
                    &demo,
                ));
            }
            other.states().last().copied()
        }
        _ => None,
    };
    let mut planner = SimPlanner::new(cem.clone(), target.clone(), &demo, other_goal, cfg, ep);
    run_closed_loop(env, ep, &demo, cfg, &mut planner)
}
