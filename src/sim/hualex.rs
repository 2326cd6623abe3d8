//! The 4-joint HUALEX-like exoskeleton (Sec. III-B, Fig. 7): per leg a thigh–shank chain with
//! an active hip and knee, sagittal plane, coupled rigid-body dynamics, and two strap cuffs (at
//! the thigh and the shank) through which the pilot's leg pulls it.
//!
//! # Model
//! Each leg hangs from a hip point fixed to the backpack frame (the trunk is held upright and
//! still, as on a treadmill test stand; ground contact is not modelled — a documented limit:
//! the experiments compare how well the exoskeleton *follows* the pilot, which the swing of a
//! leg in the air exercises fully). With absolute segment angles θ₁ (thigh) and θ₂ (shank) from
//! the downward vertical, hip flexion is q_h = θ₁ and knee flexion q_k = θ₁ − θ₂:
//!
//! ```text
//! [a  b cos(θ₁−θ₂)] [θ̈₁]   [ b sin(θ₁−θ₂) θ̇₂² + (m₁c₁ + m₂L₁) g sin θ₁]   [Q₁]
//! [b cos(θ₁−θ₂)  d] [θ̈₂] + [−b sin(θ₁−θ₂) θ̇₁² + m₂c₂ g sin θ₂          ] = [Q₂]
//! a = I₁ + m₁c₁² + m₂L₁²,  b = m₂L₁c₂,  d = I₂ + m₂c₂²
//! ```
//!
//! The hip motor torque τ_h acts on θ₁; the knee motor torque τ_k on q_k (Q₁ += τ_k, Q₂ −= τ_k);
//! friction likewise. Each cuff is a translational spring-damper between the attachment point
//! on the exoskeleton segment and the same point on the pilot's segment, F = K Δp + D Δṗ, applied
//! through the point's Jacobian. The *interaction torque* of a joint is the cuffs' generalised
//! force on that joint coordinate (hip: on q_h, knee: on q_k), the analogue of the knee
//! platform's strap torque.
//!
//! # Values and sources
//! The exoskeleton's links take the pilot's segment lengths (HUALEX adjusts to its pilot;
//! Winter's 0.245 H and 0.246 H). Link masses are ours: thigh link 3.0 kg (with the knee motor at
//! its distal end: centre of mass at 0.55 L, radius of gyration 0.30 L), shank link 2.0 kg (centre
//! of mass 0.40 L, radius of gyration 0.30 L). Friction 0.8 N·m·s/rad viscous and 0.4 N·m Coulomb
//! at each joint; torque limits 100 N·m (hip) and 80 N·m (knee). Cuffs at 0.6 L of the thigh and
//! 0.5 L of the shank from the proximal joint; their stiffness and damping belong to the pilot
//! ([`PilotBody`]). The pilot's own segment masses and inertias (Winter's fractions,
//! [`PilotBody::thigh`]) do not enter: the pilot's motion is imposed, as in the paper's set-up.

use super::pilot::{PilotBody, PilotSample};
use crate::invalid::InvalidValue;

/// Standard gravity, m/s².
pub const G: f64 = 9.80665;

/// Exoskeleton leg parameters (SI units in the names); lengths come from the pilot.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HualexParams {
    /// Thigh link mass, kg.
    pub thigh_mass_kg: f64,
    /// Thigh link centre of mass, fraction of its length from the hip.
    pub thigh_com_frac: f64,
    /// Thigh link radius of gyration about its centre of mass, fraction of its length.
    pub thigh_gyration_frac: f64,
    /// Shank link mass, kg.
    pub shank_mass_kg: f64,
    /// Shank link centre of mass, fraction of its length from the knee.
    pub shank_com_frac: f64,
    /// Shank link radius of gyration, fraction of its length.
    pub shank_gyration_frac: f64,
    /// Viscous friction of each joint, N·m·s/rad.
    pub viscous_nms_per_rad: f64,
    /// Coulomb friction of each joint, N·m.
    pub coulomb_nm: f64,
    /// Hip motor torque limit, N·m.
    pub hip_torque_limit_nm: f64,
    /// Knee motor torque limit, N·m.
    pub knee_torque_limit_nm: f64,
    /// Thigh cuff position, fraction of the thigh from the hip.
    pub thigh_cuff_frac: f64,
    /// Shank cuff position, fraction of the shank from the knee.
    pub shank_cuff_frac: f64,
}

