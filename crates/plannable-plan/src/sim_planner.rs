//! The exact-dynamics planner (PROTOCOL.md section 5): CEM over
//! real-simulator branch rollouts ([`SimCritic`]), targets in 7-d state
//! space (nearest demonstrated state under the Euclidean distance, advanced
//! `L` control steps).

use crate::closed_loop::{
    record_demonstrations, run_closed_loop, Choice, Controller, Demonstrations, LoopConfig,
    PlanEpisode,
};
use crate::run::{PlanError, PlanSettings};
use crate::select::Search;
use crate::sim_critic::SimCritic;
use crate::targets::{locate, neg_euclidean, Located, TargetSpec};
use crate::video::start_filming;
use plannable_core::protocol::BLOCK_DIM;
use plannable_core::seeding::rng_for;
use plannable_policy::PolicySpec;
use plannable_results::EpisodeOutcome;
use plannable_sim::{Env, Frame, Observation, RenderWhen, State7, StepOutcome};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::time::Duration;

/// The exact-dynamics planner: CEM over real-simulator branch rollouts,
/// targets in 7-d state space.
pub struct SimPlanner {
    search: Search,
    target: TargetSpec,
    demo_states: Vec<State7>,
    goal: State7,
    /// The goal's index on its demonstration.
    goal_index: usize,
    rng: ChaCha8Rng,
    simulate: Duration,
    branch: Duration,
}

/// The CEM stream of one episode: one per (plan seed, task, episode), shared
/// by every planner so that conditions differ only in their critic.
pub fn cem_rng(cfg: &LoopConfig, ep: &PlanEpisode) -> ChaCha8Rng {
    rng_for(
        cfg.plan_seed,
        &["cem", ep.task.name(), &ep.episode.to_string()],
    )
}

impl SimPlanner {
    /// A planner for one episode with its demonstrations (the goal of
    /// another reset is that demonstration's final state), searching with
    /// `search`.
    pub fn new(
        search: Search,
        target: TargetSpec,
        demos: &Demonstrations,
        cfg: &LoopConfig,
        ep: &PlanEpisode,
    ) -> SimPlanner {
        let demo_states = demos.own.states();
        let goal_demo = demos.other.as_ref().unwrap_or(&demos.own);
        let goal_states = goal_demo.states();
        let goal = *goal_states.last().expect("a demonstration point");
        SimPlanner {
            search,
            target,
            demo_states,
            goal,
            goal_index: goal_states.len() - 1,
            rng: cem_rng(cfg, ep),
            simulate: Duration::ZERO,
            branch: Duration::ZERO,
        }
    }

    /// Time the critic spent so far: simulating in the worker, and in transport.
    pub fn critic_time(&self) -> (Duration, Duration) {
        (self.simulate, self.branch.saturating_sub(self.simulate))
    }

    /// The target for the current state and where it lies on its
    /// demonstration (the final point of the goal's one for goals).
    fn target_state(&self, current: &State7) -> (State7, Located) {
        match self.target {
            TargetSpec::Goal { .. } => (
                self.goal,
                Located {
                    nearest: None,
                    target: self.goal_index,
                },
            ),
            TargetSpec::Subgoal { .. } => {
                let located = locate(&self.target, &self.demo_states, current, |a, b| {
                    neg_euclidean(a, b)
                });
                (self.demo_states[located.target], located)
            }
        }
    }
}

impl<E: Env> Controller<E> for SimPlanner {
    type Error = PlanError;

    fn frames_wanted(&self) -> RenderWhen {
        self.search.frames_wanted()
    }

    fn start(&mut self, _obs: &Observation, frame: Option<Frame>) -> Result<(), PlanError> {
        self.search.start(frame.as_ref());
        Ok(())
    }

    fn observe(&mut self, _block: &[f32; BLOCK_DIM], step: StepOutcome) -> Result<(), PlanError> {
        self.search.observe(&step);
        Ok(())
    }

    fn decide(&mut self, env: &mut E, obs: &Observation) -> Result<Choice, PlanError> {
        let (target, located) = self.target_state(&obs.state7());
        let mut critic = SimCritic::new(env, target);
        let decision = self
            .search
            .decide(&mut critic, &mut self.rng, obs)
            .map_err(|e| e.into_error::<PlanError>())?;
        self.branch += critic.elapsed;
        self.simulate += critic.simulated;
        Ok(Choice {
            block: decision.block,
            located,
            target_state: target,
            score: decision.best_score,
            proposal: decision.proposal,
        })
    }

    fn timing(&self) -> Vec<(String, Duration)> {
        let (simulate, ipc) = self.critic_time();
        vec![
            ("simulate".into(), simulate),
            ("ipc".into(), ipc),
            self.search.timing(),
        ]
    }
}

/// Runs one exact-dynamics episode end to end: the demonstrations (no
/// rendering, unless it is filmed into `video`) and the closed loop, with
/// `policy` opened for a proposal controller.
pub fn run_sim_episode<E: Env>(
    env: &mut E,
    ep: &PlanEpisode,
    plan: &PlanSettings,
    policy: Option<&PolicySpec>,
    video: Option<&Path>,
) -> Result<EpisodeOutcome, PlanError> {
    let (target, cfg) = (&plan.target, &plan.episode_loop);
    let render = video.is_some();
    let demos = match record_demonstrations(env, ep, target, cfg.max_steps, render)? {
        Ok(demos) => demos,
        Err(omitted) => return Ok(omitted),
    };
    let search = Search::open(&plan.controller, &plan.cem, policy, cfg, ep)?;
    let mut planner = SimPlanner::new(search, target.clone(), &demos, cfg, ep);
    let mut filming = start_filming(video, ep, &demos, target)?;
    let outcome = run_closed_loop(env, ep, &demos.own, cfg, &mut planner, filming.as_mut())?;
    if let Some(filming) = filming {
        filming.finish()?;
    }
    Ok(outcome)
}
