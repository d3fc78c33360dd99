//! The report room of plannable: summaries of results files with Wilson
//! intervals ([`summary`]), paired comparisons ([`compare`]), tables
//! ([`table`]), figures ([`chart`], [`line_chart`]) and the result folder of
//! a plannable-range measurement ([`range`]), and one HTML page for a folder of
//! results ([`html`]).

pub mod chart;
pub mod compare;
pub mod html;
pub mod identify;
pub mod line_chart;
pub mod probe;
pub mod range;
pub mod result_folder;
pub mod summary;
pub mod table;