impl Default for HualexParams {
    fn default() -> Self {
        Self {
            thigh_mass_kg: 3.0,
            thigh_com_frac: 0.55,
            thigh_gyration_frac: 0.30,
            shank_mass_kg: 2.0,
            shank_com_frac: 0.40,
            shank_gyration_frac: 0.30,
            viscous_nms_per_rad: 0.8,
            coulomb_nm: 0.4,
            hip_torque_limit_nm: 100.0,
            knee_torque_limit_nm: 80.0,
            thigh_cuff_frac: 0.6,
            shank_cuff_frac: 0.5,
        }
    }
}

impl HualexParams {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        let positive = [
            ("thigh_mass_kg", self.thigh_mass_kg),
            ("shank_mass_kg", self.shank_mass_kg),
            ("thigh_com_frac", self.thigh_com_frac),
            ("shank_com_frac", self.shank_com_frac),
            ("thigh_gyration_frac", self.thigh_gyration_frac),
            ("shank_gyration_frac", self.shank_gyration_frac),
            ("hip_torque_limit_nm", self.hip_torque_limit_nm),
            ("knee_torque_limit_nm", self.knee_torque_limit_nm),
            ("thigh_cuff_frac", self.thigh_cuff_frac),
            ("shank_cuff_frac", self.shank_cuff_frac),
        ];
        for (n, v) in positive {
            InvalidValue::positive(format_args!("hualex.{n}"), v)?;
        }
        for (n, v) in [
            ("viscous_nms_per_rad", self.viscous_nms_per_rad),
            ("coulomb_nm", self.coulomb_nm),
        ] {
            InvalidValue::non_negative(format_args!("hualex.{n}"), v)?;
        }
        Ok(())
    }
}

/// The constants of one leg's equations, derived once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    l1: f64,
    a: f64,
    b: f64,
    d: f64,
    g1: f64,
    g2: f64,
    cuff1: f64,
    cuff2: f64,
    k: f64,
    c: f64,
    viscous: f64,
    coulomb: f64,
}

/// Velocity scale of the smoothed Coulomb friction, rad/s.
const COULOMB_SCALE: f64 = 0.01;

impl Leg {
    /// The leg of `params` sized for `pilot`.
    pub fn new(params: &HualexParams, pilot: &PilotBody) -> Self {
        let (l1, l2) = (pilot.thigh_m(), pilot.shank_m());
        let (m1, m2) = (params.thigh_mass_kg, params.shank_mass_kg);
        let (c1, c2) = (params.thigh_com_frac * l1, params.shank_com_frac * l2);
        let i1 = m1 * (params.thigh_gyration_frac * l1).powi(2);
        let i2 = m2 * (params.shank_gyration_frac * l2).powi(2);
        Self {
            l1,
            a: i1 + m1 * c1 * c1 + m2 * l1 * l1,
            b: m2 * l1 * c2,
            d: i2 + m2 * c2 * c2,
            g1: (m1 * c1 + m2 * l1) * G,
            g2: m2 * c2 * G,
            cuff1: params.thigh_cuff_frac * l1,
            cuff2: params.shank_cuff_frac * l2,
            k: pilot.cuff_stiffness_n_per_m,
            c: pilot.cuff_damping_ns_per_m,
            viscous: params.viscous_nms_per_rad,
            coulomb: params.coulomb_nm,
        }
    }

    /// Nominal inertia about the hip with the knee straight and about the knee, kg·m² (for the
    /// low level's defaults).
    pub fn nominal_inertia(&self) -> (f64, f64) {
        (self.a + self.d + 2.0 * self.b, self.d)
    }

    /// Gravity torques at the hip (leg straight) and knee scales, N·m: (m₁c₁ + m₂L₁)g + m₂c₂g, m₂c₂g.
    pub fn nominal_gravity(&self) -> (f64, f64) {
        (self.g1 + self.g2, self.g2)
    }

