//! The paper's single-DOF knee platform (Sec. III-A1, Fig. 1): the exoskeleton's shank link
//! hangs from a fixed thigh and swings about the knee, driven by a torque-limited motor and
//! pulled by the pilot's shank through a compliant strap.
//!
//! ```text
//! J θ̈_e = sat(τ_m) + τ_s − m g l sin θ_e − b θ̇_e − τ_c tanh(θ̇_e / ω_c)
//! τ_s = k_s (θ_h − θ_e) + d_s (θ̇_h − θ̇_e)      (the physical strap torque)
//! ```
//!
//! θ is knee flexion (0 = shank hanging straight, thigh vertical), so gravity pulls the shank
//! back towards 0. The strap's true k_s and d_s are the plant's secret: the controller never
//! sees them (the paper's impedance gains k_p, k_d of eq 6 are the controller's model of them).
//! The pilot's motion is imposed (see [`super::pilot`]).
//!
//! # Default values and where they come from
//! The paper gives no numbers for its ADAMS model; these are ours, chosen to be typical of a
//! powered knee orthosis: shank link 2.0 kg with its centre of mass 0.20 m below the knee and a
//! radius of gyration about it of 0.12 m (an aluminium tube with motor housing and cuff),
//! so J = m (l² + r²) = 0.109 kg·m²; viscous friction 0.5 N·m·s/rad and Coulomb friction
//! 0.3 N·m of a geared joint; motor torque limit 60 N·m (a 90 W dc motor with a 150:1 gear, as on
//! HUALEX, peaks around there); strap 150 N·m/rad and 1.5 N·m·s/rad (a padded cuff of about
//! 2.4 kN/m at 0.25 m from the knee). Every value is configurable.
//!
//! The step is classical RK4 with the motor torque held over the step and the pilot's motion
//! evaluated exactly at the sub-step times.

use super::pilot::PilotSample;
use crate::invalid::InvalidValue;

/// Standard gravity, m/s².
pub const G: f64 = 9.80665;

/// Physical parameters of the knee platform (SI units in the names).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KneeParams {
    /// Link mass, kg.
    pub mass_kg: f64,
    /// Distance knee → centre of mass, m.
    pub com_m: f64,
    /// Inertia about the knee axis, kg·m².
    pub inertia_kgm2: f64,
    /// Viscous friction, N·m·s/rad.
    pub viscous_nms_per_rad: f64,
    /// Coulomb friction, N·m.
    pub coulomb_nm: f64,
    /// Motor torque limit, N·m.
    pub torque_limit_nm: f64,
    /// True strap stiffness, N·m/rad.
    pub strap_stiffness_nm_per_rad: f64,
    /// True strap damping, N·m·s/rad.
    pub strap_damping_nms_per_rad: f64,
}

impl Default for KneeParams {
    fn default() -> Self {
        let (m, l, r) = (2.0, 0.20, 0.12);
        Self {
            mass_kg: m,
            com_m: l,
            inertia_kgm2: m * (l * l + r * r),
            viscous_nms_per_rad: 0.5,
            coulomb_nm: 0.3,
            torque_limit_nm: 60.0,
            strap_stiffness_nm_per_rad: 150.0,
            strap_damping_nms_per_rad: 1.5,
        }
    }
}

/// Velocity scale of the smoothed Coulomb friction, rad/s.
const COULOMB_SCALE: f64 = 0.01;

impl KneeParams {
    /// Checks every value (finite; masses, lengths, inertia, limit > 0; frictions, strap ≥ 0).
    pub fn validate(&self) -> Result<(), InvalidValue> {
        let pos = [
            ("mass_kg", self.mass_kg),
            ("com_m", self.com_m),
            ("inertia_kgm2", self.inertia_kgm2),
            ("torque_limit_nm", self.torque_limit_nm),
        ];
        for (name, v) in pos {
            InvalidValue::positive(format_args!("plant.{name}"), v)?;
        }
        let nonneg = [
            ("viscous_nms_per_rad", self.viscous_nms_per_rad),
            ("coulomb_nm", self.coulomb_nm),
            (
                "strap_stiffness_nm_per_rad",
                self.strap_stiffness_nm_per_rad,
            ),
            ("strap_damping_nms_per_rad", self.strap_damping_nms_per_rad),
        ];
        for (name, v) in nonneg {
            InvalidValue::non_negative(format_args!("plant.{name}"), v)?;
        }
        Ok(())
    }

