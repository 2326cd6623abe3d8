//! What the report could not do, typed: the command (`cmd::report`) adds the file and, for a
//! truncated or mismatched session, the command that mends or remakes it.

use crate::session::ReadError;
use std::fmt;

/// An error of [`digest`](super::digest), [`results`](super::results),
/// [`table2`](super::table2), [`render`](super::render) or [`figures`](super::figures).
#[derive(Debug)]
pub enum ReportError {
    /// The session reader refused the file (not MCAP, truncated, another format version, …).
    Read(ReadError),
    /// The caller's check refused the session's metadata (another seed, pilot, protocol).
    Refused(MetadataMismatch),
    /// The session's content is not what its format promises: its configuration or model
    /// does not parse, a record lacks a field.
    Invalid(String),
    /// An experiment's session or Θ file is not among the inputs.
    NotRead {
        /// Its file name.
        name: String,
    },
    /// An experiment's session or Θ file lacks what a table or figure needs (a joint, a gait
    /// cycle, the pilot truth, the learning records).
    Incomplete {
        /// Its file name.
        name: String,
        /// What it lacks.
        what: String,
    },
    /// Writing a CSV table failed.
    Csv(String),
    /// Drawing a figure failed.
    Figure(String),
}

/// A session made with another value of a metadata key than the report's experiment.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("made with {key} {found}, but the report's experiment has {key} {expected}; remake it with\n  {command}")]
pub struct MetadataMismatch {
    /// The key (`seed`, `pilot`, `protocol`).
    pub key: String,
    /// The session's value (`(none)` when it has none).
    pub found: String,
    /// The experiment's value.
    pub expected: String,
    /// The command that makes the experiment's session.
    pub command: String,
}

impl ReportError {
    pub(crate) fn incomplete(name: &str, what: impl Into<String>) -> Self {
        ReportError::Incomplete {
            name: name.into(),
            what: what.into(),
        }
    }

    pub(crate) fn not_read(name: &str) -> Self {
        ReportError::NotRead { name: name.into() }
    }

    /// Whether the session was cut short (a killed run's `.partial` file): `ccp recover`
    /// mends it.
    pub fn is_truncated(&self) -> bool {
        matches!(self, ReportError::Read(ReadError::Truncated { .. }))
    }
}

impl fmt::Display for ReportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReportError::Read(e) => write!(f, "{e}"),
            ReportError::Refused(m) => write!(f, "{m}"),
            ReportError::Invalid(m) => f.write_str(m),
            ReportError::NotRead { name } => write!(f, "{name}: not read"),
            ReportError::Incomplete { name, what } => write!(f, "{name}: {what}"),
            ReportError::Csv(m) => write!(f, "writing a CSV table: {m}"),
            ReportError::Figure(m) => write!(f, "drawing a figure: {m}"),
        }
    }
}

impl std::error::Error for ReportError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            // Transparent: the message is the reader's, so its cause is the reader's cause.
            ReportError::Read(e) => std::error::Error::source(e),
            _ => None,
        }
    }
}

impl From<ReadError> for ReportError {
    fn from(e: ReadError) -> Self {
        ReportError::Read(e)
    }
}