    /// Cuff positions and velocities for absolute angles and rates `x` = [θ₁, θ₂, θ̇₁, θ̇₂].
    fn cuff_points(&self, x: &[f64; 4]) -> CuffPoints {
        let (s1, c1, s2, c2) = (x[0].sin(), x[0].cos(), x[1].sin(), x[1].cos());
        CuffPoints {
            p1: (self.cuff1 * s1, -self.cuff1 * c1),
            v1: (self.cuff1 * c1 * x[2], self.cuff1 * s1 * x[2]),
            p2: (
                self.l1 * s1 + self.cuff2 * s2,
                -self.l1 * c1 - self.cuff2 * c2,
            ),
            v2: (
                self.l1 * c1 * x[2] + self.cuff2 * c2 * x[3],
                self.l1 * s1 * x[2] + self.cuff2 * s2 * x[3],
            ),
            sin_cos: [s1, c1, s2, c2],
        }
    }

    /// Generalised cuff forces (Q₁, Q₂) on the absolute angles, between the exo's cuff points
    /// `e` and the pilot's `h`.
    fn cuff_forces(&self, e: &CuffPoints, h: &CuffPoints) -> (f64, f64) {
        let f1 = (
            self.k * (h.p1.0 - e.p1.0) + self.c * (h.v1.0 - e.v1.0),
            self.k * (h.p1.1 - e.p1.1) + self.c * (h.v1.1 - e.v1.1),
        );
        let f2 = (
            self.k * (h.p2.0 - e.p2.0) + self.c * (h.v2.0 - e.v2.0),
            self.k * (h.p2.1 - e.p2.1) + self.c * (h.v2.1 - e.v2.1),
        );
        let [s1, c1, s2, c2] = e.sin_cos;
        // Jacobians: ∂p1/∂θ₁ = cuff1 (cos θ₁, sin θ₁); ∂p2/∂θ₁ = L₁ (cos θ₁, sin θ₁); ∂p2/∂θ₂ = cuff2 (cos θ₂, sin θ₂).
        let q1 = self.cuff1 * (c1 * f1.0 + s1 * f1.1) + self.l1 * (c1 * f2.0 + s1 * f2.1);
        let q2 = self.cuff2 * (c2 * f2.0 + s2 * f2.1);
        (q1, q2)
    }

    fn friction(&self, w: f64) -> f64 {
        -self.viscous * w - self.coulomb * (w / COULOMB_SCALE).tanh()
    }

    /// The parts of an exo state's accelerations that depend on the state alone: its cuff
    /// points and sin, cos of θ₁ − θ₂ (each trigonometric function evaluated once per state).
    fn state_terms(&self, s: &[f64; 4]) -> StateTerms {
        let (th1, th2) = (s[0], s[1]);
        StateTerms {
            cuffs: self.cuff_points(s),
            sin_cos_d: ((th1 - th2).sin(), (th1 - th2).cos()),
        }
    }

    /// Angular accelerations of the absolute angles, for exo state `s` (its terms `e`, from
    /// [`Leg::state_terms`]) and the pilot's cuff points `h` (computed once per RK4 stage time
    /// by the caller).
    fn accel(&self, s: &[f64; 4], e: &StateTerms, tau: (f64, f64), h: &CuffPoints) -> (f64, f64) {
        let (w1, w2) = (s[2], s[3]);
        let (cq1, cq2) = self.cuff_forces(&e.cuffs, h);
        let fh = self.friction(w1);
        let fk = self.friction(w1 - w2);
        let q1 = tau.0 + tau.1 + fh + fk + cq1;
        let q2 = -tau.1 - fk + cq2;
        let (sd, cd) = e.sin_cos_d;
        let [sin1, _, sin2, _] = e.cuffs.sin_cos;
        let r1 = q1 - self.b * sd * w2 * w2 - self.g1 * sin1;
        let r2 = q2 + self.b * sd * w1 * w1 - self.g2 * sin2;
        let m12 = self.b * cd;
        let det = self.a * self.d - m12 * m12;
        (
            (self.d * r1 - m12 * r2) / det,
            (self.a * r2 - m12 * r1) / det,
        )
    }

