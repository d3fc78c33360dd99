//! The planning room of plannable: the cross-entropy method shared by every
//! planner ([`cem`]), targets and subgoals ([`targets`]), the closed-loop
//! episode harness ([`closed_loop`]), two critics in the same loop — the
//! exact-dynamics reference ([`sim_critic`], [`sim_planner`]) and the learned
//! world model ([`model_critic`], [`model_planner`], with the live encoding
//! of [`frame_history`], [`live_encoder`], [`latent_history`] and the
//! checkpoint loading of [`world_model`]) — append-only results with resume,
//! shards and merge ([`results`]), whole runs of a condition ([`run`],
//! [`model_run`]) and the planners' benchmarks ([`bench`],
//! [`bench_control_step`]).

pub mod cem;
pub mod closed_loop;
pub mod frame_history;
pub mod latent_history;
pub mod live_encoder;
pub mod model_critic;
pub mod model_planner;
pub mod model_run;
pub mod run;
pub mod sim_critic;
pub mod sim_planner;
pub mod targets;
pub mod world_model;

pub use cem::{Cem, CemConfig, Critic};
pub use model_planner::{Feedback, ModelLoopConfig};
pub use targets::{GoalReset, TargetSpec};
pub use world_model::{LiveWorldModel, WorldModelSpec};
