//! The planning room of plannable: the cross-entropy method shared by every
//! planner ([`cem`]), targets and subgoals ([`targets`]), the closed-loop
//! episode harness ([`closed_loop`]), the exact-dynamics critic
//! ([`sim_critic`]), append-only results with resume, shards and merge
//! ([`results`]), and whole runs of a condition ([`run`]).

pub mod bench;
pub mod cem;
pub mod closed_loop;
pub mod results;
pub mod run;
pub mod sim_critic;
pub mod targets;

pub use cem::{Cem, CemConfig, Critic, BLOCK_DIM};
pub use results::{Condition, EpisodeRecord, ResultsError, ResultsFile, Shard};
pub use targets::{GoalReset, TargetSpec};
