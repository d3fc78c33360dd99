//! Statistics of PROTOCOL.md section 8.
//!
//! - Success rates with Wilson 95% intervals over episodes ([`wilson`]).
//! - Paired comparisons (same task, same episode seed): exact two-sided McNemar
//!   test on discordant pairs, reporting gains, losses and p ([`mcnemar`]).
//! - Sign test over matched conditions: exact, two-sided, ties excluded
//!   ([`sign`]).
//! - Task bootstrap: resample whole tasks with replacement keeping each task's
//!   episode pairs, 10,000 resamples, seed 0, percentile 95% interval of the
//!   mean difference in success rate ([`bootstrap`]).
//!
//! The exact tests share one exact two-sided binomial test ([`binomial`]).
//!
//! **Direction convention, used everywhere in this module:** a paired outcome
//! is `(baseline, treatment)`, and every difference is *treatment minus
//! baseline*. A *gain* is an episode the baseline failed and the treatment
//! solved; a *loss* is the reverse. A positive difference means the treatment
//! did better.

pub mod binomial;
pub mod bootstrap;
pub mod mcnemar;
pub mod sign;
pub mod wilson;

pub use binomial::binomial_two_sided_p;
pub use bootstrap::{
    quantile_linear, task_bootstrap, BootstrapInterval, TaskPairs, BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED, LEVEL,
};
pub use mcnemar::{mcnemar_exact, McNemar};
pub use sign::{sign_test, SignTest};
pub use wilson::{wilson_interval, wilson_interval_95, SuccessRate, Z_95};

/// A bad input to one of the statistics of this module.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    /// A count of successes exceeded the number of trials.
    #[error("the success count {successes} exceeds the number of trials {n}")]
    SuccessesExceedTrials {
        /// The count of successes given.
        successes: u64,
        /// The number of trials given.
        n: u64,
    },
    /// A success rate was asked for over zero episodes.
    #[error("a success rate needs at least one episode, but none were given")]
    NoEpisodes,
    /// A probability argument was outside [0, 1] or not a number.
    #[error("the success probability must lie in [0, 1], but {0} was given")]
    ProbabilityOutOfRange(f64),
    /// A paired test was asked for over an empty list of pairs.
    #[error("the paired test needs at least one (baseline, treatment) episode pair, but none were given")]
    NoPairs,
    /// The sign test was asked for over an empty list of differences.
    #[error("the sign test needs at least one matched-condition difference, but none were given")]
    NoDifferences,
    /// A difference given to the sign test was NaN.
    #[error(
        "the sign test got a NaN difference at position {index}; every difference must be a number"
    )]
    NanDifference {
        /// Position of the first NaN in the input.
        index: usize,
    },
    /// The bootstrap was asked for over an empty list of tasks.
    #[error("the task bootstrap needs at least one task, but none were given")]
    NoTasks,
    /// A task given to the bootstrap had no episode pairs.
    #[error("task {task:?} has no (baseline, treatment) episode pairs; every task in the bootstrap needs at least one")]
    EmptyTask {
        /// The task's name.
        task: String,
    },
    /// The bootstrap was asked for zero resamples.
    #[error("the task bootstrap needs at least one resample, but 0 were asked for")]
    NoResamples,
    /// A confidence level outside the open interval (0, 1).
    #[error("the confidence level must lie strictly between 0 and 1, but {0} was given")]
    LevelOutOfRange(f64),
    /// A quantile was asked of an empty sample.
    #[error("a quantile needs at least one value, but the sample is empty")]
    EmptySample,
    /// A sample given for a quantile contained a NaN.
    #[error("the sample has a NaN at position {index}; a quantile needs numbers")]
    NanInSample {
        /// Position of the first NaN in the sample.
        index: usize,
    },
    /// A quantile probability outside [0, 1].
    #[error("the quantile probability must lie in [0, 1], but {0} was given")]
    QuantileOutOfRange(f64),
}
