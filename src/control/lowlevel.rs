//! The low-level controller shared by every motion hierarchy: computed-torque tracking of the
//! desired trajectory (y, ẏ, ÿ) with PD feedback on the encoder, saturated at the torque limit.
//!
//! ```text
//! τ = Ĵ ÿ + K_p (y − θ_e) + K_d (ẏ − θ̇_e) + ĝ(θ_e) + b̂ θ̇_e,   |τ| ≤ τ_max
//! ```
//!
//! Ĵ, ĝ, b̂ are the controller's *nominal* model of the link (inertia, gravity torque, viscous
//! friction); they need not equal the plant's. The paper's HIL framework also learns the
//! low-level controller (its sensitivity factors); here it is fixed, because the paper reports
//! only the motion hierarchy (Sec. III-A2: "we only focus on … the motion learning hierarchy").
//!
//! Default gains for the knee platform: K_p = 300 N·m/rad and K_d = 10 N·m·s/rad put the
//! closed loop of the nominal link (Ĵ = 0.109 kg·m²) at about 8 Hz, critically damped, well below
//! the 1 kHz tick and the strap's own resonance.

use super::primitive::Reference;
use crate::invalid::InvalidValue;

/// Gains, nominal model and limit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LowLevelParams {
    /// K_p, N·m/rad.
    pub kp_nm_per_rad: f64,
    /// K_d, N·m·s/rad.
    pub kd_nms_per_rad: f64,
    /// Ĵ, kg·m².
    pub inertia_kgm2: f64,
    /// m̂ g l̂ of the gravity model ĝ(θ) = m̂ g l̂ sin θ, N·m.
    pub gravity_nm: f64,
    /// b̂, N·m·s/rad.
    pub viscous_nms_per_rad: f64,
    /// τ_max, N·m.
    pub torque_limit_nm: f64,
}

/// The knee platform's nominal link, as the controller models it: a 2 kg shank with its centre
/// of mass 0.20 m from the knee and a radius of gyration of 0.12 m, viscous friction
/// 0.5 N·m·s/rad, a 60 N·m drive. The simulated knee (`sim::knee`) is built to the same
/// numbers (a test there checks they agree); a real platform gives its own in `low_level`.
const KNEE_MASS_KG: f64 = 2.0;
const KNEE_COM_M: f64 = 0.20;
const KNEE_GYRATION_M: f64 = 0.12;
/// Standard gravity, m/s².
const G: f64 = 9.80665;

impl Default for LowLevelParams {
    fn default() -> Self {
        let (m, l, r) = (KNEE_MASS_KG, KNEE_COM_M, KNEE_GYRATION_M);
        Self {
            kp_nm_per_rad: 300.0,
            kd_nms_per_rad: 10.0,
            inertia_kgm2: m * (l * l + r * r),
            gravity_nm: m * G * l,
            viscous_nms_per_rad: 0.5,
            torque_limit_nm: 60.0,
        }
    }
}

impl LowLevelParams {
    /// Hip defaults for the 4-joint exoskeleton (`sim::hualex` with pilot B): nominal inertia of
    /// the straight leg about the hip 0.98 kg·m² and its gravity 18.8 N·m; K_p = 800 N·m/rad and
    /// K_d = 40 N·m·s/rad (about 4.5 Hz, damping ratio 0.7); limit 100 N·m. Each joint is treated
    /// as decoupled: the other joint's share of inertia and gravity is a disturbance the PD
    /// rejects.
    pub fn hip() -> Self {
        Self {
            kp_nm_per_rad: 800.0,
            kd_nms_per_rad: 40.0,
            inertia_kgm2: 0.98,
            gravity_nm: 18.8,
            viscous_nms_per_rad: 0.8,
            torque_limit_nm: 100.0,
        }
    }

    /// Checks the values (finite; gains, inertia and limit ≥ 0, limit > 0).
    pub fn validate(&self, joint: &str) -> Result<(), InvalidValue> {
        for (n, v) in [
            ("kp_nm_per_rad", self.kp_nm_per_rad),
            ("kd_nms_per_rad", self.kd_nms_per_rad),
            ("inertia_kgm2", self.inertia_kgm2),
            ("gravity_nm", self.gravity_nm),
            ("viscous_nms_per_rad", self.viscous_nms_per_rad),
        ] {
            InvalidValue::non_negative(format_args!("low_level.{joint}.{n}"), v)?;
        }
        InvalidValue::positive(
            format_args!("low_level.{joint}.torque_limit_nm"),
            self.torque_limit_nm,
        )
    }

    /// The saturated torque command and whether it saturated. Non-finite inputs give 0.
    pub fn torque(&self, d: &Reference, theta_e: f64, dtheta_e: f64) -> (f64, bool) {
        let tau = self.inertia_kgm2 * d.ddy
            + self.kp_nm_per_rad * (d.y - theta_e)
            + self.kd_nms_per_rad * (d.dy - dtheta_e)
            + self.gravity_nm * theta_e.sin()
            + self.viscous_nms_per_rad * dtheta_e;
        if !tau.is_finite() {
            return (0.0, true);
        }
        let lim = self.torque_limit_nm;
        (tau.clamp(-lim, lim), tau.abs() > lim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::knee::{KneeParams, KneePlant};
    use crate::sim::pilot::PilotSample;

    #[test]
    fn tracks_a_reference_on_the_nominal_plant_without_a_strap() {
        let kp = KneeParams {
            strap_stiffness_nm_per_rad: 0.0,
            strap_damping_nms_per_rad: 0.0,
            coulomb_nm: 0.0,
            ..KneeParams::default()
        };
        let mut plant = KneePlant::new(kp, 0.0);
        let c = LowLevelParams::default();
        let dt = 1e-3;
        let mut worst = 0.0f64;
        for k in 0..3000 {
            let t = k as f64 * dt;
            let w = std::f64::consts::TAU;
            let d = Reference {
                y: 0.5 * (1.0 - (w * t).cos()),
                dy: 0.5 * w * (w * t).sin(),
                ddy: 0.5 * w * w * (w * t).cos(),
                ..Reference::default()
            };
            let (tau, _) = c.torque(&d, plant.theta, plant.omega);
            plant.step(t, dt, tau, |_| PilotSample::default());
            if k > 500 {
                let want = 0.5 * (1.0 - (w * (t + dt)).cos());
                worst = worst.max((plant.theta - want).abs());
            }
        }
        // Exact model, one tick of zero-order hold: tracking within a few milliradians.
        assert!(worst < 5e-3, "{worst}");
    }

    #[test]
    fn saturates_and_survives_nan() {
        let c = LowLevelParams::default();
        let d = Reference {
            y: 10.0,
            ..Reference::default()
        };
        assert_eq!(c.torque(&d, 0.0, 0.0), (60.0, true));
        let d = Reference {
            y: f64::NAN,
            ..Reference::default()
        };
        assert_eq!(c.torque(&d, 0.0, 0.0), (0.0, true));
    }
}
