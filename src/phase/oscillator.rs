//! An adaptive-frequency oscillator with a learned Fourier series of its input (Ronsse et al.
//! 2011; Righetti, Buchli & Ijspeert 2006), and the clock it gives a primitive.
//!
//! The input θ(t) is modelled as θ̂(φ) = a₀ + Σᵢ (aᵢ cos iφ + bᵢ sin iφ), i = 1…[`HARMONICS`].
//! Each step, with e = θ − θ̂(φ) and θ̂' = dθ̂/dφ:
//!
//! ```text
//! δ  = q clamp(e θ̂₁' / (½ (a₁² + b₁²) + ε), ±π/2)     the phase error (rad), averaged over a cycle
//! ω ← ω + K_ω δ Δt                                     frequency, clamped to the period range
//! φ ← φ + (ω + K_φ δ) Δt                               phase (unwrapped)
//! a₀ ← a₀ + η e Δt,  aᵢ ← aᵢ + 2η e cos iφ Δt,  bᵢ ← bᵢ + 2η e sin iφ Δt
//! ```
//!
//! where θ̂₁' = b₁ cos φ − a₁ sin φ is the slope of the fundamental alone and q the fit quality
//! (below). Linearised (θ = θ̂(φ + δ) ≈ θ̂ + θ̂' δ), δ is the phase error averaged over the
//! cycle (the fundamental's slope is orthogonal to the higher harmonics' over a cycle), so
//! phase and frequency form a second-order phase-locked loop, δ̈ + K_φ δ̇ + K_ω δ = 0:
//! K_ω = ω_n², K_φ = 2ζω_n. The normalisation by the fundamental's mean squared slope
//! (Ronsse's division by the amplitude) makes the loop's gains independent of the signal's
//! amplitude. Only the fundamental steers the phase, as in Ronsse et al.: with every harmonic's
//! slope in δ the loop, while still unlocked, followed the misfit of the fast harmonics and
//! locked onto the input as a higher harmonic (measured: a 1 s input, the period at its 4 s
//! limit). The higher harmonics only make the model, and so e, exact for a non-sinusoidal
//! hip curve.
//! The Fourier coefficients start at zero and are learned; the phase of the learned series is
//! defined up to an offset, which the primitive never sees: it uses only the phase *advanced*
//! since the last heel strike ([`PhaseClock`]). The learning rate η is kept below the loop's
//! bandwidth so that a frequency error turns into a phase error the loop corrects, not into
//! rotating coefficients.
//!
//! One step is one `sin_cos`, the harmonics by the angle-addition recurrence, and a fixed
//! number of multiply–adds: no allocation, no data-sized work, deterministic.
//!
//! # References
//! - R. Ronsse, N. Vitiello, T. Lenzi, J. van den Kieboom, M. C. Carrozza, A. J. Ijspeert,
//!   "Human–robot synchrony: flexible assistance using adaptive oscillators", IEEE Trans.
//!   Biomed. Eng. 58(4), 2011.
//! - L. Righetti, J. Buchli, A. J. Ijspeert, "Dynamic Hebbian learning in adaptive frequency
//!   oscillators", Physica D 216, 2006.

use std::f64::consts::TAU;

/// Harmonics of the learned Fourier series.
pub const HARMONICS: usize = 4;

/// The first this many initial periods learn the shape at the initial frequency (no phase or
/// frequency adaptation): a loop that adapts before there is a model to compare with chases the
/// misfit (measured: the period ran to its 4 s limit within two cycles, the series learning the
/// 1 s input as its fourth harmonic).
pub const WARMUP_PERIODS: f64 = 1.5;

/// The oscillator's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OscillatorParams {
    /// Period the oscillator starts from, s (the primitive's).
    pub initial_period_s: f64,
    /// Shortest period it may settle at, s.
    pub min_period_s: f64,
    /// Longest period it may settle at, s.
    pub max_period_s: f64,
    /// Natural frequency ω_n of the phase loop, rad/s.
    pub loop_natural_rad_s: f64,
    /// Damping ratio ζ of the phase loop.
    pub loop_damping: f64,
    /// η: learning rate of the Fourier coefficients, 1/s.
    pub learning_rate_per_s: f64,
    /// ε: the slope normalisation's floor, rad² (keeps δ finite before the shape is learned).
    pub slope_floor_rad2: f64,
}

