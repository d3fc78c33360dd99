//! The closed-loop episode every planner shares (PROTOCOL.md section 5):
//! reset with the episode's seed, record the expert rollout of the same reset
//! (the episode is omitted, and says so, if the expert fails), then plan and
//! execute one block per control step until success or the step limit. The
//! planners differ only in their [`Controller`] (and through it their critic).

use crate::cem::env_actions;
use crate::targets::{euclidean, Located};
use crate::targets::{GoalReset, TargetSpec};
use crate::video::{caption, Filming};
use plannable_collect::{run_episode, EpisodeSpec, Mode, RandomActions};
use plannable_core::protocol::{BLOCK_DIM, ENV_STEPS_PER_BLOCK};
use plannable_results::{EpisodeOutcome, StepTrace};
use plannable_sim::{Env, Frame, Observation, RenderWhen, SimError, State7, StepOutcome, Task};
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
    /// The frame of every env step `0..=steps`, when recorded with rendering
    /// (empty otherwise).
    pub frames: Vec<Frame>,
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

    /// The env step of each point: every second one, and the last.
    pub fn point_steps(&self) -> Vec<usize> {
        point_steps(self.steps)
    }
}

/// Env steps `0, 2, 4, ...` up to `steps`, and `steps` itself when odd.
fn point_steps(steps: usize) -> Vec<usize> {
    let mut at: Vec<usize> = (0..=steps).step_by(ENV_STEPS_PER_BLOCK).collect();
    if !steps.is_multiple_of(ENV_STEPS_PER_BLOCK) {
        at.push(steps);
    }
    at
}

/// Runs the scripted expert from `seed` and keeps its observation at every
/// control step (and, when `render`, the frame of every env step).
pub fn record_demonstration(
    env: &mut impl Env,
    task: Task,
    seed: u64,
    max_steps: usize,
    render: bool,
) -> Result<Demonstration, SimError> {
    let spec = EpisodeSpec {
        task,
        mode: Mode::Expert,
        episode: 0,
        seed,
        max_steps,
        stop_on_success: true,
        render,
        random_actions: RandomActions::Uniform,
        action_seed: 0,
    };
    let rec = run_episode(env, &spec)?;
    let steps = rec.actions.len();
    Ok(Demonstration {
        points: point_steps(steps).iter().map(|&s| rec.obs[s]).collect(),
        success: rec.succeeded(),
        steps,
        frames: rec.frames,
    })
}

/// The demonstrations an episode's targets come from.
#[derive(Clone, Debug)]
pub struct Demonstrations {
    /// The expert rollout of the episode's own reset.
    pub own: Demonstration,
    /// For a goal of another reset (the next episode's seed), its expert rollout.
    pub other: Option<Demonstration>,
}

/// Records the demonstrations `target` needs (with frames when `render`).
/// An episode whose expert fails (of its own reset, or of the other reset a
/// goal comes from) is omitted: `Ok(Err(outcome))`.
pub fn record_demonstrations(
    env: &mut impl Env,
    ep: &PlanEpisode,
    target: &TargetSpec,
    max_steps: usize,
    render: bool,
) -> Result<Result<Demonstrations, EpisodeOutcome>, SimError> {
    let own = record_demonstration(env, ep.task, ep.seed, max_steps, render)?;
    if !own.success {
        let reason = format!("the scripted expert failed from seed {}", ep.seed);
        return Ok(Err(omitted(reason, &own)));
    }
    let other = match target {
        TargetSpec::Goal {
            reset: GoalReset::Other,
        } => {
            let seed = ep.seed + 1;
            let other = record_demonstration(env, ep.task, seed, max_steps, render)?;
            if !other.success {
                let reason = format!("the scripted expert of the other reset (seed {seed}) failed");
                return Ok(Err(omitted(reason, &own)));
            }
            Some(other)
        }
        _ => None,
    };
    Ok(Ok(Demonstrations { own, other }))
}

/// A controller's decision: the block to execute and what it aimed at, for
/// the episode's trace.
#[derive(Clone, Debug, PartialEq)]
pub struct Choice {
    /// The block to execute.
    pub block: [f32; BLOCK_DIM],
    /// Where the target lay on its demonstration.
    pub located: Located,
    /// The 7-d state of the targeted demonstration point.
    pub target_state: State7,
    /// The chosen plan's predicted score (the lowest of the last CEM
    /// iteration, or of the proposals).
    pub score: f64,
    /// With selection, the index of the chosen proposal.
    pub proposal: Option<usize>,
}

/// Chooses the block to execute at each control step. The loop tells it
/// what it observes: the first observation, then after every executed block
/// (but the last) the observations and the frames it asked for.
pub trait Controller<E: Env> {
    /// The controller's error.
    type Error: From<SimError>;

    /// The frames to render with the next executed block; asked before the
    /// reset too, where anything but [`RenderWhen::Never`] renders the first
    /// frame. Default: none.
    fn frames_wanted(&self) -> RenderWhen {
        RenderWhen::Never
    }

