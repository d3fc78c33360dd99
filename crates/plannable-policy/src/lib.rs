//! Proposal policies for selection (PROTOCOL.md section 6): a policy
//! proposes action chunks, the world model chooses among them.
//!
//! - [`chunk_policy::ChunkPolicy`]: the built-in stochastic action-chunk
//!   policy with a flow-matching head (pi0's action-expert objective), small
//!   enough to train and run on a CPU. It is **not a VLA**: it sees the 7-d
//!   state and the task, no image and no language model;
//! - [`train`]: `plannable train-policy`, behaviour cloning on a collected
//!   dataset's expert episodes; [`checkpoint`]: its folder;
//! - [`proposals::ProposalSource`]: what the planner asks for `N` chunks,
//!   answered by the built-in policy in-process ([`proposals::LocalPolicy`]);
//!   or by a policy server over openpi's protocol ([`remote::RemotePolicy`]:
//!   a real pi0 server, or the built-in one behind [`serve::ServedPolicy`]);
//!   [`wire`]: the request and reply of one proposal;
//! - [`instructions`]: the per-task instruction a policy is prompted with.

#![deny(missing_docs)]

pub mod checkpoint;
pub mod chunk_policy;
pub mod error;
pub mod instructions;
pub mod proposals;
pub mod remote;
pub mod serve;
pub mod source;
pub mod train;
pub mod wire;

pub use error::PolicyError;
pub use proposals::{
    Chunk, Image, LocalPolicy, NoiseOrigin, PolicyIdentity, PolicyObservation, ProposalSource,
};
pub use source::{PolicySpec, ProposalError};
pub use train::{train_policy, PolicyTrainConfig};