impl OscillatorParams {
    /// Defaults for gait at `initial_period_s`: ω_n = 3 rad/s and ζ = 0.7 (a speed change is
    /// followed within about two cycles at 1 s strides), η = 1/s, ε = (2°)², periods 0.3–4 s
    /// (as the motion hierarchy's `min_cycle_s`, `max_cycle_s`).
    pub fn gait(initial_period_s: f64) -> Self {
        Self {
            initial_period_s,
            min_period_s: 0.3,
            max_period_s: 4.0,
            loop_natural_rad_s: 3.0,
            loop_damping: 0.7,
            learning_rate_per_s: 1.0,
            slope_floor_rad2: 2f64.to_radians().powi(2),
        }
    }

    /// Checks every value, naming it.
    pub fn validate(&self) -> Result<(), OscillatorError> {
        for (n, v) in [
            ("initial_period_s", self.initial_period_s),
            ("min_period_s", self.min_period_s),
            ("loop_natural_rad_s", self.loop_natural_rad_s),
            ("loop_damping", self.loop_damping),
            ("learning_rate_per_s", self.learning_rate_per_s),
            ("slope_floor_rad2", self.slope_floor_rad2),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(OscillatorError::NotPositive { field: n, value: v });
            }
        }
        if !(self.max_period_s >= self.min_period_s && self.max_period_s.is_finite()) {
            return Err(OscillatorError::PeriodRange {
                min_period_s: self.min_period_s,
                max_period_s: self.max_period_s,
            });
        }
        Ok(())
    }
}

/// Oscillator settings that [`OscillatorParams::validate`] refuses.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum OscillatorError {
    /// A value that must be positive is not (or is not finite).
    #[error("oscillator {field} must be a positive number, got {value}")]
    NotPositive {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The longest period is shorter than the shortest, or not finite.
    #[error("oscillator max_period_s {max_period_s} must be at least min_period_s {min_period_s}")]
    PeriodRange {
        /// `min_period_s`.
        min_period_s: f64,
        /// `max_period_s`.
        max_period_s: f64,
    },
}

/// The oscillator: phase, frequency and the learned shape of its input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveOscillator {
    k_phi: f64,
    k_omega: f64,
    eta: f64,
    eps: f64,
    omega_min: f64,
    omega_max: f64,
    /// Unwrapped phase, rad.
    phi: f64,
    omega: f64,
    a0: f64,
    a: [f64; HARMONICS],
    b: [f64; HARMONICS],
    started: bool,
    /// 1/(time constant) of the fit-quality averages, 1/s (one initial period).
    quality_rate: f64,
    /// Running mean of e², rad².
    err2: f64,
    /// Running mean of θ, rad.
    mean: f64,
    /// Running mean of (θ − mean)², rad².
    var2: f64,
    /// Time left in the warm-up (shape learned at the initial frequency), s.
    warmup_s: f64,
}

impl AdaptiveOscillator {
    /// An oscillator at phase 0 and the initial period.
    pub fn new(p: &OscillatorParams) -> Result<Self, OscillatorError> {
        p.validate()?;
        let wn = p.loop_natural_rad_s;
        Ok(Self {
            k_phi: 2.0 * p.loop_damping * wn,
            k_omega: wn * wn,
            eta: p.learning_rate_per_s,
            eps: p.slope_floor_rad2,
            omega_min: TAU / p.max_period_s,
            omega_max: TAU / p.min_period_s,
            phi: 0.0,
            omega: (TAU / p.initial_period_s).clamp(TAU / p.max_period_s, TAU / p.min_period_s),
            a0: 0.0,
            a: [0.0; HARMONICS],
            b: [0.0; HARMONICS],
            started: false,
            quality_rate: 1.0 / p.initial_period_s,
            err2: 0.0,
            mean: 0.0,
            var2: 0.0,
            warmup_s: WARMUP_PERIODS * p.initial_period_s,
        })
    }

