//! The paper's experiments (Sec. III, Tables II–V, Figs 3–9) as a report: which sessions make
//! them ([`plan`]), what of each session is kept ([`digest`]), the numbers beside the paper's
//! ([`results`], [`paper`], [`table2`], [`claims`]), and their presentation ([`render`],
//! [`figures`]). No file or terminal I/O: `ccp report` (`cmd::report`) reads and writes.
//!
//! | module | what |
//! |---|---|
//! | [`plan`] | the experiment catalogue: file names and the `ccp` command of each |
//! | [`digest`] | one pass over a session: torque per cycle (physical and eq 6), nMSE, learning records, safe state, decimated series |
//! | [`paper`] | the paper's numbers, typed in with their table or figure |
//! | [`results`] | the tables and figure data; `results.json` (`schemas/report.json`) |
//! | [`table2`] | Table II from the sessions' model and configuration |
//! | [`claims`] | the report's qualitative claims, each checked |
//! | [`render`] | `report.md` and the CSV files |
//! | [`figures`] | the SVG figures (plotters) |
//! | [`error`] | [`ReportError`], what the report could not do |

pub mod claims;
pub mod digest;
pub mod error;
pub mod figures;
pub mod paper;
pub mod plan;
pub mod render;
pub mod results;
pub mod table2;

pub use error::{MetadataMismatch, ReportError};
