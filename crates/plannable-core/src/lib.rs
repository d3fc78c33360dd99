//! The vocabulary every plannable crate shares, with no heavy dependency:
//! the protocol's fixed sizes ([`protocol`]), how an error is classified for
//! the exit status ([`Classify`]), durable file writes ([`fsutil`]), the
//! seeded random streams every draw comes from ([`seeding`]) and how the
//! project's Python modules are started ([`python`]).
//!
//! ```
//! use plannable_core::protocol::{BLOCK_DIM, ACTION_DIM, ENV_STEPS_PER_BLOCK};
//! assert_eq!(BLOCK_DIM, ACTION_DIM * ENV_STEPS_PER_BLOCK);
//! ```

#![deny(missing_docs)]

pub mod fsutil;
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

impl Classify for std::io::Error {
    /// An I/O failure is the machine's, not the user's.
    fn is_input_error(&self) -> bool {
        false
    }
}
