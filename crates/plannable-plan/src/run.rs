//! `plannable plan`: many closed-loop episodes of one condition, in parallel
//! workers, appended to a results file as they finish; reruns resume. The
//! runner is the same for every critic; [`run_sim_condition`] runs the
//! exact-dynamics planner, [`crate::model_run`] the learned one.

use crate::cem::CemConfig;
use crate::closed_loop::{LoopConfig, PlanEpisode};
use crate::model_planner::ModelPlanError;
use crate::select::ControllerSpec;
use crate::sim_planner::run_sim_episode;
use crate::targets::TargetSpec;
use crate::video::{VideoError, VideoSettings};
use crate::world_model::WorldModelError;
use plannable_policy::{PolicySpec, ProposalError};
use plannable_results::EpisodeOutcome;
use plannable_results::{Condition, ResultsError, ResultsFile, Shard};
use plannable_sim::{
    JobError, MetaWorld, Pool, PoolItem, PythonEnv, RenderSettings, SimError, Task,
};
use serde::Serialize;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

/// The settings every planner's condition shares: the search, the target
/// and the episodes. Conditions differ only in their critic.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanSettings {
    /// The target.
    pub target: TargetSpec,
    /// The CEM search.
    pub cem: CemConfig,
    /// The budget, candidates x rollout steps x iterations (or the proposals).
    pub budget: String,
    /// What searches: CEM, or a policy's proposals (left out for CEM, so
    /// that CEM conditions keep the hash they had before selection existed).
    #[serde(skip_serializing_if = "ControllerSpec::is_cem")]
    pub controller: ControllerSpec,
    /// The episode loop.
    pub episode_loop: LoopConfig,
    /// Episode `e` resets with `seed_base + e`.
    pub seed_base: u64,
}

/// The settings that define a condition of the exact-dynamics planner.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SimCondition {
    /// Always `sim`: the exact-dynamics reference.
    pub critic: &'static str,
    /// Search, target and episodes.
    #[serde(flatten)]
    pub plan: PlanSettings,
}

/// Which episodes a run covers and how many run at once.
#[derive(Clone, Debug, PartialEq)]
pub struct RunScope {
    /// The tasks.
    pub tasks: Vec<Task>,
    /// Episodes `0..episodes` of each task.
    pub episodes: u64,
    /// This run's slice of the (task, episode) list.
    pub shard: Shard,
    /// Parallel worker processes.
    pub jobs: usize,
    /// The episodes filmed, if any (not part of the condition).
    pub video: Option<VideoSettings>,
    /// Where a proposal controller's policy comes from (its identity is in
    /// the condition).
    pub policy: Option<PolicySpec>,
}

impl RunScope {
    /// The video of `ep`, if it is filmed.
    pub fn video_of(&self, ep: &PlanEpisode) -> Option<PathBuf> {
        self.video
            .as_ref()
            .and_then(|v| v.path_for(ep.task.name(), ep.episode))
    }

    /// The render settings the workers need: none when nothing is rendered.
    pub fn render_settings(&self, frames_needed: bool) -> Option<RenderSettings> {
        (frames_needed || self.video.is_some()).then(RenderSettings::default)
    }

    /// This shard's episodes, task by task, reset seeds from `seed_base`.
    pub fn episodes(&self, seed_base: u64) -> Vec<PlanEpisode> {
        let all = self
            .tasks
            .iter()
            .flat_map(|&task| {
                (0..self.episodes).map(move |e| PlanEpisode {
                    task,
                    episode: e,
                    seed: seed_base + e,
                })
            })
            .collect();
        self.shard.select(all)
    }
}

