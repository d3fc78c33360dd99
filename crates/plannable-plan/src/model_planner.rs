//! The learned-model planner (PROTOCOL.md section 5): the same CEM and
//! episode loop as the exact-dynamics planner, with the world model as the
//! critic. Each control step the current latent state (encoded from the
//! rendered 16-frame history, or imagined) joins the 4-state latent
//! history; CEM scores candidates by the predictor's KV-cached rollout from
//! it; the first block of the final mean is executed.
//!
//! **Feedback**: with [`Feedback::Mpc`] the real observation is encoded
//! every `observe_every` control steps and the predictor's imagined state
//! is appended in between; with [`Feedback::Imagination`] only the first
//! observation is encoded. Frames are rendered only for the histories that
//! will be encoded.
//!
//! **Targets** are latents of the expert rollout of the same reset (or, for
//! a goal of another reset, of that one): a subgoal localises the current
//! latent state as the demonstration state of highest cosine similarity and
//! advances `L` control steps (capped); a goal is the final frame's state.

use crate::closed_loop::{
    record_demonstrations, run_closed_loop, Choice, Controller, Demonstrations, LoopConfig,
    PlanEpisode,
};
use crate::frame_history::{FrameHistory, MissingFrame};
use crate::latent_history::LatentHistory;
use crate::live_encoder::{synchronize, LiveEncodeError};
use crate::lockstep::{LockstepGroup, Member};
use crate::model_critic::{candidate_tensor, ModelCritic};
use crate::run::PlanSettings;
use crate::select::Search;
use crate::sim_planner::cem_rng;
use crate::targets::{locate_by_similarity, Located, TargetSpec};
use crate::video::{start_filming, VideoError};
use crate::world_model::LiveWorldModel;
use plannable_core::protocol::{BLOCK_DIM, ENV_STEPS_PER_BLOCK};
use plannable_core::InvalidSetting;
use plannable_encoders::{EncodeError, HISTORY_FRAMES};
use plannable_model::{step_distances, Distance};
use plannable_results::EpisodeOutcome;
use plannable_sim::{Env, Frame, Observation, RenderWhen, SimError, State7, StepOutcome};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tch::{Device, Kind, Tensor};

/// Where the latent state of each control step comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Feedback {
    /// MPC: encode the real observation (every `observe_every` control steps).
    #[default]
    #[cfg_attr(
        feature = "clap",
        value(help = "MPC: encode the real observation (every N control steps)")
    )]
    Mpc,
    /// Pure imagination: only the first observation is encoded (spelled
    /// `none` on the command line and in results files).
    #[serde(rename = "none")]
    #[cfg_attr(
        feature = "clap",
        value(
            name = "none",
            help = "pure imagination: encode only the first observation"
        )
    )]
    Imagination,
}

/// The learned critic's settings beyond the search and the target.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelLoopConfig {
    /// The feedback mode.
    pub feedback: Feedback,
    /// With MPC, new observations every this many control steps (1: every step).
    pub observe_every: usize,
    /// The distance of the score `J`.
    pub distance: Distance,
}

impl ModelLoopConfig {
    /// Checks the settings; the error names the setting.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        if self.observe_every == 0 {
            return Err(InvalidSetting::new(
                "observe_every",
                "0: observations come every N >= 1 control steps",
            ));
        }
        if self.feedback == Feedback::Imagination && self.observe_every != 1 {
            return Err(InvalidSetting::new(
                "observe_every",
                format!(
                    "{} applies to MPC feedback; pure imagination observes only the first state",
                    self.observe_every
                ),
            ));
        }
        Ok(())
    }

    /// Whether the real observation is encoded at control step `t`.
    pub fn observes(&self, t: usize) -> bool {
        t == 0 || (self.feedback == Feedback::Mpc && t.is_multiple_of(self.observe_every))
    }

    /// Whether the block executed from control step `t` must render its
    /// frames: some observation within the next 8 control steps needs them
    /// in its 16-frame history.
    pub fn renders_after(&self, t: usize) -> bool {
        let reach = HISTORY_FRAMES / ENV_STEPS_PER_BLOCK;
        (t + 1..=t + reach).any(|s| self.observes(s))
    }
}

