//! The coupled cooperative primitive (CCP), eqs (6)–(8): the DMP of eqs (1)–(5) coupled to an
//! impedance model of the pilot–exoskeleton interaction, so that the prediction is corrected
//! *within* a gait cycle.
//!
//! ```text
//! I  = k_p (θ_h − θ_e) + k_d (θ̇_h − θ̇_e)                 (6)  interaction
//! τż = α_z(β_z(g − y) − z) + c_d İ                       (7)  coupling at acceleration level
//! τẏ = z + f(x) + c_k I                                   (8)  coupling at velocity level
//! ```
//!
//! Θ = [c_k, c_d, k_p, k_d]. Only the products c_k·k_p, c_k·k_d, c_d·k_p, c_d·k_d enter the
//! dynamics ([`Theta::effective`]). Here are Θ and the two couplings as plain functions; the
//! integration with the extra inputs is `dmp::Integrator::step_coupled`, and the joint's motion
//! hierarchy that puts them together is `control::primitive::Motion`.

/// A Θ that [`Theta::validate`] refuses.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ThetaError {
    /// A component is NaN or infinite.
    #[error("Θ.{component} must be finite, got {value}")]
    NotFinite {
        /// `c_k`, `c_d`, `k_p` or `k_d`.
        component: &'static str,
        /// Its value.
        value: f64,
    },
    /// A component is beyond [`MAX_THETA`] in magnitude.
    #[error(
        "Θ.{component} = {value:e} is beyond any usable gain (expected |Θ.{component}| ≤ {:e})",
        MAX_THETA
    )]
    BeyondUsable {
        /// `c_k`, `c_d`, `k_p` or `k_d`.
        component: &'static str,
        /// Its value.
        value: f64,
    },
}

/// Θ = [c_k, c_d, k_p, k_d] of eqs (6)–(8).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Theta {
    /// c_k, scaling of I at velocity level (eq 8).
    pub c_k: f64,
    /// c_d, scaling of İ at acceleration level (eq 7).
    pub c_d: f64,
    /// k_p, stiffness of the impedance model (eq 6), per rad.
    pub k_p: f64,
    /// k_d, damping of the impedance model (eq 6), per rad/s.
    pub k_d: f64,
}

impl Theta {
    /// Checks that every component is finite.
    pub fn validate(&self) -> Result<(), ThetaError> {
        for (component, value) in [
            ("c_k", self.c_k),
            ("c_d", self.c_d),
            ("k_p", self.k_p),
            ("k_d", self.k_d),
        ] {
            if !value.is_finite() {
                return Err(ThetaError::NotFinite { component, value });
            }
            if value.abs() > MAX_THETA {
                return Err(ThetaError::BeyondUsable { component, value });
            }
        }
        Ok(())
    }

    /// Θ as the learner's vector [c_k, c_d, k_p, k_d] (the order of Table I and of every
    /// `[f64; 4]` in `learn`).
    pub fn to_array(self) -> [f64; 4] {
        [self.c_k, self.c_d, self.k_p, self.k_d]
    }

    /// Θ from the learner's vector [c_k, c_d, k_p, k_d].
    pub fn from_array(a: [f64; 4]) -> Self {
        Self {
            c_k: a[0],
            c_d: a[1],
            k_p: a[2],
            k_d: a[3],
        }
    }

    /// The products that enter the dynamics: [c_k k_p, c_k k_d, c_d k_p, c_d k_d].
    pub fn effective(&self) -> [f64; 4] {
        [
            self.c_k * self.k_p,
            self.c_k * self.k_d,
            self.c_d * self.k_p,
            self.c_d * self.k_d,
        ]
    }
}

/// The largest |component| of a Θ read from a file or a configuration: with k_p = 10⁶ per rad
/// a milliradian of strap deflection would already ask for 10³ of coupling, far beyond any
/// motor; such a value is a typo or a hostile file, refused before the run rather than left
/// to the torque limits.
pub const MAX_THETA: f64 = 1e6;

impl From<[f64; 4]> for Theta {
    fn from(a: [f64; 4]) -> Self {
        Theta::from_array(a)
    }
}

impl From<Theta> for [f64; 4] {
    fn from(t: Theta) -> Self {
        t.to_array()
    }
}

/// The interaction I of eq (6) from the pilot's (θ_h, θ̇_h) and the exoskeleton's (θ_e, θ̇_e)
/// angle and velocity.
pub fn interaction(th: &Theta, theta_h: f64, dtheta_h: f64, theta_e: f64, dtheta_e: f64) -> f64 {
    th.k_p * (theta_h - theta_e) + th.k_d * (dtheta_h - dtheta_e)
}

/// The DMP's extra inputs from I and İ: (e_y, e_z) = (c_k I, c_d İ), added at velocity level
/// (eq 8) and acceleration level (eq 7).
pub fn coupling(th: &Theta, i: f64, di: f64) -> (f64, f64) {
    (th.c_k * i, th.c_d * di)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq6_weighs_the_angle_and_velocity_errors_and_eqs7_8_scale_i_and_its_rate() {
        let th = Theta {
            c_k: 2.0,
            c_d: 0.5,
            k_p: 40.0,
            k_d: 3.0,
        };
        // θ_h − θ_e = 0.1, θ̇_h − θ̇_e = −0.2: I = 40·0.1 + 3·(−0.2) = 3.4.
        let i = interaction(&th, 0.6, 0.3, 0.5, 0.5);
        assert!((i - 3.4).abs() < 1e-12, "{i}");
        assert_eq!(coupling(&th, 3.4, -8.0), (6.8, -4.0));
        assert_eq!(th.effective(), [80.0, 6.0, 20.0, 1.5]);
    }
}