/// What can stop a planning run, with either critic.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The simulator failed (after one retry for a dead worker).
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The results file could not be used.
    #[error(transparent)]
    Results(#[from] ResultsError),
    /// An episode's video could not be written.
    #[error(transparent)]
    Video(#[from] VideoError),
    /// A learned-model episode failed.
    #[error(transparent)]
    Episode(#[from] ModelPlanError),
    /// A worker could not load the world model.
    #[error(transparent)]
    WorldModel(#[from] WorldModelError),
    /// The proposal policy failed.
    #[error(transparent)]
    Policy(#[from] ProposalError),
}

impl plannable_core::Classify for PlanError {
    fn is_input_error(&self) -> bool {
        match self {
            PlanError::Sim(e) => e.is_input_error(),
            PlanError::Results(e) => e.is_input_error(),
            PlanError::Video(e) => e.is_input_error(),
            PlanError::Episode(e) => e.is_input_error(),
            PlanError::WorldModel(e) => e.is_input_error(),
            PlanError::Policy(e) => e.is_input_error(),
        }
    }
}

impl JobError for PlanError {
    fn worker_died(&self) -> bool {
        match self {
            PlanError::Sim(e) | PlanError::Episode(ModelPlanError::Sim(e)) => e.worker_died(),
            _ => false,
        }
    }
}

/// Counts of one run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PlanReport {
    /// Episodes of this shard.
    pub planned: usize,
    /// Already in the results file.
    pub skipped: usize,
    /// Run now.
    pub ran: usize,
    /// Of those, omitted because the expert failed.
    pub omitted: usize,
    /// Of those, solved.
    pub successes: usize,
}

struct Item(PlanEpisode);

impl PoolItem for Item {
    fn task(&self) -> Task {
        self.0.task
    }
}

/// Runs (or resumes) `condition` on `episodes` (skipping those already in
/// `out`) with `work` on `jobs` workers rendering with `render`, appending
/// each outcome as it arrives and calling `on_episode(episode, outcome,
/// done, total)`.
#[allow(clippy::too_many_arguments)]
pub fn run_condition<E, W>(
    python: &PythonEnv,
    render: Option<RenderSettings>,
    jobs: usize,
    episodes: Vec<PlanEpisode>,
    condition: Condition,
    out: &Path,
    work: W,
    mut on_episode: impl FnMut(&PlanEpisode, &EpisodeOutcome, usize, usize),
) -> Result<PlanReport, E>
where
    E: JobError + From<ResultsError> + Send,
    W: Fn(&mut MetaWorld, &PlanEpisode) -> Result<EpisodeOutcome, E> + Sync,
{
    let mut results = ResultsFile::open(out, condition)?;
    let planned = episodes.len();
    let todo: Vec<Item> = episodes
        .into_iter()
        .filter(|ep| !results.contains(ep.task.name(), ep.episode))
        .map(Item)
        .collect();
    let mut report = PlanReport {
        planned,
        skipped: planned - todo.len(),
        ..PlanReport::default()
    };
    let pool = Pool::new(python.clone(), render, jobs);
    let mut failure = None;
    pool.run(
        todo,
        |env, item| work(env, &item.0),
        |_, item, result| {
            let outcome = match result {
                Ok(o) => o,
                Err(e) => {
                    failure = Some(e);
                    return ControlFlow::Break(());
                }
            };
            let ep = &item.0;
            report.ran += 1;
            report.omitted += usize::from(outcome.omitted.is_some());
            report.successes += usize::from(outcome.success);
            on_episode(ep, &outcome, report.skipped + report.ran, planned);
            if let Err(e) = results.append(ep.task.name(), ep.episode, ep.seed, outcome) {
                failure = Some(e.into());
                return ControlFlow::Break(());
            }
            ControlFlow::Continue(())
        },
    );
    match failure {
        Some(e) => Err(e),
        None => Ok(report),
    }
}

/// Runs (or resumes) the exact-dynamics condition on `scope`, appending to `out`.
pub fn run_sim_condition(
    python: &PythonEnv,
    scope: &RunScope,
    condition: &SimCondition,
    out: &Path,
    on_episode: impl FnMut(&PlanEpisode, &EpisodeOutcome, usize, usize),
) -> Result<PlanReport, PlanError> {
    let plan = &condition.plan;
    run_condition(
        python,
        scope.render_settings(scope.policy.as_ref().is_some_and(PolicySpec::needs_image)),
        scope.jobs,
        scope.episodes(plan.seed_base),
        Condition::of(condition),
        out,
        |env, ep| {
            let video = scope.video_of(ep);
            run_sim_episode(env, ep, plan, scope.policy.as_ref(), video.as_deref())
        },
        on_episode,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sim_condition_serialises_as_before_the_shared_settings() {
        let condition = SimCondition {
            critic: "sim",
            plan: PlanSettings {
                target: TargetSpec::Subgoal { lookahead: 5 },
                cem: CemConfig::default(),
                budget: CemConfig::default().budget(),
                controller: ControllerSpec::Cem,
                episode_loop: LoopConfig {
                    max_steps: 200,
                    plan_seed: 0,
                },
                seed_base: 10_000,
            },
        };
        // The hash of results files written before the settings were shared
        // (`plannable plan --critic sim` with every default).
        let json = serde_json::json!({
            "critic": "sim",
            "target": {"kind": "subgoal", "lookahead": 5},
            "cem": {"candidates": 100, "elites": 10, "iterations": 3, "horizon": 5,
                    "init_std": 1.0, "warm_start": true},
            "budget": "100x5x3",
            "episode_loop": {"max_steps": 200, "plan_seed": 0},
            "seed_base": 10000,
        });
        assert_eq!(Condition::of(&condition), Condition::of(&json));
    }

    #[test]
    fn scopes_list_this_shards_episodes_with_their_seeds() {
        let scope = RunScope {
            tasks: vec![
                Task::parse("reach").unwrap(),
                Task::parse("door-open").unwrap(),
            ],
            episodes: 3,
            shard: Shard::parse("1/2").unwrap(),
            jobs: 1,
            video: None,
            policy: None,
        };
        let eps = scope.episodes(100);
        let keys: Vec<(&str, u64, u64)> = eps
            .iter()
            .map(|e| (e.task.name(), e.episode, e.seed))
            .collect();
        assert_eq!(
            keys,
            vec![
                ("reach", 1, 101),
                ("door-open", 0, 100),
                ("door-open", 2, 102)
            ]
        );
    }
}
