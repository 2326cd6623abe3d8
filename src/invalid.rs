//! Errors several modules share: a number outside its range, a name outside a closed set, an
//! artifact of another kind or format version. Each carries the field, the value and what was
//! expected; the modules' own error enums wrap them (`#[error(transparent)]`), so the message
//! is the same wherever the check runs.

use std::fmt;

/// A configured value that is not what its field accepts.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidValue {
    /// A number outside its range (or not finite): `{field} must be {expected}, got {value}`.
    #[error("{field} must be {expected}, got {value}")]
    OutOfRange {
        /// The field's path, as the file spells it (`low_level.knee.kp_nm_per_rad`).
        field: String,
        /// The value given.
        value: f64,
        /// What the field accepts (`a finite number ≥ 0`).
        expected: &'static str,
    },
    /// A count outside its range: `{field} must be {expected}, got {value}`.
    #[error("{field} must be {expected}, got {value}")]
    CountOutOfRange {
        /// The field's path.
        field: String,
        /// The value given.
        value: u64,
        /// What the field accepts (`2 to 10000`).
        expected: &'static str,
    },
    /// A count of zero where at least one is needed: `{field} must be at least 1`.
    #[error("{field} must be at least 1")]
    AtLeastOne {
        /// The field's path.
        field: String,
    },
    /// A name outside a closed set: ``unknown {what} `{value}` (expected {expected})``.
    #[error("unknown {what} `{value}` (expected {expected})")]
    UnknownName {
        /// What the name names (`clock`, `controller`).
        what: &'static str,
        /// The name given.
        value: String,
        /// The names accepted, as the message lists them.
        expected: &'static str,
    },
}

/// What a range check accepts, worded as the messages word it.
pub mod expect {
    /// `v > 0`, finite.
    pub const POSITIVE: &str = "a finite number > 0";
    /// `v ≥ 0`, finite.
    pub const NON_NEGATIVE: &str = "a finite number ≥ 0";
    /// `0 < v ≤ 1`.
    pub const UNIT: &str = "in (0, 1]";
}

impl InvalidValue {
    /// `field` must be `expected`, got `value`.
    pub fn out_of_range(field: impl Into<String>, value: f64, expected: &'static str) -> Self {
        InvalidValue::OutOfRange {
            field: field.into(),
            value,
            expected,
        }
    }

    /// Unless `v` is finite and > 0: `field` must be a finite number > 0.
    pub fn positive(field: impl fmt::Display, v: f64) -> Result<(), Self> {
        match v > 0.0 && v.is_finite() {
            true => Ok(()),
            false => Err(Self::out_of_range(field.to_string(), v, expect::POSITIVE)),
        }
    }

    /// Unless `v` is finite and ≥ 0: `field` must be a finite number ≥ 0.
    pub fn non_negative(field: impl fmt::Display, v: f64) -> Result<(), Self> {
        match v >= 0.0 && v.is_finite() {
            true => Ok(()),
            false => Err(Self::out_of_range(
                field.to_string(),
                v,
                expect::NON_NEGATIVE,
            )),
        }
    }

    /// Unless `0 < v ≤ 1`: `field` must be in (0, 1].
    pub fn unit(field: impl fmt::Display, v: f64) -> Result<(), Self> {
        match v > 0.0 && v <= 1.0 {
            true => Ok(()),
            false => Err(Self::out_of_range(field.to_string(), v, expect::UNIT)),
        }
    }

    /// The field the value belongs to (`None` for a name outside a set).
    pub fn field(&self) -> Option<&str> {
        match self {
            InvalidValue::OutOfRange { field, .. }
            | InvalidValue::CountOutOfRange { field, .. }
            | InvalidValue::AtLeastOne { field } => Some(field),
            InvalidValue::UnknownName { .. } => None,
        }
    }
}

/// A versioned artifact that is another kind, or a format version this build does not read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ArtifactError {
    /// Its `kind` names another artifact.
    #[error("this is a `{found}` artifact, not a `{expected}`{note}")]
    WrongKind {
        /// The file's `kind`.
        found: String,
        /// The kind the reader reads.
        expected: &'static str,
        /// What the expected kind is, for the message (` (a Θ file)`), or empty.
        note: &'static str,
    },
    /// Its `format_version` is not the one this build reads.
    #[error("format_version {found} is not supported (this ccp {}reads format_version {supported})", ccp.map(|v| format!("{v} ")).unwrap_or_default())]
    Version {
        /// The file's `format_version`.
        found: u32,
        /// The version this build reads.
        supported: u32,
        /// This build's version, where the message names it.
        ccp: Option<&'static str>,
    },
}

impl ArtifactError {
    /// A `found` artifact where an `expected` one was read.
    pub fn wrong_kind(found: impl Into<String>, expected: &'static str) -> Self {
        ArtifactError::WrongKind {
            found: found.into(),
            expected,
            note: "",
        }
    }

    /// Format version `found` where this build (version `ccp::VERSION`) reads `supported`.
    pub fn version(found: u32, supported: u32) -> Self {
        ArtifactError::Version {
            found,
            supported,
            ccp: Some(crate::VERSION),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_checks_name_the_field_and_refuse_nan() {
        assert_eq!(InvalidValue::positive("plant.mass_kg", 1.0), Ok(()));
        let e = InvalidValue::positive("plant.mass_kg", f64::NAN).unwrap_err();
        assert!(
            matches!(&e, InvalidValue::OutOfRange { field, expected: expect::POSITIVE, .. } if field == "plant.mass_kg")
        );
        assert_eq!(
            e.to_string(),
            "plant.mass_kg must be a finite number > 0, got NaN"
        );
        assert!(InvalidValue::non_negative("x", -0.5).is_err());
        assert!(InvalidValue::non_negative("x", 0.0).is_ok());
        assert!(InvalidValue::unit("x", 0.0).is_err());
        assert!(InvalidValue::unit("x", 1.0).is_ok());
    }

    #[test]
    fn artifact_errors_word_kind_and_version() {
        assert_eq!(
            ArtifactError::wrong_kind("dmp_model", "run_config").to_string(),
            "this is a `dmp_model` artifact, not a `run_config`"
        );
        assert_eq!(
            ArtifactError::version(9, 1).to_string(),
            format!(
                "format_version 9 is not supported (this ccp {} reads format_version 1)",
                crate::VERSION
            )
        );
        let e = ArtifactError::Version {
            found: 2,
            supported: 1,
            ccp: None,
        };
        assert_eq!(
            e.to_string(),
            "format_version 2 is not supported (this ccp reads format_version 1)"
        );
    }
}
