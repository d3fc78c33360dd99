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
