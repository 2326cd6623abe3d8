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

/// A torque command split for a drive that closes its own PD (CubeMars AK MIT mode,
/// `mode: "drive-pd"`): what goes into the MIT frame, in joint coordinates.
///
/// ```text
/// kp' = s·kp_drive, kd' = s·kd_drive
/// t_ff = τ_cmd − kp'·(y − θ_e) − kd'·(ẏ − θ̇_e)
/// ```
///
/// τ_cmd is the command the host would send torque-only (saturated, soft-started, softened
/// near the limits: [`LowLevelParams::torque`] and `control::safety`), s the factor it was
/// scaled by (soft start × shutdown ramp). Unsaturated, at s = 1 and away from the limits,
/// t_ff = Ĵ ÿ + ĝ(θ_e) + b̂ θ̇_e + (K_p − kp_drive)(y − θ_e) + (K_d − kd_drive)(ẏ − θ̇_e): the
/// model terms (inertia × acceleration, gravity, viscous friction) and the part of the host's
/// gains the drive does not run. The drive's law kp'·(p_des − p) + kd'·(v_des − v) + t_ff
/// therefore equals τ_cmd whenever its own reading (p, v) equals the host's (θ_e, θ̇_e); between
/// the host's samples the drive's PD reacts to its own, fresher encoder.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DrivePdTerms {
    /// p_des = y, rad.
    pub position_rad: f64,
    /// v_des = ẏ, rad/s.
    pub velocity_rad_s: f64,
    /// kp', N·m/rad.
    pub kp_nm_per_rad: f64,
    /// kd', N·m·s/rad.
    pub kd_nms_per_rad: f64,
    /// t_ff, N·m.
    pub torque_ff_nm: f64,
}

/// Splits the command `torque_nm` computed against `r` into the drive's PD with gains
/// `kp_drive`, `kd_drive` and the remaining feed-forward ([`DrivePdTerms`]). A non-finite
/// reference or scale gives the torque-only split (kp = kd = 0, t_ff = `torque_nm`).
pub fn drive_pd(
    torque_nm: f64,
    r: &crate::can::DriveReference,
    kp_drive: f64,
    kd_drive: f64,
) -> DrivePdTerms {
    let s = r.scale;
    let kp = s * kp_drive;
    let kd = s * kd_drive;
    let ff = torque_nm
        - kp * (r.angle_rad - r.measured_angle_rad)
        - kd * (r.velocity_rad_s - r.measured_velocity_rad_s);
    if !(ff.is_finite() && kp.is_finite() && kd.is_finite() && (0.0..=1.0).contains(&s)) {
        return DrivePdTerms {
            torque_ff_nm: torque_nm,
            ..DrivePdTerms::default()
        };
    }
    DrivePdTerms {
        position_rad: r.angle_rad,
        velocity_rad_s: r.velocity_rad_s,
        kp_nm_per_rad: kp,
        kd_nms_per_rad: kd,
        torque_ff_nm: ff,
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
    fn the_drive_pd_split_leaves_the_model_terms_and_the_gains_the_drive_does_not_run() {
        let c = LowLevelParams::default();
        let d = Reference {
            y: 0.4,
            dy: 1.5,
            ddy: -3.0,
            ..Reference::default()
        };
        let (th, dth) = (0.35, 1.2);
        let (tau, sat) = c.torque(&d, th, dth);
        assert!(!sat);
        let r = crate::can::DriveReference {
            angle_rad: d.y,
            velocity_rad_s: d.dy,
            measured_angle_rad: th,
            measured_velocity_rad_s: dth,
            scale: 1.0,
            torque_limit_nm: 60.0,
        };
        // The drive runs K_p and half of K_d: t_ff = model terms + the other half of K_d.
        let p = drive_pd(tau, &r, 300.0, 5.0);
        let model = c.inertia_kgm2 * d.ddy + c.gravity_nm * th.sin() + c.viscous_nms_per_rad * dth;
        assert!((p.torque_ff_nm - (model + 5.0 * (d.dy - dth))).abs() < 1e-12);
        assert_eq!((p.position_rad, p.velocity_rad_s), (d.y, d.dy));
        // The drive's law on the host's reading gives the host's torque back.
        let total = p.kp_nm_per_rad * (p.position_rad - th)
            + p.kd_nms_per_rad * (p.velocity_rad_s - dth)
            + p.torque_ff_nm;
        assert!((total - tau).abs() < 1e-12, "{total} vs {tau}");
        // The soft start scales the gains with the torque.
        let half = drive_pd(
            tau * 0.5,
            &crate::can::DriveReference { scale: 0.5, ..r },
            300.0,
            5.0,
        );
        assert_eq!(half.kp_nm_per_rad, 150.0);
        assert!((half.torque_ff_nm - p.torque_ff_nm * 0.5).abs() < 1e-12);
        // A non-finite reference falls back to torque only.
        let nan = drive_pd(
            tau,
            &crate::can::DriveReference {
                angle_rad: f64::NAN,
                ..r
            },
            300.0,
            5.0,
        );
        assert_eq!(
            (nan.kp_nm_per_rad, nan.kd_nms_per_rad, nan.torque_ff_nm),
            (0.0, 0.0, tau)
        );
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
