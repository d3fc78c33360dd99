//! The report room of plannable: summaries of results files with Wilson
//! intervals ([`summary`]), paired comparisons ([`compare`]), tables
//! ([`table`]) and figures ([`chart`], [`line_chart`]).

pub mod chart;
pub mod compare;
pub mod line_chart;
pub mod summary;
pub mod table;