    /// One step with the input `theta` (rad) over `dt` (s): the module doc's update.
    pub fn step(&mut self, theta: f64, dt: f64) {
        if !theta.is_finite() {
            // A lost reading: free-run at the current frequency.
            self.phi += self.omega * dt;
            return;
        }
        if !self.started {
            self.a0 = theta;
            self.mean = theta;
            self.started = true;
        }
        let (s1, c1) = self.phi.sin_cos();
        let (mut s, mut c) = (s1, c1);
        let mut est = self.a0;
        let mut basis = [(0.0, 0.0); HARMONICS];
        for (i, b) in basis.iter_mut().enumerate() {
            *b = (c, s);
            est += self.a[i] * c + self.b[i] * s;
            (s, c) = (s * c1 + c * s1, c * c1 - s * s1);
        }
        // The fundamental alone steers the phase (module doc).
        let slope = self.b[0] * c1 - self.a[0] * s1;
        let norm = self.a[0] * self.a[0] + self.b[0] * self.b[0];
        let e = theta - est;
        let q = self.quality(e, theta, dt);
        let delta = q
            * (e * slope / (0.5 * norm + self.eps))
                .clamp(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
        self.omega = (self.omega + self.k_omega * delta * dt).clamp(self.omega_min, self.omega_max);
        self.phi += (self.omega + self.k_phi * delta) * dt;
        let g = 2.0 * self.eta * e * dt;
        self.a0 += self.eta * e * dt;
        for (i, (c, s)) in basis.iter().enumerate() {
            self.a[i] += g * c;
            self.b[i] += g * s;
        }
    }

    /// The fit quality q = 1 − ⟨e²⟩/⟨(θ − θ̄)²⟩ in [0, 1], averaged over about a cycle: the
    /// share of the input the learned series explains (0 during the warm-up). The phase error
    /// is weighted by it, so that a poor model (a new gait) does not steer the loop.
    fn quality(&mut self, e: f64, theta: f64, dt: f64) -> f64 {
        let a = (self.quality_rate * dt).min(1.0);
        self.err2 += a * (e * e - self.err2);
        self.mean += a * (theta - self.mean);
        let c = theta - self.mean;
        self.var2 += a * (c * c - self.var2);
        if self.warmup_s > 0.0 {
            self.warmup_s -= dt;
            return 0.0;
        }
        if self.var2 <= 0.0 {
            return 0.0;
        }
        (1.0 - self.err2 / self.var2).clamp(0.0, 1.0)
    }

    /// The unwrapped phase, rad.
    pub fn phase_rad(&self) -> f64 {
        self.phi
    }

    /// The frequency estimate, rad/s.
    pub fn omega_rad_s(&self) -> f64 {
        self.omega
    }

    /// The period estimate, s.
    pub fn period_s(&self) -> f64 {
        TAU / self.omega
    }

    /// The learned model of the input at the current phase, rad.
    pub fn estimate(&self) -> f64 {
        let mut est = self.a0;
        for i in 0..HARMONICS {
            let (s, c) = (((i + 1) as f64) * self.phi).sin_cos();
            est += self.a[i] * c + self.b[i] * s;
        }
        est
    }
}

/// The primitive's clock under the oscillator: how fast the primitive's own time runs.
///
/// A heel strike restarts the primitive and marks the oscillator's phase. From then on the
/// primitive should be p_osc = (φ − φ_hs)/2π of the way through its cycle; it is
/// p_prim = t_prim/τ. The rate is
///
/// ```text
/// r = (ω τ / 2π) (1 + K_sync (p_osc − p_prim)),   clamped to [1/2, 2]
/// ```
///
/// so the primitive runs at the oscillator's frequency and catches up with its phase within
/// about 1/K_sync of a cycle. With ω = 2π/τ and no phase correction r is 1: the heel-strike
/// clock. The rate is held until it moves by more than [`RATE_STEP`], so the primitive's
/// discretisation (a 6×6 matrix exponential, `dmp::integrate`) is recomputed rarely; the phase
/// term absorbs the held difference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseClock {
    osc: AdaptiveOscillator,
    phi_at_strike: f64,
    rate: f64,
}

/// K_sync of [`PhaseClock`], per cycle of phase error.
pub const SYNC_GAIN: f64 = 2.0;
/// The held rate changes when the wanted one differs by more than this.
pub const RATE_STEP: f64 = 1.0 / 128.0;

impl PhaseClock {
    /// A clock over a new oscillator.
    pub fn new(p: &OscillatorParams) -> Result<Self, OscillatorError> {
        Ok(Self {
            osc: AdaptiveOscillator::new(p)?,
            phi_at_strike: 0.0,
            rate: 1.0,
        })
    }

