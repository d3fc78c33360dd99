//! The simulator: this crate drives the real Meta-World through Python
//! worker processes (see `docs/worker-protocol.md`).
//!
//! - [`Env`] is what every planner and collector steps: reset by seed, step
//!   with optional rendering, save and restore the full simulator state, and
//!   batched branch rollouts for the exact-dynamics critic;
//! - [`MetaWorld`] implements it over one worker; [`Pool`] runs several in
//!   parallel and restarts a worker that dies;
//! - [`Task`] and [`parse_task_list`] are the task vocabulary of PROTOCOL.md
//!   section 2 (the 50 v3 tasks and the named sets);
//! - errors are [`SimError`].

pub mod env;
pub mod error;
pub mod pool;
pub mod python;
pub mod tasks;
pub mod wire;
pub mod worker;

pub use env::{
    Action, AppliedRender, BranchOutcome, Env, Frame, Observation, RenderSettings, RenderWhen,
    SimState, State7, StepOutcome,
};
pub use error::SimError;
pub use pool::{default_jobs, JobError, Pool, PoolItem};
pub use python::PythonEnv;
pub use tasks::{parse_task_list, Task, TaskGroup};
pub use worker::{MetaWorld, WorkerInfo};
