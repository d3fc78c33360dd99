//! `plannable bench plan`: decisions per second of the exact-dynamics
//! planner on one worker and on several in parallel, and the share of the
//! critic's time spent in IPC rather than simulation.

use plannable_plan::cem::{env_actions, Cem, CemConfig};
use plannable_plan::closed_loop::{
    record_demonstration, Controller, Demonstrations, LoopConfig, PlanEpisode,
};
use plannable_plan::run::PlanError;
use plannable_plan::select::Search;
use plannable_plan::sim_planner::SimPlanner;
use plannable_plan::targets::TargetSpec;
use plannable_sim::{Env, Pool, PoolItem, PythonEnv, RenderWhen, Task};
use serde::Serialize;
use std::time::{Duration, Instant};

/// One measured configuration.
#[derive(Clone, Debug, Serialize)]
pub struct PlanBenchRow {
    /// Parallel workers.
    pub jobs: usize,
    /// Decisions made in total.
    pub decisions: usize,
    /// Decisions per second over all workers.
    pub decisions_per_second: f64,
    /// Mean wall time of one decision on one worker, ms.
    pub ms_per_decision: f64,
    /// Share of the critic's wall time the worker spent simulating.
    pub simulate_share: f64,
    /// Share spent in transport (request, reply, decoding).
    pub ipc_share: f64,
}

struct Item(PlanEpisode);

impl PoolItem for Item {
    fn task(&self) -> Task {
        self.0.task
    }
}

/// Runs `decisions` consecutive decisions (executing each chosen block) from
/// episode 0's reset on each of `jobs` workers in parallel, for each entry of
/// `jobs_list`.
pub fn bench_plan(
    python: &PythonEnv,
    task: Task,
    cem: &CemConfig,
    decisions: usize,
    jobs_list: &[usize],
) -> Result<Vec<PlanBenchRow>, PlanError> {
    let cfg = LoopConfig {
        max_steps: 200,
        plan_seed: 0,
    };
    let mut rows = Vec::new();
    for &jobs in jobs_list {
        let pool = Pool::new(python.clone(), None, jobs);
        let items: Vec<Item> = (0..jobs as u64)
            .map(|e| {
                Item(PlanEpisode {
                    task,
                    episode: e,
                    seed: 10_000 + e,
                })
            })
            .collect();
        // Each worker times its own decisions, after its start-up and demonstration.
        let timings: Vec<(Duration, Duration, Duration)> = pool.run_all(
            items,
            |env, item| {
                let target = TargetSpec::Subgoal { lookahead: 5 };
                let demos = Demonstrations {
                    own: record_demonstration(env, task, item.0.seed, cfg.max_steps, false)?,
                    other: None,
                };
                let mut planner = SimPlanner::new(
                    Search::Cem(Cem::new(cem.clone())),
                    target,
                    &demos,
                    &cfg,
                    &item.0,
                );
                let (mut obs, _) = env.reset(item.0.seed, false)?;
                let t = Instant::now();
                for _ in 0..decisions {
                    let block = planner.decide(env, &obs)?.block;
                    obs = *env
                        .step(&env_actions(&block), RenderWhen::Never)?
                        .obs
                        .last()
                        .expect("two steps");
                }
                let spent = t.elapsed();
                let (simulate, ipc) = planner.critic_time();
                Ok::<_, PlanError>((spent, simulate, ipc))
            },
            || {},
        )?;
        let total = decisions * jobs;
        let slowest = timings.iter().map(|t| t.0).max().unwrap_or_default();
        let simulate: Duration = timings.iter().map(|t| t.1).sum();
        let ipc: Duration = timings.iter().map(|t| t.2).sum();
        let critic = (simulate + ipc).as_secs_f64().max(1e-9);
        let mean_ms = timings.iter().map(|t| t.0.as_secs_f64()).sum::<f64>() * 1e3 / total as f64;
        rows.push(PlanBenchRow {
            jobs,
            decisions: total,
            decisions_per_second: total as f64 / slowest.as_secs_f64().max(1e-9),
            ms_per_decision: mean_ms,
            simulate_share: simulate.as_secs_f64() / critic,
            ipc_share: ipc.as_secs_f64() / critic,
        });
    }
    Ok(rows)
}
