//! The sensors the paper names, with their own imperfections (Sec. III-A1, III-B1):
//!
//! - **Joint encoder** (exoskeleton angle θ_e): an absolute encoder with
//!   `encoder_counts_per_rev` counts (default 2¹⁴, 3.8·10⁻⁴ rad); its velocity comes from the
//!   motor-side encoder through the 150:1 gear, modelled as the true velocity plus white noise
//!   (default 0.005 rad/s, 1 SD).
//! - **Strap inclinometers** (the pilot's angle θ_h): the node combines the inclinometers on the
//!   two straps around its joint into the pilot's joint angle. MEMS inclinometers filter their
//!   output; we model that as a first-order lag (default time constant 25 ms) plus white noise
//!   (default 0.2°, 1 SD). The lag decides results: the coupling of eq (6) compares the lagging
//!   inclinometer with the current encoder, so the defaults are stated here and configurable.
//! - **Plantar sensors**: heel strikes at the pilot's cycle starts, optionally with jitter.
//!
//! Randomness comes from a seeded generator owned by each sensor, so a run is reproducible.

use crate::invalid::InvalidValue;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Sensor settings (SI units in the names, angles of the noise in degrees where stated).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorParams {
    /// Joint encoder counts per revolution.
    pub encoder_counts_per_rev: u32,
    /// Velocity noise of the encoder, rad/s (1 SD).
    pub encoder_velocity_noise_rad_s: f64,
    /// Inclinometer joint-angle noise, degrees (1 SD).
    pub inclinometer_noise_deg: f64,
    /// Inclinometer first-order lag time constant, s (0: none).
    pub inclinometer_lag_s: f64,
    /// Heel-strike detection jitter, s (1 SD).
    pub heel_strike_jitter_s: f64,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            encoder_counts_per_rev: 1 << 14,
            encoder_velocity_noise_rad_s: 0.005,
            inclinometer_noise_deg: 0.2,
            inclinometer_lag_s: 0.025,
            heel_strike_jitter_s: 0.0,
        }
    }
}

impl SensorParams {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        if self.encoder_counts_per_rev == 0 {
            return Err(InvalidValue::AtLeastOne {
                field: "sensors.encoder_counts_per_rev".into(),
            });
        }
        for (name, v) in [
            (
                "encoder_velocity_noise_rad_s",
                self.encoder_velocity_noise_rad_s,
            ),
            ("inclinometer_noise_deg", self.inclinometer_noise_deg),
            ("inclinometer_lag_s", self.inclinometer_lag_s),
            ("heel_strike_jitter_s", self.heel_strike_jitter_s),
        ] {
            InvalidValue::non_negative(format_args!("sensors.{name}"), v)?;
        }
        Ok(())
    }
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// One joint's encoder.
#[derive(Debug, Clone)]
pub struct Encoder {
    step_rad: f64,
    velocity_noise: f64,
    rng: ChaCha8Rng,
}

