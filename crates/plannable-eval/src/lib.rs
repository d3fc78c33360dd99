//! The offline diagnostics of a world model (PROTOCOL.md section 4), run on
//! a latent cache: the plannable range ([`range`]: the expert's percentile
//! among random candidates by target lookahead, `P*`, dispersion, the K
//! sweep and harder alternatives), action identification ([`identify`]) and
//! the prediction-error probe ([`probe`]: a ridge decoder to object
//! position, in mm, against baselines).
//!
//! Each diagnostic measures [`measured::DiagnosticModel`]s (checkpoints
//! opened through `plannable_model::TrainedModel`, the untrained control, or
//! the released V-JEPA 2-AC of [`released`]) at the demonstrations of the
//! cache ([`episodes`]: its successful expert episodes, or every episode of
//! a dataset without success labels) through the
//! [`imagine::Imaginer`] trait, so an oracle can stand in for a model in
//! tests. The settings and results are the torch-free types of
//! `plannable_results::diagnostics`, which this crate fills and
//! `plannable-report` draws. Errors are [`error::DiagError`].

#![warn(missing_docs)]

pub mod episodes;
pub mod error;
pub mod identify;
pub mod imagine;
pub mod measured;
pub mod probe;
pub mod range;
pub mod released;
pub mod rollouts;