    /// The oscillator.
    pub fn oscillator(&self) -> &AdaptiveOscillator {
        &self.osc
    }

    /// A heel strike: the primitive restarts, its phase is counted from here.
    pub fn heel_strike(&mut self) {
        self.phi_at_strike = self.osc.phi;
    }

    /// One tick: steps the oscillator on `theta` and returns the primitive's clock rate, given
    /// its time `t_prim_s` since the restart and its period `tau_s`.
    pub fn step(&mut self, theta: f64, dt: f64, t_prim_s: f64, tau_s: f64) -> f64 {
        self.osc.step(theta, dt);
        let p_osc = (self.osc.phi - self.phi_at_strike) / TAU;
        let p_prim = t_prim_s / tau_s;
        let want =
            (self.osc.omega * tau_s / TAU * (1.0 + SYNC_GAIN * (p_osc - p_prim))).clamp(0.5, 2.0);
        if (want - self.rate).abs() > RATE_STEP {
            self.rate = (want / RATE_STEP).round() * RATE_STEP;
        }
        self.rate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    /// A hip-like curve of phase `p` (cycles): a fundamental and a second harmonic, rad.
    fn hip(p: f64) -> f64 {
        0.35 * (TAU * p).cos() + 0.08 * (2.0 * TAU * p + 0.7).sin() + 0.1
    }

    /// Runs the oscillator on `hip` of the true phase given per tick by `phase(t)`, returning
    /// per tick (t, true phase in cycles, estimated phase in cycles, estimated period).
    fn track(
        initial_period_s: f64,
        seconds: f64,
        noise_rad: f64,
        phase: impl Fn(f64) -> f64,
    ) -> Vec<(f64, f64, f64, f64)> {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = Normal::new(0.0, noise_rad.max(1e-300)).unwrap();
        let mut o = AdaptiveOscillator::new(&OscillatorParams::gait(initial_period_s)).unwrap();
        let ticks = (seconds / DT) as usize;
        let mut out = Vec::with_capacity(ticks);
        for k in 0..ticks {
            let t = k as f64 * DT;
            let p = phase(t);
            let noise = if noise_rad > 0.0 {
                n.sample(&mut rng)
            } else {
                0.0
            };
            o.step(hip(p) + noise, DT);
            out.push((t, p, o.phase_rad() / TAU, o.period_s()));
        }
        out
    }

    /// Over the cycle starting at `t0` (of length `period`): the largest deviation of the
    /// phase error (estimated − true, in cycles) from its mean, and the mean period estimate.
    fn cycle_stats(log: &[(f64, f64, f64, f64)], t0: f64, period: f64) -> (f64, f64) {
        let w: Vec<_> = log
            .iter()
            .filter(|r| r.0 >= t0 && r.0 < t0 + period)
            .collect();
        let err: Vec<f64> = w.iter().map(|r| r.2 - r.1).collect();
        let mean = err.iter().sum::<f64>() / err.len() as f64;
        let dev = err.iter().fold(0.0f64, |m, e| m.max((e - mean).abs()));
        let per = w.iter().map(|r| r.3).sum::<f64>() / w.len() as f64;
        (dev, per)
    }

    /// Started 20 % off (1.2 s for a 1.0 s signal), the oscillator's period is within 1 % and
    /// its phase error varies by less than 0.02 cycle within the 5th cycle, and stays so.
    #[test]
    fn locks_onto_a_periodic_signal_within_five_cycles() {
        let log = track(1.2, 30.0, 0.0, |t| t);
        for c in 4..30 {
            let (dev, per) = cycle_stats(&log, c as f64, 1.0);
            assert!(
                dev < 0.02 && (per - 1.0).abs() < 0.01,
                "cycle {c}: phase deviation {dev} cycles, period {per}"
            );
        }
        // and not already in the first: the test sees the locking.
        let (_, per) = cycle_stats(&log, 0.0, 1.0);
        assert!((per - 1.0).abs() > 0.05, "{per}");
    }

    /// A step from 1.1 s to 0.85 s strides (free to fast walking) at t = 22 s: the period
    /// estimate is within 3 % of the new one in the third cycle after the change and the
    /// phase error is steady (< 0.02 cycle) from the fourth.
    #[test]
    fn follows_a_step_change_of_frequency_within_three_cycles() {
        let (t1, t2, at) = (1.1, 0.85, 22.0);
        let phase = |t: f64| {
            if t < at {
                t / t1
            } else {
                at / t1 + (t - at) / t2
            }
        };
        let log = track(1.1, at + 12.0 * t2, 0.0, phase);
        let (_, per) = cycle_stats(&log, at + 2.0 * t2, t2);
        assert!((per - t2).abs() < 0.03 * t2, "third cycle: period {per}");
        for c in 3..12 {
            let (dev, per) = cycle_stats(&log, at + c as f64 * t2, t2);
            assert!(
                dev < 0.02 && (per - t2).abs() < 0.01 * t2,
                "cycle {c} after: phase deviation {dev}, period {per}"
            );
        }
        // The first cycle after the change still lags: the change is seen, not known.
        let (_, per) = cycle_stats(&log, at, t2);
        assert!(per > t2 * 1.05, "{per}");
    }

    /// With the inclinometer's noise ×5 (1° SD) the locked period is within 1 % and the phase
    /// error within 0.03 cycle of its mean.
    #[test]
    fn is_robust_to_noise() {
        let log = track(1.2, 30.0, 1f64.to_radians(), |t| t);
        for c in 6..30 {
            let (dev, per) = cycle_stats(&log, c as f64, 1.0);
            assert!(
                dev < 0.03 && (per - 1.0).abs() < 0.01,
                "cycle {c}: phase deviation {dev}, period {per}"
            );
        }
    }

    #[test]
    fn the_same_input_gives_the_same_estimate() {
        let a = track(1.2, 5.0, 0.01, |t| t);
        let b = track(1.2, 5.0, 0.01, |t| t);
        assert_eq!(a, b);
    }

    /// Locked on a 1 s signal, a primitive of τ = 1 s runs at rate 1; of τ = 1.25 s (the last
    /// cycle was slower) at 1.25, so it ends its cycle with the pilot.
    #[test]
    fn the_clock_runs_the_primitive_at_the_oscillators_pace() {
        let mut c = PhaseClock::new(&OscillatorParams::gait(1.0)).unwrap();
        for k in 0..20_000 {
            c.step(hip(k as f64 * DT), DT, 0.0, 1.0);
        }
        c.heel_strike();
        let mut d = c;
        let (mut t1, mut t2) = (0.0, 0.0);
        for k in 0..500 {
            let th = hip((20_000 + k) as f64 * DT);
            t1 += c.step(th, DT, t1, 1.0) * DT;
            t2 += d.step(th, DT, t2, 1.25) * DT;
        }
        assert!((t1 - 0.5).abs() < 0.01, "{t1}");
        assert!((t2 - 0.625).abs() < 0.015, "{t2}");
    }

    #[test]
    fn bad_settings_are_named() {
        let mut p = OscillatorParams::gait(1.0);
        p.loop_damping = f64::NAN;
        assert!(AdaptiveOscillator::new(&p)
            .unwrap_err()
            .to_string()
            .contains("loop_damping"));
    }

    /// Prints the measured lock and step numbers (`cargo test --lib phase -- --nocapture`).
    #[test]
    fn measured_lock_and_step_numbers() {
        let log = track(1.2, 30.0, 0.0, |t| t);
        let lock = (0..30)
            .find(|&c| {
                let (d, p) = cycle_stats(&log, c as f64, 1.0);
                d < 0.02 && (p - 1.0).abs() < 0.01
            })
            .unwrap();
        let (t1, t2, at) = (1.1, 0.85, 22.0);
        let log = track(1.1, at + 12.0 * t2, 0.0, |t: f64| {
            if t < at {
                t / t1
            } else {
                at / t1 + (t - at) / t2
            }
        });
        let step = (0..12)
            .find(|&c| (cycle_stats(&log, at + c as f64 * t2, t2).1 - t2).abs() < 0.03 * t2)
            .unwrap();
        eprintln!("oscillator: locked in cycle {} (1-based) from 20 % off; after 1.1 → 0.85 s the period is within 3 % in cycle {} after the change", lock + 1, step + 1);
        assert!(lock <= 4 && step <= 2);
    }
}