    /// Kinetic plus potential energy of the exoskeleton leg, J.
    pub fn energy(&self, s: &[f64; 4]) -> f64 {
        let (th1, th2, w1, w2) = (s[0], s[1], s[2], s[3]);
        let t =
            0.5 * self.a * w1 * w1 + 0.5 * self.d * w2 * w2 + self.b * (th1 - th2).cos() * w1 * w2;
        t - self.g1 * th1.cos() - self.g2 * th2.cos()
    }

    /// Interaction torques on (hip, knee) joint coordinates.
    pub fn interaction(&self, s: &[f64; 4], h: &[f64; 4]) -> (f64, f64) {
        let (q1, q2) = self.cuff_forces(&self.cuff_points(s), &self.cuff_points(h));
        (q1 + q2, -q2)
    }
}

/// Thigh and shank cuff positions and velocities of one leg (exo or pilot), with the sines and
/// cosines [sin θ₁, cos θ₁, sin θ₂, cos θ₂] they came from: computed once per state so that an
/// RK4 stage evaluates each trigonometric function once.
#[derive(Debug, Clone, Copy, Default)]
struct CuffPoints {
    p1: (f64, f64),
    v1: (f64, f64),
    p2: (f64, f64),
    v2: (f64, f64),
    sin_cos: [f64; 4],
}

/// What [`Leg::accel`] needs of an exo state besides its rates: its cuff points and
/// (sin, cos) of θ₁ − θ₂.
#[derive(Debug, Clone, Copy, Default)]
struct StateTerms {
    cuffs: CuffPoints,
    sin_cos_d: (f64, f64),
}

/// A value derived from a 4-vector (a leg's absolute angles and rates), kept with the bits of
/// the vector it came from: asked again for the same bits, it is the same value without
/// recomputing it (the derivation is a pure function of the vector), asked for other bits, it is
/// recomputed. Comparing bits, not values, keeps −0.0 and NaN exact.
#[derive(Debug, Clone, Copy, Default)]
struct Memo<T> {
    key: Option<[u64; 4]>,
    value: T,
}

fn bits(x: &[f64; 4]) -> [u64; 4] {
    x.map(f64::to_bits)
}

impl<T: Copy> Memo<T> {
    /// The value kept for `x`, if the last one stored was for `x`.
    fn get(&self, x: &[f64; 4]) -> Option<T> {
        (self.key == Some(bits(x))).then_some(self.value)
    }

    fn put(&mut self, x: &[f64; 4], value: T) {
        *self = Self {
            key: Some(bits(x)),
            value,
        };
    }
}

/// Converts joint angles (hip flexion, knee flexion) and rates to absolute segment angles.
pub fn absolute(q_h: f64, q_k: f64, dq_h: f64, dq_k: f64) -> [f64; 4] {
    [q_h, q_h - q_k, dq_h, dq_h - dq_k]
}

/// The pilot's absolute leg state `leg` (0 left, 1 right) in `p`.
fn pilot_leg(p: &PilotSample, leg: usize) -> [f64; 4] {
    absolute(
        p.angle[2 * leg],
        p.angle[2 * leg + 1],
        p.velocity[2 * leg],
        p.velocity[2 * leg + 1],
    )
}

/// Both legs of the exoskeleton. Joint order: left_hip, left_knee, right_hip, right_knee.
///
/// A step evaluates the pilot's cuff points at its three RK4 times and the exo's state terms
/// at its end; the plant keeps the last of each per leg (`Memo`), so that the next step's
/// start (the same pilot instant, the same exo state) and [`HualexPlant::interaction`] at the
/// step's end reuse them instead of evaluating their sines and cosines again: the same values,
/// bit for bit, as evaluating them anew (a unit test compares with a plant that never reuses).
#[derive(Debug, Clone, Copy)]
pub struct HualexPlant {
    /// Parameters.
    pub params: HualexParams,
    /// The leg constants (both legs alike).
    pub leg: Leg,
    /// Per leg: [θ₁, θ₂, θ̇₁, θ̇₂].
    pub state: [[f64; 4]; 2],
    /// Per leg: the pilot's cuff points last evaluated (keyed by its absolute leg state).
    pilot_cuffs: [Memo<CuffPoints>; 2],
    /// Per leg: the exo's state terms last evaluated (keyed by its state).
    exo_terms: [Memo<StateTerms>; 2],
}

