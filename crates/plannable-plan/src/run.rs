//! `plannable plan`: many closed-loop episodes of one condition, in parallel
//! workers, appended to a results file as they finish; reruns resume.

use crate::cem::CemConfig;
use crate::closed_loop::{run_sim_episode, LoopConfig, PlanEpisode};
use crate::results::{Condition, ResultsError, ResultsFile, Shard};
use crate::targets::TargetSpec;
use plannable_sim::{JobError, Pool, PoolItem, PythonEnv, SimError, Task};
use serde::Serialize;
use std::ops::ControlFlow;
use std::path::Path;

/// The settings that define a condition of the exact-dynamics planner.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SimCondition {
    /// Always `sim`: the exact-dynamics reference.
    pub critic: &'static str,
    /// The target.
    pub target: TargetSpec,
    /// The CEM search.
    pub cem: CemConfig,
    /// The budget, candidates x rollout steps x iterations.
    pub budget: String,
    /// The episode loop.
    pub episode_loop: LoopConfig,
    /// Episode `e` resets with `seed_base + e`.
    pub seed_base: u64,
}

/// What can stop a planning run.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The simulator failed (after one retry for a dead worker).
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The results file could not be used.
    #[error(transparent)]
    Results(#[from] ResultsError),
}

impl JobError for PlanError {
    fn worker_died(&self) -> bool {
        matches!(self, PlanError::Sim(e) if e.worker_died())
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

/// Runs (or resumes) the exact-dynamics condition on episodes `0..episodes`
/// of every task (this shard of them), appending to `out`.
#[allow(clippy::too_many_arguments)]
pub fn run_sim_condition(
    python: &PythonEnv,
    tasks: &[Task],
    episodes: u64,
    shard: Shard,
    jobs: usize,
    condition: &SimCondition,
    out: &Path,
    mut on_episode: impl FnMut(&PlanEpisode, &crate::closed_loop::EpisodeOutcome, usize, usize),
) -> Result<PlanReport, PlanError> {
    let mut results = ResultsFile::open(out, Condition::of(condition))?;
    let all: Vec<PlanEpisode> = tasks
        .iter()
        .flat_map(|&task| {
            (0..episodes).map(move |e| PlanEpisode {
                task,
                episode: e,
                seed: condition.seed_base + e,
            })
        })
        .collect();
    let mine = shard.select(all);
    let planned = mine.len();
    let todo: Vec<Item> = mine
        .into_iter()
        .filter(|ep| !results.contains(ep.task.name(), ep.episode))
        .map(Item)
        .collect();
    let mut report = PlanReport {
        planned,
        skipped: planned - todo.len(),
        ..PlanReport::default()
    };
    let pool = Pool::new(python.clone(), None, jobs);
    let mut failure = None;
    pool.run(
        todo,
        |env, item| {
            run_sim_episode(
                env,
                &item.0,
                &condition.cem,
                &condition.target,
                &condition.episode_loop,
            )
            .map_err(PlanError::from)
        },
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