    /// The episode's first observation, with its frame when one was asked for.
    fn start(&mut self, _obs: &Observation, _frame: Option<Frame>) -> Result<(), Self::Error> {
        Ok(())
    }

    /// The block for the current state (`obs`) of `env`, and what it aimed
    /// at; `env` must be left in that state.
    fn decide(&mut self, env: &mut E, obs: &Observation) -> Result<Choice, Self::Error>;

    /// The executed `block` and what its two env steps produced; not called
    /// after the episode's last block.
    fn observe(
        &mut self,
        _block: &[f32; BLOCK_DIM],
        _step: StepOutcome,
    ) -> Result<(), Self::Error> {
        Ok(())
    }

    /// Time spent so far, split by part, for the episode's record.
    fn timing(&self) -> Vec<(String, Duration)>;
}

/// Runs one episode: `controller` from the reset of `ep` until success or
/// the limit; with `filming`, every env step is rendered into its video.
pub fn run_closed_loop<E: Env, C: Controller<E>>(
    env: &mut E,
    ep: &PlanEpisode,
    demo: &Demonstration,
    cfg: &LoopConfig,
    controller: &mut C,
    mut filming: Option<&mut Filming<'_>>,
) -> Result<EpisodeOutcome, C::Error> {
    let start = Instant::now();
    let mut out = EpisodeOutcome::not_started(demo.steps);
    let filmed = filming.is_some();
    let wanted = |controller: &C| {
        if filmed {
            RenderWhen::Every
        } else {
            controller.frames_wanted()
        }
    };
    let render_first = wanted(controller) != RenderWhen::Never;
    let (mut obs, frame) = env.reset(ep.seed, render_first)?;
    let reset_time = start.elapsed();
    let mut shown = frame.clone();
    controller.start(&obs, frame)?;
    let mut plan_time = Duration::ZERO;
    let mut exec_time = Duration::ZERO;
    let goal = *demo.states().last().expect("a demonstration point");
    while out.steps < cfg.max_steps {
        let t = Instant::now();
        let choice = controller.decide(env, &obs)?;
        plan_time += t.elapsed();
        out.decisions += 1;
        let state = obs.state7();
        out.trace.push(StepTrace {
            distance_to_goal: euclidean(&state, &goal),
            distance_to_target: euclidean(&state, &choice.target_state),
            localised: choice.located.nearest,
            target: choice.located.target,
            score: choice.score,
            proposal: choice.proposal,
        });
        let block = choice.block;
        let n = ENV_STEPS_PER_BLOCK.min(cfg.max_steps - out.steps);
        let actions = env_actions(&block[..n * 4]);
        let t = Instant::now();
        let step = env.step(&actions, wanted(controller))?;
        exec_time += t.elapsed();
        if let Some(f) = filming.as_deref_mut() {
            let last = out.trace.last().expect("this decision's trace");
            let text = caption(
                out.decisions - 1,
                &choice,
                last.distance_to_goal,
                last.distance_to_target,
            );
            // This state's frame, then the block's intermediate ones; its
            // last frame opens the next decision.
            let intermediate = &step.frames[..step.frames.len().saturating_sub(1)];
            for camera in shown.iter().chain(intermediate) {
                f.show(camera, Some(choice.located), &text);
            }
            shown = step.frames.last().cloned();
        }
        let done = step.success.iter().position(|s| *s);
        let taken = done.map_or(actions.len(), |i| i + 1);
        out.actions.extend_from_slice(&actions[..taken]);
        out.steps += taken;
        obs = step.obs[taken - 1];
        if done.is_some() {
            out.success = true;
            break;
        }
        if out.steps < cfg.max_steps {
            controller.observe(&block, step)?;
        }
    }
    let final_distance = euclidean(&obs.state7(), &goal);
    out.final_distance_to_goal = Some(final_distance);
    if let (Some(f), Some(camera)) = (filming, &shown) {
        let text = format!(
            "end after {} env steps  {}  to goal {final_distance:.3} m",
            out.steps,
            if out.success { "solved" } else { "not solved" }
        );
        f.show(camera, None, &text);
    }
    out.wall_s = start.elapsed().as_secs_f64();
    out.plan_s_per_decision = plan_time.as_secs_f64() / out.decisions.max(1) as f64;
    out.timing = controller
        .timing()
        .into_iter()
        .map(|(k, d)| (k, d.as_secs_f64()))
        .chain([
            ("reset".to_string(), reset_time.as_secs_f64()),
            ("execute".to_string(), exec_time.as_secs_f64()),
        ])
        .collect();
    Ok(out)
}

/// The outcome of an episode whose expert failed: omitted from every condition.
pub fn omitted(reason: String, demo: &Demonstration) -> EpisodeOutcome {
    EpisodeOutcome::omitted(reason, demo.steps)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_are_every_second_step_and_the_last() {
        assert_eq!(point_steps(0), vec![0]);
        assert_eq!(point_steps(4), vec![0, 2, 4]);
        assert_eq!(point_steps(5), vec![0, 2, 4, 5]);
    }
}