    /// The physical strap torque on the exoskeleton.
    pub fn strap_torque(&self, theta_h: f64, dtheta_h: f64, theta_e: f64, dtheta_e: f64) -> f64 {
        self.strap_stiffness_nm_per_rad * (theta_h - theta_e)
            + self.strap_damping_nms_per_rad * (dtheta_h - dtheta_e)
    }

    /// Gravity torque on the link at angle θ (restoring).
    pub fn gravity_torque(&self, theta: f64) -> f64 {
        -self.mass_kg * G * self.com_m * theta.sin()
    }

    /// Friction torque at velocity ω.
    pub fn friction_torque(&self, omega: f64) -> f64 {
        -self.viscous_nms_per_rad * omega - self.coulomb_nm * (omega / COULOMB_SCALE).tanh()
    }
}

/// The knee platform's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KneePlant {
    /// Parameters.
    pub params: KneeParams,
    /// θ_e, rad.
    pub theta: f64,
    /// θ̇_e, rad/s.
    pub omega: f64,
}

impl KneePlant {
    /// A plant at rest at `theta0`.
    pub fn new(params: KneeParams, theta0: f64) -> Self {
        Self {
            params,
            theta: theta0,
            omega: 0.0,
        }
    }

    fn accel(&self, theta: f64, omega: f64, torque: f64, pilot: &PilotSample) -> f64 {
        let p = &self.params;
        let strap = p.strap_torque(pilot.angle[0], pilot.velocity[0], theta, omega);
        (torque + strap + p.gravity_torque(theta) + p.friction_torque(omega)) / p.inertia_kgm2
    }

    /// Advances by `dt` from time `t` with motor torque `torque_nm` (saturated at the limit);
    /// `pilot(t)` gives the pilot's motion. Returns the torque actually applied.
    pub fn step(
        &mut self,
        t: f64,
        dt: f64,
        torque_nm: f64,
        pilot: impl Fn(f64) -> PilotSample,
    ) -> f64 {
        let p = [pilot(t), pilot(t + dt / 2.0), pilot(t + dt)];
        self.step_sampled(dt, torque_nm, [&p[0], &p[1], &p[2]])
    }

    /// [`KneePlant::step`] with the pilot already sampled at the RK4 stage times t, t + Δt/2 and
    /// t + Δt (`pilot`), so that a caller that also samples the pilot at t + Δt for its sensors
    /// evaluates each instant once.
    pub fn step_sampled(&mut self, dt: f64, torque_nm: f64, pilot: [&PilotSample; 3]) -> f64 {
        let lim = self.params.torque_limit_nm;
        let u = if torque_nm.is_nan() {
            0.0
        } else {
            torque_nm.clamp(-lim, lim)
        };
        let [p0, pm, p1] = pilot;
        let (th, om) = (self.theta, self.omega);
        let k1 = (om, self.accel(th, om, u, p0));
        let k2 = (
            om + dt / 2.0 * k1.1,
            self.accel(th + dt / 2.0 * k1.0, om + dt / 2.0 * k1.1, u, pm),
        );
        let k3 = (
            om + dt / 2.0 * k2.1,
            self.accel(th + dt / 2.0 * k2.0, om + dt / 2.0 * k2.1, u, pm),
        );
        let k4 = (
            om + dt * k3.1,
            self.accel(th + dt * k3.0, om + dt * k3.1, u, p1),
        );
        self.theta += dt / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
        self.omega += dt / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
        u
    }

