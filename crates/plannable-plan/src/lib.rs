//! Closed-loop planning (PROTOCOL.md section 5): one episode loop, two
//! critics.
//!
//! - [`Cem`] (shaped by [`CemConfig`]) searches action blocks for any
//!   [`Critic`]; [`TargetSpec`] says what it aims at (demonstration subgoals
//!   or the goal);
//! - [`closed_loop::run_closed_loop`] runs an episode with a
//!   [`closed_loop::Controller`]: the exact-dynamics reference
//!   ([`sim_planner`], real-simulator branch rollouts) or the learned world
//!   model ([`model_planner`]: a [`LiveWorldModel`], i.e. a
//!   `plannable_model::TrainedModel` with its [`live_encoder::LiveEncoder`]);
//! - [`select`]: what a planner searches with: CEM, or a policy's
//!   proposals scored by the critic (PROTOCOL.md section 6), or the policy
//!   alone;
//! - [`run`] and [`model_run`] run a whole condition over tasks and episodes
//!   into an append-only results file (`plannable_results`), resumable and
//!   shardable.

pub mod cem;
pub mod closed_loop;
pub mod frame_history;
pub mod latent_history;
pub mod live_encoder;
pub mod lockstep;
pub mod model_critic;
pub mod model_planner;
pub mod model_run;
pub mod run;
pub mod select;
pub mod sim_critic;
pub mod sim_planner;
pub mod targets;
pub mod video;
pub mod world_model;

pub use cem::{Cem, CemConfig, Critic};
pub use model_planner::{Feedback, ModelLoopConfig};
pub use targets::{GoalReset, TargetSpec};
pub use world_model::{LiveWorldModel, WorldModelSpec};
