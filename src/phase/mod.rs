//! Continuous gait-phase estimation: where in its cycle the pilot is, tick by tick, instead of
//! only at heel strikes.
//!
//! By default (`phase: "heel-strike"`) each primitive's clock is the time since the last heel
//! strike and its period τ is the last cycle's: a change of speed is seen one cycle late.
//! With `phase: "oscillator"` an [`AdaptiveOscillator`] follows the leg's hip angle (the knee
//! platform has no hip: its knee angle) and sets the rate at which the primitive's clock runs
//! ([`PhaseClock`]); heel strikes still end the cycle (refit, restart), which is how they
//! correct the estimate.
//!
//! Why an adaptive oscillator and not a phase portrait (Quintero, Villarreal & Gregg 2018):
//! the portrait's phase atan2(−θ̇, θ − θ̄) needs a clean velocity and a portrait that circles
//! its centre, and it gives no frequency; the oscillator (Ronsse et al. 2011) gives phase and
//! frequency from the angle alone, filters the inclinometer's noise through its loop, learns
//! the signal's shape as a Fourier series (so a non-sinusoidal hip curve is no bias), and its
//! step is a fixed handful of multiply–adds.

pub mod oscillator;

pub use oscillator::{AdaptiveOscillator, OscillatorParams, PhaseClock, HARMONICS};

/// Where the primitives' phase and period come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PhaseSource {
    /// The time since the last heel strike, τ the last cycle's period (the paper's).
    #[default]
    HeelStrike,
    /// An adaptive oscillator on the hip angle sets the primitive's clock rate.
    Oscillator,
}

impl PhaseSource {
    /// Every source.
    pub const ALL: &'static [Self] = &[PhaseSource::HeelStrike, PhaseSource::Oscillator];

    /// The source's name in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            PhaseSource::HeelStrike => "heel-strike",
            PhaseSource::Oscillator => "oscillator",
        }
    }

    /// The source called `s`.
    pub fn parse(s: &str) -> Result<Self, crate::invalid::InvalidValue> {
        Self::ALL
            .iter()
            .copied()
            .find(|p| p.name() == s)
            .ok_or_else(|| crate::invalid::InvalidValue::UnknownName {
                what: "phase source",
                value: s.to_string(),
                expected: "heel-strike or oscillator",
            })
    }
}