/// Plants are equal when their parameters and states are: what they keep for reuse is not
/// part of their state.
impl PartialEq for HualexPlant {
    fn eq(&self, other: &Self) -> bool {
        self.params == other.params && self.leg == other.leg && self.state == other.state
    }
}

impl HualexPlant {
    /// Both legs at rest at the pilot's initial posture `p`.
    pub fn new(params: HualexParams, pilot: &PilotBody, p: &PilotSample) -> Self {
        let leg = Leg::new(&params, pilot);
        let st = |i: usize| absolute(p.angle[2 * i], p.angle[2 * i + 1], 0.0, 0.0);
        Self {
            params,
            leg,
            state: [st(0), st(1)],
            pilot_cuffs: [Memo::default(); 2],
            exo_terms: [Memo::default(); 2],
        }
    }

    /// Joint angle and velocity of joint `j` (0–3).
    pub fn joint(&self, j: usize) -> (f64, f64) {
        let s = &self.state[j / 2];
        if j.is_multiple_of(2) {
            (s[0], s[2])
        } else {
            (s[0] - s[1], s[2] - s[3])
        }
    }

    /// RK4 step of `dt` from `t` with motor torques (saturated); `pilot(t)` gives the pilot.
    /// Returns the torques applied.
    pub fn step(
        &mut self,
        t: f64,
        dt: f64,
        torque: [f64; 4],
        pilot: impl Fn(f64) -> PilotSample,
    ) -> [f64; 4] {
        let p = [pilot(t), pilot(t + dt / 2.0), pilot(t + dt)];
        self.step_sampled(dt, torque, [&p[0], &p[1], &p[2]])
    }

    /// The pilot's cuff points of leg state `x`, reused when `x` is the last one evaluated.
    fn pilot_cuffs(&self, leg: usize, x: &[f64; 4]) -> CuffPoints {
        self.pilot_cuffs[leg]
            .get(x)
            .unwrap_or_else(|| self.leg.cuff_points(x))
    }

    /// The exo's state terms of leg state `s`, reused when `s` is the last one evaluated.
    fn exo_terms(&self, leg: usize, s: &[f64; 4]) -> StateTerms {
        self.exo_terms[leg]
            .get(s)
            .unwrap_or_else(|| self.leg.state_terms(s))
    }

