//! What plannable's experiments produce, and the statistics over it, with no
//! tensors and no simulator, so that reports and analyses link neither
//! libtorch nor the Meta-World client.
//!
//! - [`episodes`]: the append-only JSONL results of closed-loop runs, one
//!   [`EpisodeRecord`] (an [`EpisodeOutcome`] under its [`Condition`]) per
//!   line, keyed by (condition, task, episode), with resume ([`ResultsFile`]),
//!   shards ([`Shard`]) and [`merge`];
//! - [`diagnostics`]: the settings, records and curves of the offline
//!   diagnostics (the plannable range, action identification, the
//!   prediction-error probe), one generic [`diagnostics::curve::Curve`] for
//!   all three;
//! - [`stats`]: Wilson intervals, the exact McNemar and sign tests and the
//!   task bootstrap of PROTOCOL.md section 8.
//!
//! ```
//! use plannable_results::stats::wilson_interval_95;
//! let (low, high) = wilson_interval_95(7, 10);
//! assert!(low < 0.7 && 0.7 < high);
//! ```

#![deny(missing_docs)]

pub mod diagnostics;
pub mod episodes;
pub mod stats;

pub use episodes::{
    merge, read_records, Condition, EpisodeOutcome, EpisodeRecord, ResultsError, ResultsFile,
    Shard, StepTrace,
};
