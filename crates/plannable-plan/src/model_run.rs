//! `plannable plan --critic model`: the learned-model condition, run by the
//! same runner as the exact-dynamics one ([`run_condition`]).
//!
//! Each worker thread of the pool keeps its own world model (loaded on its
//! first episode and reused), because the encoder zoo hands out encoders
//! that cannot move between threads; its libtorch uses `threads` intra-op
//! threads, so that `--jobs` workers share the cores instead of each
//! claiming all of them.
//!
//! With `lockstep` `M > 1` the workers form groups of `M` (in the order
//! they start): the episodes a group's workers run at the same time score
//! their CEM candidates in one predictor call and encode their observations
//! in one encoder call ([`crate::lockstep`]; the same decisions). Like `jobs`, `lockstep` is not part of the condition.

use crate::closed_loop::PlanEpisode;
use crate::lockstep::LockstepGroup;
use crate::model_planner::{run_model_episode, ModelLoopConfig};
use crate::run::{run_condition, PlanError, PlanReport, PlanSettings, RunScope};
use crate::world_model::{LiveWorldModel, WorldModelError, WorldModelIdentity, WorldModelSpec};
use plannable_policy::PolicySpec;
use plannable_results::Condition;
use plannable_results::EpisodeOutcome;
use plannable_sim::PythonEnv;
use serde::Serialize;
use std::cell::RefCell;
use std::collections::HashMap;
use std::path::Path;
use std::rc::Rc;
use std::sync::{Arc, Mutex};
use std::thread::ThreadId;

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

/// The lockstep groups of a run's workers: worker `i` (in the order they
/// ask) joins group `i / size`.
struct WorkerGroups {
    size: usize,
    assigned: Mutex<Assigned>,
}

/// Each worker thread's group, and the group being filled.
#[derive(Default)]
struct Assigned {
    by_thread: HashMap<ThreadId, Arc<LockstepGroup>>,
    filling: Option<Arc<LockstepGroup>>,
}

impl WorkerGroups {
    fn new(size: usize) -> WorkerGroups {
        WorkerGroups {
            size,
            assigned: Mutex::default(),
        }
    }

    /// This worker thread's group; none without lockstep.
    fn of_this_worker(&self) -> Option<Arc<LockstepGroup>> {
        if self.size <= 1 {
            return None;
        }
        let mut guard = self.assigned.lock().unwrap_or_else(|e| e.into_inner());
        let Assigned { by_thread, filling } = &mut *guard;
        let workers = by_thread.len();
        let group = by_thread
            .entry(std::thread::current().id())
            .or_insert_with(|| {
                if workers.is_multiple_of(self.size) {
                    *filling = Some(LockstepGroup::new());
                }
                Arc::clone(filling.as_ref().expect("a group is being filled"))
            });
        Some(Arc::clone(group))
    }
}

/// Runs (or resumes) the learned-model `condition` on `scope`, each worker
/// loading the world model of `spec` with `threads` libtorch threads and
/// scoring in lockstep groups of `lockstep` workers, appending to `out`.
#[allow(clippy::too_many_arguments)]
pub fn run_model_condition(
    python: &PythonEnv,
    scope: &RunScope,
    spec: &WorldModelSpec,
    threads: usize,
    lockstep: usize,
    condition: &ModelCondition,
    out: &Path,
    on_episode: impl FnMut(&PlanEpisode, &EpisodeOutcome, usize, usize),
) -> Result<PlanReport, PlanError> {
    let plan = &condition.plan;
    let groups = WorkerGroups::new(lockstep);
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
                groups.of_this_worker().as_ref(),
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

    #[test]
    fn workers_form_lockstep_groups_in_the_order_they_start() {
        assert!(WorkerGroups::new(1).of_this_worker().is_none());
        let groups = WorkerGroups::new(2);
        let mine = groups.of_this_worker().unwrap();
        assert!(Arc::ptr_eq(&mine, &groups.of_this_worker().unwrap()));
        let others: Vec<Arc<LockstepGroup>> = (0..3)
            .map(|_| {
                std::thread::scope(|s| s.spawn(|| groups.of_this_worker().unwrap()).join().unwrap())
            })
            .collect();
        assert!(
            Arc::ptr_eq(&mine, &others[0]),
            "workers 0 and 1 share a group"
        );
        assert!(!Arc::ptr_eq(&mine, &others[1]));
        assert!(
            Arc::ptr_eq(&others[1], &others[2]),
            "workers 2 and 3 share the next"
        );
    }
}
