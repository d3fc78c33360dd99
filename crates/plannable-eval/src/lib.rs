//! The evaluation room of plannable: the offline diagnostics of a world
//! model (PROTOCOL.md section 4: [`range`], the plannable range, with the
//! checkpoints and expert episodes it reads in [`world_model`]) and the
//! statistics a paper needs ([`stats`]: Wilson intervals for success rates,
//! the exact McNemar test on paired episodes, the exact sign test over
//! matched conditions, and the task bootstrap of a success-rate difference,
//! PROTOCOL.md section 8).

#![warn(missing_docs)]

pub mod identify;
pub mod probe;
pub mod range;
pub mod rollouts;
pub mod world_model;
