//! The offline diagnostics of a world model (PROTOCOL.md section 4), run on
//! a latent cache: the plannable range ([`range`]: the expert's percentile
//! among random candidates by target lookahead, `P*`, dispersion, the K
//! sweep and harder alternatives), action identification ([`identify`]) and
//! the prediction-error probe ([`probe`]: a ridge decoder to object
//! position, in mm, against baselines).
//!
//! Each diagnostic measures [`measured::MeasuredModel`]s (checkpoints opened
//! through `plannable_model::TrainedModel`, or the untrained control) at the
//! successful expert episodes of the cache ([`episodes`]) through the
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
pub mod rollouts;
