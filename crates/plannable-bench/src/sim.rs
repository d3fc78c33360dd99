//! `plannable bench sim`: env steps/s through the worker against the same
//! loop in plain Python, and branch-rollout throughput.

use plannable_core::protocol::{ACTION_DIM, ENV_STEPS_PER_BLOCK};
use plannable_sim::worker::MetaWorld;
use plannable_sim::{Action, Env, PythonEnv, RenderSettings, RenderWhen, SimError, Task};
use serde::Serialize;
use std::time::Instant;

/// What to measure.
#[derive(Clone, Debug)]
pub struct SimBenchConfig {
    /// Task to measure on.
    pub task: Task,
    /// Env steps per timed loop.
    pub steps: usize,
    /// Candidates per branch request.
    pub candidates: usize,
    /// Control steps (blocks) per candidate.
    pub blocks: usize,
    /// Branch requests to time.
    pub branch_repeats: usize,
    /// Rendering used for the rendered loop.
    pub render: RenderSettings,
}

/// One measured loop.
#[derive(Clone, Debug, Serialize)]
pub struct Throughput {
    /// What was measured.
    pub what: String,
    /// Units done per second.
    pub per_second: f64,
    /// The unit (`env steps`, `candidate control steps`).
    pub unit: String,
}

/// The benchmark's results.
#[derive(Clone, Debug, Serialize)]
pub struct SimBenchReport {
    /// The task measured.
    pub task: String,
    /// Every measured loop.
    pub rows: Vec<Throughput>,
}

/// Runs the benchmark on fresh workers.
pub fn bench_sim(python: &PythonEnv, cfg: &SimBenchConfig) -> Result<SimBenchReport, SimError> {
    let mut rows = Vec::new();
    for render in [None, Some(&cfg.render)] {
        let label = if render.is_some() {
            format!("step + render {}x{}", cfg.render.width, cfg.render.height)
        } else {
            "step".to_string()
        };
        let mut env = MetaWorld::open(python, cfg.task, render)?;
        env.reset(0, false)?;
        let python_secs = env.bench_in_python(cfg.steps as u64, render.is_some())?;
        rows.push(rate(
            format!("{label}, plain Python loop"),
            cfg.steps,
            python_secs,
            "env steps",
        ));
        let when = if render.is_some() {
            RenderWhen::Last
        } else {
            RenderWhen::Never
        };
        let secs = timed_steps(&mut env, cfg.steps, when)?;
        rows.push(rate(
            format!("{label}, through the worker"),
            cfg.steps,
            secs,
            "env steps",
        ));
        env.close()?;
    }
    let mut env = MetaWorld::open(python, cfg.task, None)?;
    env.reset(0, false)?;
    let steps = cfg.blocks * ENV_STEPS_PER_BLOCK;
    let actions = pseudo_random_actions(cfg.candidates * steps);
    for with_success in [false, true] {
        let start = Instant::now();
        for _ in 0..cfg.branch_repeats {
            env.branch(&actions, steps, with_success)?;
        }
        let what = format!(
            "branch {}x{} blocks{}",
            cfg.candidates,
            cfg.blocks,
            if with_success {
                ", with success"
            } else {
                ", states only"
            }
        );
        rows.push(rate(
            what,
            cfg.branch_repeats * cfg.candidates * cfg.blocks,
            start.elapsed().as_secs_f64(),
            "candidate control steps",
        ));
    }
    env.close()?;
    Ok(SimBenchReport {
        task: cfg.task.name().to_string(),
        rows,
    })
}

fn timed_steps(env: &mut MetaWorld, steps: usize, when: RenderWhen) -> Result<f64, SimError> {
    let actions = pseudo_random_actions(steps);
    let start = Instant::now();
    for (i, a) in actions.iter().enumerate() {
        // Stay clear of the env's own 500-step limit, as the Python loop does.
        if i > 0 && i % 400 == 0 {
            env.reset(0, false)?;
        }
        env.step(std::slice::from_ref(a), when)?;
    }
    Ok(start.elapsed().as_secs_f64())
}

/// Fixed, well-spread actions in [-1, 1] (a benchmark needs no statistics).
fn pseudo_random_actions(n: usize) -> Vec<Action> {
    (0..n)
        .map(|i| {
            std::array::from_fn(|d| {
                let x = ((i * ACTION_DIM + d) as f32 * 0.618_034).fract();
                2.0 * x - 1.0
            })
        })
        .collect()
}

fn rate(what: String, units: usize, secs: f64, unit: &str) -> Throughput {
    Throughput {
        what,
        per_second: units as f64 / secs.max(1e-9),
        unit: unit.to_string(),
    }
}
