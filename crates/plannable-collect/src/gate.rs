//! The expert gate of PROTOCOL.md section 2: a task is used only if its
//! scripted expert succeeds in at least 95% of 10 gate episodes within 200 env
//! steps.

use crate::episode::{run_episode, EpisodeSpec, Mode, RandomActions};
use plannable_sim::{Pool, PoolItem, SimError, Task};
use serde::Serialize;

/// Gate settings (the protocol's defaults in [`GateConfig::default`]).
#[derive(Clone, Debug)]
pub struct GateConfig {
    /// Gate episodes per task.
    pub episodes: u64,
    /// Seed of gate episode 0; episode `e` resets with `seed_base + e`.
    pub seed_base: u64,
    /// Env-step limit per episode.
    pub max_steps: usize,
    /// Success rate needed to pass, in [0, 1].
    pub pass_rate: f64,
}

impl Default for GateConfig {
    fn default() -> Self {
        GateConfig {
            episodes: 10,
            seed_base: plannable_core::protocol::EVAL_SEED_BASE,
            max_steps: plannable_core::protocol::EPISODE_ENV_STEPS,
            pass_rate: 0.95,
        }
    }
}

/// One task's gate outcome.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct GateResult {
    /// The task.
    pub task: String,
    /// Episodes run.
    pub episodes: u64,
    /// Episodes the expert solved within the limit.
    pub successes: u64,
    /// Whether the task passes the gate.
    pub passed: bool,
    /// Median env steps to success over the solved episodes.
    pub median_steps: Option<f64>,
    /// The episodes the expert failed (omitted from every condition).
    pub failed_episodes: Vec<u64>,
}

struct GateItem(EpisodeSpec);

impl PoolItem for GateItem {
    fn task(&self) -> Task {
        self.0.task
    }
}

/// Runs the gate on every task with the pool (no rendering); `on_episode` is
/// called after each finished episode (for progress).
pub fn run_gate(
    pool: &Pool,
    tasks: &[Task],
    cfg: &GateConfig,
    mut on_episode: impl FnMut(),
) -> Result<Vec<GateResult>, SimError> {
    let items: Vec<GateItem> = tasks
        .iter()
        .flat_map(|&task| {
            (0..cfg.episodes).map(move |e| {
                GateItem(EpisodeSpec {
                    task,
                    mode: Mode::Expert,
                    episode: e,
                    seed: cfg.seed_base + e,
                    max_steps: cfg.max_steps,
                    stop_on_success: true,
                    render: false,
                    random_actions: RandomActions::Uniform,
                    action_seed: 0,
                })
            })
        })
        .collect();
    let outcomes = pool.run_all(
        items,
        |env, item| run_episode(env, &item.0).map(|rec| rec.steps_to_success()),
        &mut on_episode,
    )?;
    let per_task = cfg.episodes as usize;
    Ok(tasks
        .iter()
        .zip(outcomes.chunks(per_task.max(1)))
        .map(|(task, chunk)| summarise(*task, chunk, cfg.pass_rate))
        .collect())
}

fn summarise(task: Task, steps: &[Option<usize>], pass_rate: f64) -> GateResult {
    let mut solved: Vec<usize> = steps.iter().flatten().copied().collect();
    solved.sort_unstable();
    let successes = solved.len() as u64;
    let episodes = steps.len() as u64;
    GateResult {
        task: task.name().to_string(),
        episodes,
        successes,
        passed: episodes > 0 && successes as f64 >= pass_rate * episodes as f64 - 1e-9,
        median_steps: median(&solved),
        failed_episodes: steps
            .iter()
            .enumerate()
            .filter(|(_, s)| s.is_none())
            .map(|(e, _)| e as u64)
            .collect(),
    }
}

fn median(sorted: &[usize]) -> Option<f64> {
    match sorted.len() {
        0 => None,
        n if n % 2 == 1 => Some(sorted[n / 2] as f64),
        n => Some((sorted[n / 2 - 1] + sorted[n / 2]) as f64 / 2.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pass_needs_the_rate_and_failures_are_listed() {
        let task = Task::parse("reach").unwrap();
        let nine: Vec<_> = (0..10)
            .map(|e| if e == 3 { None } else { Some(40 + e) })
            .collect();
        let r = summarise(task, &nine, 0.95);
        assert_eq!((r.successes, r.passed), (9, false));
        assert_eq!(r.failed_episodes, vec![3]);
        assert_eq!(r.median_steps, Some(45.0));
        let r = summarise(task, &nine, 0.9);
        assert!(r.passed, "9/10 passes at 90%");
    }
}
