//! Walking-speed groups of Schwartz et al. (2008) and the stride period they imply.
//!
//! The study reports cadence made dimensionless with leg length L: ĉ = (steps/s)·sqrt(L/g).
//! A stride (one gait cycle) is two steps, so its period is T = 2 / (ĉ · sqrt(g/L)).
//! The table is `data/gait/schwartz2008_conditions.csv`, compiled into the binary so that a
//! period can be computed wherever `ccp` runs.

use std::fmt;

/// Standard gravity, m/s².
pub const G: f64 = 9.80665;

/// The conditions table as shipped in `data/gait/`.
pub const CONDITIONS_CSV: &str = include_str!("../../data/gait/schwartz2008_conditions.csv");

/// One of the five walking-speed groups.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Speed {
    /// `very_slow`
    VerySlow,
    /// `slow`
    Slow,
    /// `free` (self-selected)
    Free,
    /// `fast`
    Fast,
    /// `very_fast`
    VeryFast,
}

impl Speed {
    /// Every group, slowest first.
    pub const ALL: [Speed; 5] = [
        Speed::VerySlow,
        Speed::Slow,
        Speed::Free,
        Speed::Fast,
        Speed::VeryFast,
    ];

    /// The name used in file names and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Speed::VerySlow => "very_slow",
            Speed::Slow => "slow",
            Speed::Free => "free",
            Speed::Fast => "fast",
            Speed::VeryFast => "very_fast",
        }
    }

    /// Looks a group up by name; the error lists the valid names.
    pub fn parse(name: &str) -> Result<Self, crate::invalid::InvalidValue> {
        Self::ALL
            .into_iter()
            .find(|s| s.name() == name)
            .ok_or_else(|| crate::invalid::InvalidValue::UnknownName {
                what: "walking speed",
                value: name.to_string(),
                expected: Self::NAMES,
            })
    }

    /// Every group's name, as an error lists them.
    pub const NAMES: &'static str = "one of: very_slow, slow, free, fast, very_fast";

    /// The group's mean dimensionless cadence ĉ from the shipped table.
    pub fn dimensionless_cadence(self) -> f64 {
        let mut rdr = csv::Reader::from_reader(CONDITIONS_CSV.as_bytes());
        let headers = rdr
            .headers()
            .expect("the shipped conditions table has a header")
            .clone();
        let col = headers
            .iter()
            .position(|h| h == "dimensionless_cadence_mean")
            .expect("the shipped conditions table has dimensionless_cadence_mean");
        rdr.records()
            .map(|r| r.expect("the shipped conditions table is valid CSV"))
            .find(|r| r.get(0) == Some(self.name()))
            .and_then(|r| r.get(col)?.parse().ok())
            .expect("the shipped conditions table has every speed group")
    }

    /// The stride period T = 2 / (ĉ · sqrt(g/L)) for leg length `leg_length_m` (> 0).
    pub fn stride_period_s(self, leg_length_m: f64) -> f64 {
        2.0 / (self.dimensionless_cadence() * (G / leg_length_m).sqrt())
    }
}

impl fmt::Display for Speed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_group_has_a_cadence_and_faster_is_shorter() {
        let periods: Vec<f64> = Speed::ALL.iter().map(|s| s.stride_period_s(0.9)).collect();
        assert!(periods.windows(2).all(|w| w[0] > w[1]), "{periods:?}");
    }

    #[test]
    fn free_walking_period_by_hand() {
        // ĉ = 0.5648, L = 0.9 m: T = 2 / (0.5648 · sqrt(9.80665/0.9)) = 1.0727 s.
        assert!((Speed::Free.stride_period_s(0.9) - 1.0727).abs() < 1e-4);
    }

    #[test]
    fn unknown_speed_lists_the_valid_ones() {
        let e = Speed::parse("brisk").unwrap_err().to_string();
        assert!(e.contains("very_slow, slow, free, fast, very_fast"), "{e}");
    }

    #[test]
    fn the_names_in_the_message_are_the_groups() {
        let names: Vec<_> = Speed::ALL.iter().map(|s| s.name()).collect();
        assert_eq!(Speed::NAMES, format!("one of: {}", names.join(", ")));
        assert!(matches!(
            Speed::parse("brisk"),
            Err(crate::invalid::InvalidValue::UnknownName {
                what: "walking speed",
                ..
            })
        ));
    }
}
