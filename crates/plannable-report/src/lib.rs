//! The report room of plannable: summaries of results files with Wilson
//! intervals ([`summary`]), paired comparisons ([`compare`]), tables
//! ([`table`]), figures ([`chart`], [`line_chart`]), the result folders of
//! the offline diagnostics ([`range`], [`identify`], [`probe`], sharing
//! [`diagnostic`]) written like every result ([`result_folder`]), and one
//! HTML page for a folder of results ([`html`], its tables through
//! [`markdown`]).
//!
//! It draws the torch-free results of `plannable_results` (the diagnostics'
//! curves included) and does not link libtorch.

pub mod chart;
pub mod compare;
pub mod diagnostic;
pub mod html;
pub mod identify;
pub mod line_chart;
pub mod markdown;
pub mod probe;
pub mod range;
pub mod range_vs_success;
pub mod result_folder;
pub mod success_by_lookahead;
pub mod summary;
pub mod table;

/// A results file for the cross-experiment figures' tests.
#[cfg(test)]
pub(crate) fn write_test_results(
    path: &std::path::Path,
    settings: &serde_json::Value,
    episodes: &[(&str, u64, bool)],
) {
    use plannable_results::{Condition, EpisodeOutcome, ResultsFile};
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let mut file = ResultsFile::open(path, Condition::of(settings)).unwrap();
    for &(task, episode, success) in episodes {
        let mut outcome = EpisodeOutcome::not_started(10);
        outcome.success = success;
        file.append(task, episode, 100 + episode, outcome).unwrap();
    }
}
