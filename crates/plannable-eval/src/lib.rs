//! The evaluation room of plannable: the statistics a paper needs
//! ([`stats`]: Wilson intervals for success rates, the exact McNemar test on
//! paired episodes, the exact sign test over matched conditions, and the task
//! bootstrap of a success-rate difference), as specified in PROTOCOL.md
//! section 8.

#![warn(missing_docs)]

pub mod stats;