    /// Kinetic plus potential energy, J.
    pub fn energy(&self) -> f64 {
        let p = &self.params;
        0.5 * p.inertia_kgm2 * self.omega * self.omega
            + p.mass_kg * G * p.com_m * (1.0 - self.theta.cos())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_controllers_nominal_knee_is_this_plant() {
        // control::lowlevel keeps its own nominal numbers (control does not import sim); on
        // the simulated knee they are the plant's true ones, bit for bit.
        let (k, n) = (
            KneeParams::default(),
            crate::control::lowlevel::LowLevelParams::default(),
        );
        assert_eq!(n.inertia_kgm2.to_bits(), k.inertia_kgm2.to_bits());
        assert_eq!(n.gravity_nm.to_bits(), (k.mass_kg * G * k.com_m).to_bits());
        assert_eq!(n.viscous_nms_per_rad, k.viscous_nms_per_rad);
        assert_eq!(n.torque_limit_nm, k.torque_limit_nm);
    }

    fn still(angle: f64) -> impl Fn(f64) -> PilotSample {
        move |_| {
            let mut s = PilotSample::default();
            s.angle[0] = angle;
            s
        }
    }

    #[test]
    fn unactuated_frictionless_link_conserves_energy() {
        let params = KneeParams {
            viscous_nms_per_rad: 0.0,
            coulomb_nm: 0.0,
            strap_stiffness_nm_per_rad: 0.0,
            strap_damping_nms_per_rad: 0.0,
            ..KneeParams::default()
        };
        let mut p = KneePlant::new(params, 1.0);
        let e0 = p.energy();
        for k in 0..10_000 {
            p.step(k as f64 * 1e-3, 1e-3, 0.0, still(0.0));
        }
        assert!(
            ((p.energy() - e0) / e0).abs() < 1e-8,
            "drift {}",
            (p.energy() - e0) / e0
        );
        assert!(p.theta.abs() <= 1.0 + 1e-9);
    }

    #[test]
    fn zero_stiffness_strap_transmits_no_torque() {
        let params = KneeParams {
            strap_stiffness_nm_per_rad: 0.0,
            strap_damping_nms_per_rad: 0.0,
            ..KneeParams::default()
        };
        let mut a = KneePlant::new(params, 0.3);
        let mut b = a;
        for k in 0..1000 {
            a.step(k as f64 * 1e-3, 1e-3, 1.0, still(0.0));
            b.step(k as f64 * 1e-3, 1e-3, 1.0, still(1.2));
        }
        assert_eq!(
            a.theta, b.theta,
            "the pilot cannot move the exo without a strap"
        );
    }

    #[test]
    fn strap_torque_matches_a_hand_computation() {
        let p = KneeParams::default();
        // 150 · (0.5 − 0.3) + 1.5 · (2 − 1) = 31.5 N·m.
        assert!((p.strap_torque(0.5, 2.0, 0.3, 1.0) - 31.5).abs() < 1e-12);
    }

    #[test]
    fn motor_torque_saturates() {
        let mut p = KneePlant::new(KneeParams::default(), 0.0);
        assert_eq!(p.step(0.0, 1e-3, 1e6, still(0.0)), 60.0);
        assert_eq!(p.step(0.0, 1e-3, f64::NAN, still(0.0)), 0.0);
    }

    #[test]
    fn strap_pulls_the_exo_to_a_still_pilot() {
        let mut p = KneePlant::new(KneeParams::default(), 0.0);
        for k in 0..5000 {
            p.step(k as f64 * 1e-3, 1e-3, 0.0, still(0.5));
        }
        // Equilibrium: k_s (0.5 − θ) = m g l sin θ.
        let prm = KneeParams::default();
        let resid = prm.strap_torque(0.5, 0.0, p.theta, 0.0) + prm.gravity_torque(p.theta);
        assert!(
            resid.abs() < 0.35,
            "{resid} (Coulomb friction can hold up to 0.3 N·m)"
        );
    }
}