/// What can stop a learned-model episode.
#[derive(Debug, thiserror::Error)]
pub enum ModelPlanError {
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The encoder failed.
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// libtorch failed.
    #[error("libtorch failed while planning")]
    Torch(#[from] tch::TchError),
    /// A needed frame was not rendered (a bug in the render schedule).
    #[error(transparent)]
    Frame(#[from] MissingFrame),
    /// The episode's video could not be written.
    #[error(transparent)]
    Video(#[from] VideoError),
    /// The proposal policy failed.
    #[error(transparent)]
    Policy(#[from] plannable_policy::ProposalError),
}

impl plannable_core::Classify for ModelPlanError {
    /// Only the simulator's input errors (a task, the virtualenv) are the
    /// user's; the rest fail mid-episode.
    fn is_input_error(&self) -> bool {
        match self {
            ModelPlanError::Sim(e) => e.is_input_error(),
            ModelPlanError::Video(e) => e.is_input_error(),
            ModelPlanError::Policy(e) => e.is_input_error(),
            _ => false,
        }
    }
}

impl From<LiveEncodeError> for ModelPlanError {
    fn from(e: LiveEncodeError) -> Self {
        match e {
            LiveEncodeError::Encode(e) => e.into(),
            LiveEncodeError::Frame(e) => e.into(),
        }
    }
}

/// The target latents of one episode, on the model's device.
struct LatentTargets {
    /// Every demonstration point's state `[P, tokens, dim]` (subgoals).
    demo: Option<Tensor>,
    /// The final state of the goal's demonstration, `[tokens, dim]`.
    goal: Tensor,
    /// The 7-d states of the target's demonstration (for the trace).
    states: Vec<State7>,
}

impl LatentTargets {
    /// Encodes what `target` needs: every point of the own demonstration for
    /// subgoals, else the final state of the goal's demonstration.
    fn encode(
        model: &LiveWorldModel,
        demos: &Demonstrations,
        target: &TargetSpec,
    ) -> Result<LatentTargets, ModelPlanError> {
        let encoder = &model.encoder;
        Ok(match target {
            TargetSpec::Subgoal { .. } => {
                let all: Vec<usize> = (0..demos.own.points.len()).collect();
                let demo = encoder.encode_demo_points(&demos.own, &all)?;
                let last = demo.size()[0] - 1;
                LatentTargets {
                    goal: demo.get(last),
                    demo: Some(demo),
                    states: demos.own.states(),
                }
            }
            TargetSpec::Goal { .. } => {
                let goal_demo = demos.other.as_ref().unwrap_or(&demos.own);
                let last = goal_demo.points.len() - 1;
                LatentTargets {
                    goal: encoder.encode_demo_points(goal_demo, &[last])?.get(0),
                    demo: None,
                    states: goal_demo.states(),
                }
            }
        })
    }
}

/// The loop starts a controller before anything else.
const NOT_STARTED: &str = "the loop starts the controller before it decides or observes";

/// Time by part of one learned-model episode.
#[derive(Clone, Copy, Debug, Default)]
struct Timers {
    encode: Duration,
    encode_demo: Duration,
    localise: Duration,
    predict: Duration,
}

/// The learned-model controller of one episode.
pub struct ModelPlanner<'m> {
    model: &'m LiveWorldModel,
    cfg: ModelLoopConfig,
    search: Search,
    rng: ChaCha8Rng,
    target: TargetSpec,
    targets: LatentTargets,
    frames: FrameHistory,
    /// The latest real observation (privileged-state latents read it).
    observation: Option<Observation>,
    history: Option<LatentHistory>,
    control_step: usize,
    timers: Timers,
    /// The lockstep group its candidates are scored and its observations
    /// encoded with, if any.
    lockstep: Option<Member>,
}

impl<'m> ModelPlanner<'m> {
    /// A planner for one episode searching with `search`, encoding the
    /// target latents of `demos` (which must have been recorded with frames).
    pub fn new(
        model: &'m LiveWorldModel,
        search: Search,
        target: TargetSpec,
        cfg: ModelLoopConfig,
        demos: &Demonstrations,
        loop_cfg: &LoopConfig,
        ep: &PlanEpisode,
    ) -> Result<ModelPlanner<'m>, ModelPlanError> {
        let start = Instant::now();
        let targets = LatentTargets::encode(model, demos, &target)?;
        Ok(ModelPlanner {
            model,
            cfg,
            search,
            rng: cem_rng(loop_cfg, ep),
            target,
            targets,
            frames: FrameHistory::new(),
            observation: None,
            history: None,
            control_step: 0,
            timers: Timers {
                encode_demo: start.elapsed(),
                ..Timers::default()
            },
            lockstep: None,
        })
    }

    /// Scores the candidates of every decision and encodes the real
    /// observations in lockstep with the other members of `member`'s group
    /// (the same decisions, see [`crate::lockstep`]); the episode leaves the
    /// group when the planner is dropped.
    pub fn in_lockstep(mut self, member: Option<Member>) -> Self {
        self.lockstep = member;
        self
    }

    /// Encodes the real observation of the current control step (its frame
    /// history, or the observation itself for privileged-state latents); in
    /// lockstep, a frame history in one encoder call with the group's.
    fn encode_current(&mut self) -> Result<Tensor, ModelPlanError> {
        let start = Instant::now();
        let encoder = &self.model.encoder;
        let z = if encoder.needs_frames() {
            let history = self
                .frames
                .history(self.control_step * ENV_STEPS_PER_BLOCK)?;
            match &self.lockstep {
                Some(member) => member.encode(encoder, &history)?,
                None => encoder.encode(&history)?,
            }
            .get(0)
        } else {
            let obs = self.observation.expect(NOT_STARTED);
            encoder.encode_observations(&[obs]).get(0)
        };
        self.timers.encode += start.elapsed();
        Ok(z)
    }

    /// The target latent for the current state and where it lies on its
    /// demonstration.
    fn target_latent(&mut self, current: &Tensor) -> Result<(Tensor, Located), ModelPlanError> {
        let Some(demo) = &self.targets.demo else {
            let located = Located {
                nearest: None,
                target: self.targets.states.len() - 1,
            };
            return Ok((self.targets.goal.shallow_clone(), located));
        };
        let start = Instant::now();
        let cosine: Tensor =
            1.0 - step_distances(&demo.unsqueeze(0), current, Distance::Cosine).get(0);
        let similarities: Vec<f64> =
            Vec::<f32>::try_from(cosine.to_device(Device::Cpu).to_kind(Kind::Float))?
                .into_iter()
                .map(f64::from)
                .collect();
        let located = locate_by_similarity(&self.target, &similarities);
        self.timers.localise += start.elapsed();
        Ok((demo.get(located.target as i64), located))
    }

    fn history(&self) -> &LatentHistory {
        self.history.as_ref().expect(NOT_STARTED)
    }
}

impl<E: Env> Controller<E> for ModelPlanner<'_> {
    type Error = ModelPlanError;

    fn frames_wanted(&self) -> RenderWhen {
        let encoder = if !self.model.encoder.needs_frames() {
            RenderWhen::Never
        } else if self.history.is_none() || self.cfg.renders_after(self.control_step) {
            RenderWhen::Every
        } else {
            RenderWhen::Never
        };
        encoder.max(self.search.frames_wanted())
    }

    fn start(&mut self, obs: &Observation, frame: Option<Frame>) -> Result<(), ModelPlanError> {
        self.observation = Some(*obs);
        self.search.start(frame.as_ref());
        if self.model.encoder.needs_frames() {
            self.frames
                .push(0, frame.ok_or(MissingFrame { end: 0, missing: 0 })?);
        }
        let z = self.encode_current()?;
        let len = self.model.checkpoint.predictor.config().history;
        self.history = Some(LatentHistory::new(&z, len));
        Ok(())
    }

    fn decide(&mut self, _env: &mut E, obs: &Observation) -> Result<Choice, ModelPlanError> {
        let current = self.history().latest();
        let (target, located) = self.target_latent(&current)?;
        let history = self.history.as_ref().expect(NOT_STARTED);
        let predictor = &self.model.checkpoint.predictor;
        let mut critic = ModelCritic::new(predictor, history, &target, self.cfg.distance)
            .in_lockstep(self.lockstep.as_ref());
        let decision = self
            .search
            .decide(&mut critic, &mut self.rng, obs)
            .map_err(|e| e.into_error::<ModelPlanError>())?;
        self.timers.predict += critic.elapsed;
        Ok(Choice {
            block: decision.block,
            located,
            target_state: self.targets.states[located.target],
            score: decision.best_score,
            proposal: decision.proposal,
        })
    }

    fn observe(
        &mut self,
        block: &[f32; BLOCK_DIM],
        step: StepOutcome,
    ) -> Result<(), ModelPlanError> {
        self.observation = step.obs.last().copied().or(self.observation);
        self.search.observe(&step);
        // Frames go into the encoder's history only where every env step
        // rendered one (a policy's lone last frame is not the encoder's).
        if step.frames.len() == step.obs.len() {
            let first_frame = self.control_step * ENV_STEPS_PER_BLOCK + 1;
            for (i, frame) in step.frames.into_iter().enumerate() {
                self.frames.push(first_frame + i, frame);
            }
        }
        self.control_step += 1;
        let next = if self.cfg.observes(self.control_step) {
            self.encode_current()?
        } else {
            let start = Instant::now();
            let (latents, actions) = self.history().tensors();
            let predictor = &self.model.checkpoint.predictor;
            let block_tensor = candidate_tensor(block, 1, predictor.device());
            let imagined = tch::no_grad(|| predictor.rollout(latents, actions, &block_tensor));
            synchronize(predictor.device());
            self.timers.predict += start.elapsed();
            imagined.get(0).get(0)
        };
        self.history.as_mut().expect(NOT_STARTED).push(block, &next);
        Ok(())
    }

    fn timing(&self) -> Vec<(String, Duration)> {
        let t = self.timers;
        vec![
            ("encode".into(), t.encode),
            ("encode_demo".into(), t.encode_demo),
            ("localise".into(), t.localise),
            ("predict".into(), t.predict),
            self.search.timing(),
        ]
    }
}

/// Runs one learned-model episode end to end: the rendered demonstrations,
/// their target latents and the closed loop; with `lockstep`, the episode
/// joins that group once its planner starts and leaves it when it ends.
#[allow(clippy::too_many_arguments)]
pub fn run_model_episode<E: Env>(
    env: &mut E,
    ep: &PlanEpisode,
    model: &LiveWorldModel,
    plan: &PlanSettings,
    cfg: &ModelLoopConfig,
    policy: Option<&plannable_policy::PolicySpec>,
    video: Option<&Path>,
    lockstep: Option<&Arc<LockstepGroup>>,
) -> Result<EpisodeOutcome, ModelPlanError> {
    let (target, loop_cfg) = (&plan.target, &plan.episode_loop);
    let render = model.encoder.needs_frames() || video.is_some();
    let demos = match record_demonstrations(env, ep, target, loop_cfg.max_steps, render)? {
        Ok(demos) => demos,
        Err(omitted) => return Ok(omitted),
    };
    let search = Search::open(&plan.controller, &plan.cem, policy, loop_cfg, ep)?;
    let mut planner = ModelPlanner::new(
        model,
        search,
        target.clone(),
        cfg.clone(),
        &demos,
        loop_cfg,
        ep,
    )?
    .in_lockstep(lockstep.map(LockstepGroup::join));
    let mut filming = start_filming(video, ep, &demos, target)?;
    let outcome = run_closed_loop(
        env,
        ep,
        &demos.own,
        loop_cfg,
        &mut planner,
        filming.as_mut(),
    )?;
    if let Some(filming) = filming {
        filming.finish()?;
    }
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(feedback: Feedback, observe_every: usize) -> ModelLoopConfig {
        ModelLoopConfig {
            feedback,
            observe_every,
            distance: Distance::Cosine,
        }
    }

    #[test]
    fn observation_times_follow_the_feedback_mode() {
        let every = |c: &ModelLoopConfig| (0..12).filter(|&t| c.observes(t)).collect::<Vec<_>>();
        assert_eq!(every(&cfg(Feedback::Mpc, 1)), (0..12).collect::<Vec<_>>());
        assert_eq!(every(&cfg(Feedback::Mpc, 5)), vec![0, 5, 10]);
        assert_eq!(every(&cfg(Feedback::Imagination, 1)), vec![0]);
    }

    #[test]
    fn frames_are_rendered_exactly_for_the_histories_encoded() {
        // Simulate the schedule: which env steps get frames, and check every
        // observed history finds all 16 of its frames.
        for c in [
            cfg(Feedback::Mpc, 1),
            cfg(Feedback::Mpc, 2),
            cfg(Feedback::Mpc, 10),
            cfg(Feedback::Mpc, 25),
            cfg(Feedback::Imagination, 1),
        ] {
            let mut rendered = vec![0usize];
            for t in 0..60 {
                if c.renders_after(t) {
                    rendered.extend([2 * t + 1, 2 * t + 2]);
                }
                if c.observes(t + 1) {
                    for s in plannable_encoders::stage::history_indices(2 * (t + 1)) {
                        assert!(rendered.contains(&(s as usize)), "{c:?} t={t} frame {s}");
                    }
                }
            }
            let needed: usize = (1..=60).filter(|&t| c.observes(t)).count();
            if needed == 0 {
                assert_eq!(rendered, vec![0], "{c:?}: pure imagination renders nothing");
            }
            if c.observe_every == 25 {
                assert!(
                    rendered.len() < 2 * 60,
                    "{c:?} renders only near observations"
                );
            }
        }
    }

    #[test]
    fn settings_that_make_no_sense_are_refused_naming_the_setting() {
        let err = cfg(Feedback::Mpc, 0).validate().unwrap_err();
        assert_eq!(err.setting, "observe_every");
        assert!(err.reason.starts_with("0:"), "{err}");
        let err = cfg(Feedback::Imagination, 5).validate().unwrap_err();
        assert_eq!(err.setting, "observe_every");
        assert!(err.reason.contains("MPC feedback"), "{err}");
        assert!(cfg(Feedback::Mpc, 5).validate().is_ok());
    }
}
