//! The report room of plannable: summaries of results files with Wilson
//! intervals ([`summary`]), paired comparisons ([`compare`]), tables
//! ([`table`]), figures ([`chart`], [`line_chart`]) and the result folder of
//! a plannable-range measurement ([`range`]).

pub mod chart;
pub mod compare;
pub mod line_chart;
pub mod range;
pub mod summary;
pub mod table;
