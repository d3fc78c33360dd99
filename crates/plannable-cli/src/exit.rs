//! How a command's error reaches the user: one line `error: outer: cause:
//! innermost` (each cause printed once, as anyhow's `{:#}` writes the
//! chain), and the exit status: 2 for a usage or input error (a bad flag, an
//! unknown task, a missing or mismatched file), 1 for a runtime failure.
//! Library errors say which by [`Classify`]; the CLI's own refusals are
//! [`UsageError`]s.

use plannable_core::{Classify, InvalidSetting};
use std::process::ExitCode;

/// A mistake in what the user asked for, found by the CLI itself (a flag
/// combination, a value out of range); exits with status 2.
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

impl Classify for UsageError {
    fn is_input_error(&self) -> bool {
        true
    }
}

/// A failed command: its error chain and whether the user's input caused it.
#[derive(Debug)]
pub struct Failure {
    input: bool,
    error: anyhow::Error,
}

/// What every command returns.
pub type CliResult<T = ()> = Result<T, Failure>;

impl<E> From<E> for Failure
where
    E: Classify + std::error::Error + Send + Sync + 'static,
{
    fn from(e: E) -> Failure {
        Failure {
            input: e.is_input_error(),
            error: e.into(),
        }
    }
}

impl Failure {
    /// A runtime failure of a library that does not classify its errors
    /// (serialisation, libtorch).
    pub fn runtime(error: impl Into<anyhow::Error>) -> Failure {
        Failure {
            input: false,
            error: error.into(),
        }
    }

    /// The same failure with `context` (e.g. the flag it concerns) printed first.
    pub fn context(self, context: impl std::fmt::Display + Send + Sync + 'static) -> Failure {
        Failure {
            input: self.input,
            error: self.error.context(context),
        }
    }

    /// The same failure with `hint` (what to do, in flags) after the message.
    pub fn hint(self, hint: &str) -> Failure {
        Failure {
            input: self.input,
            error: anyhow::anyhow!("{:#}; {hint}", self.error),
        }
    }

    /// The exit status: 2 for the user's input, 1 for a runtime failure.
    pub fn exit_code(&self) -> ExitCode {
        ExitCode::from(if self.input { 2 } else { 1 })
    }

    /// The one line the user sees, after `error: `.
    pub fn message(&self) -> String {
        format!("{:#}", self.error)
    }
}

/// Writes `value` as pretty JSON to `path`, atomically (the file every
/// command's `--out FILE.json` gets).
pub fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> CliResult {
    let json = serde_json::to_vec_pretty(value).map_err(Failure::runtime)?;
    plannable_core::fsutil::write_atomic(path, &json)?;
    Ok(())
}

/// A library's invalid setting as the flag the user gave: `elites` becomes
/// `--elites`.
pub fn flag(e: InvalidSetting) -> UsageError {
    UsageError(format!("--{} {}", e.setting.replace('_', "-"), e.reason))
}

/// Adds the flag or file a library error concerns, as the CLI knows it.
pub trait WithContext<T> {
    /// On error, print `context` before the library's message.
    fn context(self, context: impl std::fmt::Display + Send + Sync + 'static) -> CliResult<T>;
}

impl<T, E: Into<Failure>> WithContext<T> for Result<T, E> {
    fn context(self, context: impl std::fmt::Display + Send + Sync + 'static) -> CliResult<T> {
        self.map_err(|e| e.into().context(context))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("outer")]
    struct Outer {
        #[source]
        inner: std::io::Error,
    }

    impl Classify for Outer {
        fn is_input_error(&self) -> bool {
            true
        }
    }

    #[test]
    fn each_cause_is_printed_once_and_the_class_decides_the_status() {
        let failure: Failure = Outer {
            inner: std::io::Error::other("inner"),
        }
        .into();
        assert_eq!(failure.message(), "outer: inner");
        assert_eq!(failure.exit_code(), ExitCode::from(2));
        let failure = Failure::from(std::io::Error::other("disk")).context("--out x");
        assert_eq!(failure.message(), "--out x: disk");
        assert_eq!(failure.exit_code(), ExitCode::from(1));
    }
}