impl Encoder {
    /// An encoder with its own seeded noise.
    pub fn new(p: &SensorParams, seed: u64) -> Self {
        Self {
            step_rad: std::f64::consts::TAU / p.encoder_counts_per_rev as f64,
            velocity_noise: p.encoder_velocity_noise_rad_s,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Reads (angle, velocity) of a joint at true (θ, θ̇).
    pub fn read(&mut self, theta: f64, omega: f64) -> (f64, f64) {
        let q = (theta / self.step_rad).round() * self.step_rad;
        (q, omega + self.velocity_noise * gauss(&mut self.rng))
    }
}

/// The pilot-angle measurement of one joint's strap inclinometers.
#[derive(Debug, Clone)]
pub struct Inclinometer {
    lag_s: f64,
    noise_rad: f64,
    filtered: Option<f64>,
    /// The lag's gain 1 − exp(−Δt/τ) for the last Δt (as bits) it was asked for: a run asks for
    /// the same Δt every tick, so the exponential is evaluated once, not per reading.
    gain: Option<(u64, f64)>,
    rng: ChaCha8Rng,
}

impl Inclinometer {
    /// An inclinometer pair with its own seeded noise.
    pub fn new(p: &SensorParams, seed: u64) -> Self {
        Self {
            lag_s: p.inclinometer_lag_s,
            noise_rad: p.inclinometer_noise_deg.to_radians(),
            filtered: None,
            gain: None,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Advances the lag by `dt` towards the true angle and reads it (with noise).
    pub fn read(&mut self, dt: f64, theta_h: f64) -> f64 {
        let f = match self.filtered {
            None => theta_h,
            Some(prev) if self.lag_s > 0.0 => prev + self.gain(dt) * (theta_h - prev),
            Some(_) => theta_h,
        };
        self.filtered = Some(f);
        f + self.noise_rad * gauss(&mut self.rng)
    }

    /// 1 − exp(−Δt/τ), evaluated anew only when `dt` differs (bit for bit) from the last.
    fn gain(&mut self, dt: f64) -> f64 {
        match self.gain {
            Some((bits, g)) if bits == dt.to_bits() => g,
            _ => {
                let g = 1.0 - (-dt / self.lag_s).exp();
                self.gain = Some((dt.to_bits(), g));
                g
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoder_quantises_to_its_resolution() {
        let p = SensorParams {
            encoder_velocity_noise_rad_s: 0.0,
            ..SensorParams::default()
        };
        let mut e = Encoder::new(&p, 1);
        let step = std::f64::consts::TAU / 16384.0;
        for k in 0..1000 {
            let th = -1.0 + k as f64 * 0.00237;
            let (q, v) = e.read(th, 0.7);
            assert!((q - th).abs() <= step / 2.0 + 1e-15);
            assert!(((q / step).round() * step - q).abs() < 1e-12);
            assert_eq!(v, 0.7);
        }
    }

    #[test]
    fn inclinometer_lags_a_step_by_its_time_constant() {
        let p = SensorParams {
            inclinometer_noise_deg: 0.0,
            ..SensorParams::default()
        };
        let mut s = Inclinometer::new(&p, 1);
        s.read(0.001, 0.0);
        let mut v = 0.0;
        for _ in 0..25 {
            v = s.read(0.001, 1.0);
        }
        // After one time constant a first-order lag has covered 1 − 1/e of a step.
        assert!((v - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "{v}");
    }

    #[test]
    fn inclinometer_gain_is_the_exponential_of_each_step() {
        // Varying steps (the gain kept for one Δt must not serve another) against the formula.
        let p = SensorParams {
            inclinometer_noise_deg: 0.0,
            ..SensorParams::default()
        };
        let mut s = Inclinometer::new(&p, 1);
        let mut prev = s.read(0.001, 0.0);
        for k in 0..200 {
            let dt = [0.001, 0.001, 0.002, 0.0005][k % 4];
            let target = (k as f64 * 0.1).sin();
            let want = prev + (1.0 - (-dt / p.inclinometer_lag_s).exp()) * (target - prev);
            prev = s.read(dt, target);
            assert_eq!(prev.to_bits(), want.to_bits(), "reading {k}, dt {dt}");
        }
    }

    #[test]
    fn inclinometer_noise_has_the_stated_spread_and_is_seeded() {
        let p = SensorParams {
            inclinometer_lag_s: 0.0,
            ..SensorParams::default()
        };
        let mut a = Inclinometer::new(&p, 7);
        let mut b = Inclinometer::new(&p, 7);
        let xs: Vec<f64> = (0..20_000).map(|_| a.read(0.001, 0.0)).collect();
        let ys: Vec<f64> = (0..20_000).map(|_| b.read(0.001, 0.0)).collect();
        assert_eq!(xs, ys);
        let sd = crate::numeric::variance(&xs).sqrt().to_degrees();
        assert!((sd - 0.2).abs() < 0.01, "{sd}");
    }
}
