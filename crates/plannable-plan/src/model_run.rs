//! `plannable plan --critic model`: the learned-model condition, run by the
//! same runner as the exact-dynamics one ([`run_condition`]).
//!
//! Each worker thread of the pool keeps its own world model (loaded on its
//! first episode and reused), because the encoder zoo hands out encoders
//! that cannot move between threads; its libtorch uses `threads` intra-op
//! threads, so that `--jobs` workers share the cores instead of each
//! claiming all of them.

use crate::closed_loop::PlanEpisode;
use crate::model_planner::{run_model_episode, ModelLoopConfig};
use crate::run::{run_condition, PlanError, PlanReport, PlanSettings, RunScope};
use crate::world_model::{LiveWorldModel, WorldModelError, WorldModelIdentity, WorldModelSpec};
use plannable_policy::PolicySpec;
use plannable_results::Condition;
use plannable_results::EpisodeOutcome;
use plannable_sim::PythonEnv;
use serde::Serialize;
use std::cell::RefCell;
use std::path::Path;
use std::rc::Rc;

/// The settings that define a condition of the learned-model planner.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelCondition {
    /// Always `model`: the learned world model.
    pub critic: &'static str,
    /// The encoder, its latents and the predictor.
    pub world_model: WorldModelIdentity,
    /// Feedback, observation interval and score distance.
    pub model_loop: ModelLoopConfig,
    /// Search, target and episodes.
    #[serde(flatten)]
    pub plan: PlanSettings,
}

thread_local! {
    /// This worker thread's world model, with the spec it was loaded from.
    static WORKER_MODEL: RefCell<Option<(WorldModelSpec, Rc<LiveWorldModel>)>> =
        const { RefCell::new(None) };
}

/// This thread's world model for `spec` (loaded once per thread).
fn worker_model(
    spec: &WorldModelSpec,
    threads: usize,
) -> Result<Rc<LiveWorldModel>, WorldModelError> {
    WORKER_MODEL.with(|slot| {
        let mut slot = slot.borrow_mut();
        if let Some((loaded, model)) = slot.as_ref() {
            if loaded == spec {
                return Ok(Rc::clone(model));
            }
        }
        tch::set_num_threads(threads as i32);
        let model = Rc::new(LiveWorldModel::load(spec)?.0);
        *slot = Some((spec.clone(), Rc::clone(&model)));
        Ok(model)
    })
}

/// Loads the world model of `spec` on this thread with `threads` libtorch
/// threads, to check it before a run and name its condition; returns its
/// identity (the model itself is dropped: each worker loads its own).
pub fn identify_world_model(
    spec: &WorldModelSpec,
    threads: usize,
) -> Result<WorldModelIdentity, WorldModelError> {
    tch::set_num_threads(threads as i32);
    Ok(LiveWorldModel::load(spec)?.1)
}

/// The libtorch intra-op threads of each of `jobs` workers on `cores` cores:
/// an equal share, at least one.
pub fn threads_per_job(cores: usize, jobs: usize) -> usize {
    (cores / jobs.max(1)).max(1)
}

/// Runs (or resumes) the learned-model `condition` on `scope`, each worker
/// loading the world model of `spec` with `threads` libtorch threads,
/// appending to `out`.
pub fn run_model_condition(
    python: &PythonEnv,
    scope: &RunScope,
    spec: &WorldModelSpec,
    threads: usize,
    condition: &ModelCondition,
    out: &Path,
    on_episode: impl FnMut(&PlanEpisode, &EpisodeOutcome, usize, usize),
) -> Result<PlanReport, PlanError> {
    let plan = &condition.plan;
    run_condition(
        python,
        scope.render_settings(
            !condition.world_model.is_privileged_state()
                || scope.policy.as_ref().is_some_and(PolicySpec::needs_image),
        ),
        scope.jobs,
        scope.episodes(plan.seed_base),
        Condition::of(condition),
        out,
        |env, ep| {
            let model = worker_model(spec, threads)?;
            Ok(run_model_episode(
                env,
                ep,
                &model,
                plan,
                &condition.model_loop,
                scope.policy.as_ref(),
                scope.video_of(ep).as_deref(),
            )?)
        },
        on_episode,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn workers_share_the_cores() {
        assert_eq!(threads_per_job(2, 2), 1);
        assert_eq!(threads_per_job(16, 4), 4);
        assert_eq!(threads_per_job(2, 8), 1);
        assert_eq!(threads_per_job(8, 0), 8);
    }
}
