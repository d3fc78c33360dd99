//! The simulator room of plannable: the [`Env`] trait, the task vocabulary of
//! PROTOCOL.md section 2, and the real Meta-World backend, a Rust client that
//! spawns and talks to Python worker processes (see `docs/worker-protocol.md`),
//! with a [`Pool`] that runs several in parallel.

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
