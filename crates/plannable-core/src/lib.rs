//! The vocabulary every plannable crate shares, with no heavy dependency:
//! what the CPU offers for bf16/fp32 arithmetic ([`cpu`]),
//! the protocol's fixed sizes ([`protocol`]), the distance inside the score
//! ([`distance::Distance`]), the arithmetic of inference
//! ([`precision::Precision`]), how an error is classified for
//! the exit status ([`Classify`]), durable file writes ([`fsutil`]), one
//! writer per output ([`lock::OutputLock`]), the
//! seeded random streams every draw comes from ([`seeding`]) and how the
//! project's Python modules are started ([`python`]).
//!
//! ```
//! use plannable_core::protocol::{BLOCK_DIM, ACTION_DIM, ENV_STEPS_PER_BLOCK};
//! assert_eq!(BLOCK_DIM, ACTION_DIM * ENV_STEPS_PER_BLOCK);
//! ```

#![deny(missing_docs)]

pub mod cpu;
pub mod distance;
pub mod fsutil;
pub mod lock;
pub mod precision;
pub mod protocol;
pub mod python;
pub mod seeding;

/// Whether an error is the user's to fix (a bad flag, an unknown task, a
/// missing or mismatched file: exit status 2) or a runtime failure (exit
/// status 1). Every library error type implements it; an error that wraps
/// another delegates to it, so the answer follows the cause.
pub trait Classify {
    /// `true` when the user can fix this by changing what they asked for.
    fn is_input_error(&self) -> bool;
}

/// A setting whose value cannot be used, named by its key in the library's
/// configuration (`elites`, `observe_every`); the CLI turns the key into its
/// flag (`--elites`), so library messages never name flags.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InvalidSetting {
    /// The configuration key.
    pub setting: &'static str,
    /// What is wrong with its value, as a sentence fragment (`must be at least 1`).
    pub reason: String,
}

impl InvalidSetting {
    /// The setting `setting` is wrong for `reason`.
    pub fn new(setting: &'static str, reason: impl Into<String>) -> InvalidSetting {
        InvalidSetting {
            setting,
            reason: reason.into(),
        }
    }
}

impl std::fmt::Display for InvalidSetting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "`{}` {}", self.setting, self.reason)
    }
}

impl std::error::Error for InvalidSetting {}

impl Classify for InvalidSetting {
    fn is_input_error(&self) -> bool {
        true
    }
}

impl Classify for std::io::Error {
    /// An I/O failure is the machine's, not the user's.
    fn is_input_error(&self) -> bool {
        false
    }
}