    /// [`HualexPlant::step`] with the pilot already sampled at the RK4 stage times t, t + Δt/2
    /// and t + Δt (`pilot`), so that a caller that also samples the pilot at t + Δt for its
    /// sensors evaluates each instant once.
    pub fn step_sampled(
        &mut self,
        dt: f64,
        torque: [f64; 4],
        pilot: [&PilotSample; 3],
    ) -> [f64; 4] {
        let sat = |v: f64, lim: f64| if v.is_nan() { 0.0 } else { v.clamp(-lim, lim) };
        let (lh, lk) = (
            self.params.hip_torque_limit_nm,
            self.params.knee_torque_limit_nm,
        );
        let u = [
            sat(torque[0], lh),
            sat(torque[1], lk),
            sat(torque[2], lh),
            sat(torque[3], lk),
        ];
        let (half, sixth) = (dt / 2.0, dt / 6.0);
        for leg in 0..2 {
            let end = pilot_leg(pilot[2], leg);
            let h0 = self.pilot_cuffs(leg, &pilot_leg(pilot[0], leg));
            let hm = self.leg.cuff_points(&pilot_leg(pilot[1], leg));
            let h1 = self.leg.cuff_points(&end);
            let tau = (u[2 * leg], u[2 * leg + 1]);
            let f = |s: &[f64; 4], e: &StateTerms, hh: &CuffPoints| {
                let (a1, a2) = self.leg.accel(s, e, tau, hh);
                [s[2], s[3], a1, a2]
            };
            let g = |s: &[f64; 4], hh: &CuffPoints| f(s, &self.leg.state_terms(s), hh);
            let s = self.state[leg];
            let add = |a: &[f64; 4], k: &[f64; 4], c: f64| {
                [
                    a[0] + c * k[0],
                    a[1] + c * k[1],
                    a[2] + c * k[2],
                    a[3] + c * k[3],
                ]
            };
            let k1 = f(&s, &self.exo_terms(leg, &s), &h0);
            let k2 = g(&add(&s, &k1, half), &hm);
            let k3 = g(&add(&s, &k2, half), &hm);
            let k4 = g(&add(&s, &k3, dt), &h1);
            let mut next = s;
            for i in 0..4 {
                next[i] += sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            self.state[leg] = next;
            self.pilot_cuffs[leg].put(&end, h1);
            let terms = self.leg.state_terms(&next);
            self.exo_terms[leg].put(&next, terms);
        }
        u
    }

    /// Interaction torque on each joint for the pilot's motion `p`, N·m.
    pub fn interaction(&self, p: &PilotSample) -> [f64; 4] {
        let mut out = [0.0; 4];
        for leg in 0..2 {
            let s = &self.state[leg];
            let e = self.exo_terms(leg, s).cuffs;
            let h = self.pilot_cuffs(leg, &pilot_leg(p, leg));
            let (q1, q2) = self.leg.cuff_forces(&e, &h);
            out[2 * leg] = q1 + q2;
            out[2 * leg + 1] = -q2;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pilot() -> PilotBody {
        PilotBody::parse("B").unwrap()
    }

    fn frictionless() -> HualexParams {
        HualexParams {
            viscous_nms_per_rad: 0.0,
            coulomb_nm: 0.0,
            ..HualexParams::default()
        }
    }

    #[test]
    fn reusing_the_last_evaluations_changes_no_bit() {
        use crate::sim::pilot::{Layout, Pilot, Protocol};
        let body = pilot();
        let protocol = Protocol::parse("walk:free*2", 7, body.leg_length_m()).unwrap();
        let walker = Pilot::new(protocol, Layout::TwoLegs).unwrap();
        let start = walker.sample(0.0);
        let mut reusing = HualexPlant::new(HualexParams::default(), &body, &start);
        let mut fresh = reusing;
        let dt = 2e-3;
        let mut reused = 0;
        for k in 0..1500 {
            let t = k as f64 * dt;
            let p = [
                walker.sample(t),
                walker.sample(t + dt / 2.0),
                walker.sample(t + dt),
            ];
            // A torque that depends on the state, as a controller's does.
            let (q, w) = reusing.joint(k % 4);
            let torque = [
                30.0 * q - 2.0 * w,
                -20.0 * w,
                5.0 * q,
                90.0 * (t * 3.0).sin(),
            ];
            // The fresh plant forgets what it kept before every step and every interaction.
            fresh.pilot_cuffs = [Memo::default(); 2];
            fresh.exo_terms = [Memo::default(); 2];
            reused += usize::from(reusing.pilot_cuffs[0].get(&pilot_leg(&p[0], 0)).is_some());
            let a = reusing.step_sampled(dt, torque, [&p[0], &p[1], &p[2]]);
            let b = fresh.step_sampled(dt, torque, [&p[0], &p[1], &p[2]]);
            fresh.pilot_cuffs = [Memo::default(); 2];
            fresh.exo_terms = [Memo::default(); 2];
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
            assert_eq!(
                reusing.state.map(|s| bits(&s)),
                fresh.state.map(|s| bits(&s)),
                "step {k}"
            );
            assert_eq!(
                reusing.interaction(&p[2]).map(f64::to_bits),
                fresh.interaction(&p[2]).map(f64::to_bits),
                "step {k}"
            );
            // And the pub interaction of one leg, which never reuses, agrees too.
            let (hip, knee) = fresh.leg.interaction(&fresh.state[1], &pilot_leg(&p[2], 1));
            assert_eq!(
                [hip.to_bits(), knee.to_bits()],
                [
                    reusing.interaction(&p[2])[2].to_bits(),
                    reusing.interaction(&p[2])[3].to_bits()
                ]
            );
        }
        assert!(
            reused > 1000,
            "the start of a step reused the last end {reused} times"
        );
        // A state set from outside is evaluated anew, not taken from what was kept.
        let mut moved = reusing;
        moved.state[0][0] += 0.1;
        let mut moved_fresh = moved;
        moved_fresh.pilot_cuffs = [Memo::default(); 2];
        moved_fresh.exo_terms = [Memo::default(); 2];
        assert_eq!(
            moved.interaction(&start).map(f64::to_bits),
            moved_fresh.interaction(&start).map(f64::to_bits)
        );
        assert_ne!(moved.interaction(&start), reusing.interaction(&start));
    }

    #[test]
    fn an_unactuated_leg_without_cuffs_conserves_energy() {
        let body = PilotBody {
            cuff_stiffness_n_per_m: 0.0,
            cuff_damping_ns_per_m: 0.0,
            ..pilot()
        };
        let mut p = HualexPlant::new(frictionless(), &body, &PilotSample::default());
        p.state[0] = [0.8, -0.3, 0.0, 1.0];
        let e0 = p.leg.energy(&p.state[0]);
        for k in 0..5000 {
            p.step(k as f64 * 1e-3, 1e-3, [0.0; 4], |_| PilotSample::default());
        }
        let e = p.leg.energy(&p.state[0]);
        assert!(
            ((e - e0) / e0.abs()).abs() < 1e-6,
            "drift {} of {e0}",
            e - e0
        );
        assert_eq!(p.state[1], [0.0; 4], "the other leg stays at rest");
    }

    #[test]
    fn cuffs_without_stiffness_transmit_nothing() {
        let body = PilotBody {
            cuff_stiffness_n_per_m: 0.0,
            cuff_damping_ns_per_m: 0.0,
            ..pilot()
        };
        let p = HualexPlant::new(HualexParams::default(), &body, &PilotSample::default());
        let s = PilotSample {
            angle: [0.5, 0.8, -0.2, 0.1],
            ..PilotSample::default()
        };
        assert_eq!(p.interaction(&s), [0.0; 4]);
    }

    #[test]
    fn interaction_matches_a_small_angle_hand_computation() {
        // Straight leg, pilot knee flexed by ε: only the shank cuff moves, backwards by cuff2·ε,
        // so the cuff force is K·cuff2·ε backwards. On the knee it acts with lever cuff2, on
        // the hip with lever L₁ + cuff2 (and the opposite sign).
        let body = pilot();
        let p = HualexPlant::new(HualexParams::default(), &body, &PilotSample::default());
        let eps = 1e-6;
        let mut s = PilotSample::default();
        s.angle[1] = eps;
        let t = p.interaction(&s);
        let cuff2 = 0.5 * body.shank_m();
        let want_knee = body.cuff_stiffness_n_per_m * cuff2 * cuff2 * eps;
        assert!(
            (t[1] - want_knee).abs() < 1e-6 * want_knee,
            "{} vs {want_knee}",
            t[1]
        );
        // Hip: the shank cuff's force (pointing back, −K cuff2 ε) times the lever L₁ + cuff2.
        let want_hip = -body.cuff_stiffness_n_per_m * cuff2 * eps * (body.thigh_m() + cuff2);
        assert!(
            (t[0] - want_hip).abs() < 1e-6 * want_hip.abs(),
            "{} vs {want_hip}",
            t[0]
        );
    }

    #[test]
    fn cuffs_pull_the_exo_to_a_still_pilot() {
        let body = pilot();
        let s = PilotSample {
            angle: [0.3, 0.4, 0.3, 0.4],
            ..PilotSample::default()
        };
        let mut p = HualexPlant::new(HualexParams::default(), &body, &PilotSample::default());
        for k in 0..20_000 {
            p.step(k as f64 * 1e-3, 1e-3, [0.0; 4], |_| s);
        }
        // Gravity sags the exo below the pilot, but it follows: within a few degrees.
        for j in 0..4 {
            let (q, _) = p.joint(j);
            assert!(
                (q - s.angle[j]).abs() < 0.15,
                "joint {j}: {q} vs {}",
                s.angle[j]
            );
        }
    }
}
