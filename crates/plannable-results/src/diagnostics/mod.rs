//! What the offline diagnostics of PROTOCOL.md section 4 produce, without
//! tensors: their settings, their per-window or per-transition records and
//! their curves, filled by `plannable-eval` and drawn by `plannable-report`.
//!
//! The three diagnostics share one shape ([`curve`]): a value by target
//! lookahead, averaged within each task and then over tasks with equal
//! weight, one [`curve::Curve`] per model (and horizon, protocol or
//! estimate), each with its task curves. They differ in their points and
//! records:
//!
//! - [`range`]: the plannable range, the expert percentile among
//!   alternatives and `P*` at each threshold;
//! - [`identify`]: action identification, the rate at which the recorded
//!   action sequence is imagined closest to the real future;
//! - [`probe`]: the prediction-error probe, the object-position error in mm
//!   of decoded imagined states against references.
//!
//! Every result is a [`DiagnosticResult`]: the settings, what was measured
//! and how long it took around the diagnostic's own findings.

pub mod curve;
pub mod identify;
pub mod probe;
pub mod range;

use plannable_core::InvalidSetting;
use serde::Serialize;

/// Everything a diagnostic produced: its settings `C`, the models measured
/// (`M`, what the measuring crate records about each), the evaluated cache's
/// encoder, the diagnostic's findings `F` (its curves and records) and the
/// wall time. Serialised flat, in that order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DiagnosticResult<C, F, M> {
    /// The settings.
    pub config: C,
    /// The models measured.
    pub models: Vec<M>,
    /// The encoder of the evaluated cache.
    pub encoder: String,
    /// Whether that encoder is pretrained.
    pub pretrained: bool,
    /// The cache's token reduction.
    pub tokens: String,
    /// The curves and records.
    #[serde(flatten)]
    pub findings: F,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Refuses an empty list of lookaheads or a lookahead of 0 (`example`: the
/// protocol's list, for the message).
pub fn check_lookaheads(lookaheads: &[usize], example: &str) -> Result<(), InvalidSetting> {
    if lookaheads.is_empty() || lookaheads.contains(&0) {
        return Err(InvalidSetting::new(
            "lookaheads",
            format!("must list positive lookaheads, e.g. {example}"),
        ));
    }
    Ok(())
}

/// `values` in increasing order, each once (the lookaheads a curve has points at).
pub fn increasing(values: &[usize]) -> Vec<usize> {
    let mut sorted = values.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    sorted
}

/// `values` as the command line lists them: `1,2,3`.
pub fn list(values: &[usize]) -> String {
    values
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

/// The setting `validate` names when `change` is made to the protocol's
/// settings (`C::default()`); `Ok` if it accepts them. The settings' tests
/// ask this of each diagnostic's configuration.
#[cfg(test)]
pub(crate) fn refused_setting<C: Default>(
    validate: fn(&C) -> Result<(), InvalidSetting>,
    change: impl FnOnce(&mut C),
) -> Result<(), &'static str> {
    let mut cfg = C::default();
    change(&mut cfg);
    validate(&cfg).map_err(|e| e.setting)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookaheads_are_positive_and_listed_as_given() {
        assert_eq!(check_lookaheads(&[1, 5], "1,5"), Ok(()));
        for bad in [&[][..], &[0], &[3, 0]] {
            let e = check_lookaheads(bad, "1,5").unwrap_err();
            assert_eq!(e.setting, "lookaheads");
            assert!(e.reason.ends_with("e.g. 1,5"), "{e}");
        }
        assert_eq!(list(&[10, 1, 5]), "10,1,5");
        assert_eq!(increasing(&[10, 1, 5, 1]), vec![1, 5, 10]);
    }
}
