//! The motion hierarchy of one joint: what trajectory the exoskeleton should follow.
//!
//! Three kinds, one interface ([`Motion`]):
//! - **DMP-HIL** (the paper's baseline, Sec. III-A2): the DMP of eqs (1)–(5) predicts the
//!   pilot's trajectory; after every completed gait cycle it is refitted from the *measured*
//!   pilot trajectory of that cycle (recursive least squares, [`crate::dmp::Rls`]) and τ is set
//!   to that cycle's period. It adapts only after a full cycle.
//! - **CCP** (eqs 6–8): the same DMP plus the impedance model of the interaction,
//!   I = k_p(θ_h − θ_e) + k_d(θ̇_h − θ̇_e) (6), coupled at acceleration level, τż = … + c_d İ (7),
//!   and velocity level, τẏ = z + f(x) + c_k I (8), so the prediction is corrected *within* the
//!   cycle. Θ = [c_k, c_d, k_p, k_d]. The DMP is refitted after every cycle as in DMP-HIL.
//! - **feedback**: the exoskeleton follows the filtered inclinometer signal directly, with no
//!   primitive. The honest baseline that shows what a primitive adds.
//!
//! θ_h, θ̇_h are the measured pilot angle and velocity (inclinometer, with its lag and noise —
//! the paper's sensors), θ_e, θ̇_e the encoder's. İ and θ̇_h are estimated by first-order filtered
//! differentiation ("dirty derivative", time constant `derivative_filter_s`).
//!
//! The per-tick [`Motion::step`] does not allocate: the cycle buffer is allocated up front with
//! room for `max_cycle_s` of samples (a longer cycle keeps only its first part and says so).
//! The refit at a heel strike runs in the tick that sees the heel strike: the cycle's spline is
//! eliminated sample by sample as the ticks come, so the heel strike only back-substitutes and
//! passes once over the fit grid (about 80,000 instructions at 25 kernels with AVX2, 100,000
//! with NEON on AArch64, bit-identical to the plain refit; docs/performance.md, "The worst
//! tick and the heel-strike refit"); the new primitive's transition is computed by its first
//! step, the tick after.

use super::ccp;
pub use super::ccp::{Theta, MAX_THETA};
use crate::dmp::{Dmp, DmpError, Integrator, Rls};
use crate::numeric::spline::SplineBuilder;
use crate::phase::{OscillatorParams, PhaseClock, PhaseSource};

/// β₁ of eq (11), Table II.
pub const BETA1: f64 = 1000.0;
/// β₂ of eq (11), Table II.
pub const BETA2: f64 = 500.0;

/// The immediate cost of eq (11), r = β₁(θ_e − θ_h)² + β₂(θ̇_e − θ̇_h)², from the sensors the
/// paper names: the encoder (θ_e, θ̇_e) and the inclinometer (θ_h, and θ̇_h estimated from it).
/// The encoder values are the motion hierarchy's reference ones ([`Reference::theta_e_ref`]):
/// as measured in the paper's form, lagged like the inclinometer with lag-matched coupling, so
/// that the cost compares like with like too.
pub fn immediate_cost(m: &Measurement, out: &Reference) -> f64 {
    let e = out.theta_e_ref - m.theta_h;
    let de = out.dtheta_e_ref - out.dtheta_h;
    BETA1 * e * e + BETA2 * de * de
}

/// Which motion hierarchy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// DMP refitted after every cycle.
    Dmp,
    /// DMP with the coupling of eqs (6)–(8).
    Ccp(Theta),
    /// Follow the filtered inclinometer.
    Feedback,
}

/// Settings shared by every kind.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionParams {
    /// Control period, s.
    pub dt_s: f64,
    /// Time constant of the filtered derivatives, s.
    pub derivative_filter_s: f64,
    /// RLS forgetting factor per cycle (small: the last cycle dominates).
    pub refit_forgetting: f64,
    /// Longest cycle the buffer holds, s.
    pub max_cycle_s: f64,
    /// Shortest cycle that is refitted, s (shorter ones are treated as spurious heel strikes).
    pub min_cycle_s: f64,
    /// The coupling of eq (6) compares the lagging inclinometer with the current encoder (0, the
    /// paper's), or, when > 0, with the encoder passed through a first-order lag of this time
    /// constant — the controller's estimate of the inclinometer's lag ("compare like with like").
    pub coupling_lag_s: f64,
}

impl Default for MotionParams {
    fn default() -> Self {
        Self {
            dt_s: 0.001,
            derivative_filter_s: 0.01,
            refit_forgetting: 0.1,
            max_cycle_s: 4.0,
            min_cycle_s: 0.3,
            coupling_lag_s: 0.0,
        }
    }
}

/// What the motion hierarchy knows each tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// Encoder angle θ_e, rad.
    pub theta_e: f64,
    /// Encoder velocity θ̇_e, rad/s.
    pub dtheta_e: f64,
    /// Inclinometer pilot angle θ_h, rad.
    pub theta_h: f64,
}

/// The motion hierarchy's output for the low-level controller.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    /// Desired angle y, rad.
    pub y: f64,
    /// Desired velocity ẏ, rad/s.
    pub dy: f64,
    /// Desired acceleration ÿ, rad/s².
    pub ddy: f64,
    /// Phase x of the primitive (0 for feedback).
    pub phase: f64,
    /// Coupling term I of eq (6) (0 unless CCP).
    pub coupling: f64,
    /// Estimated pilot velocity θ̇_h, rad/s.
    pub dtheta_h: f64,
    /// The encoder angle the coupling and the cost compare with θ_h: as measured, or lagged
    /// like the inclinometer (`coupling_lag_s` > 0), rad.
    pub theta_e_ref: f64,
    /// Its velocity, rad/s.
    pub dtheta_e_ref: f64,
}

/// First-order filtered differentiator.
#[derive(Debug, Clone, Copy)]
struct Derivative {
    a: f64,
    prev: Option<f64>,
    value: f64,
}

impl Derivative {
    fn new(dt: f64, tau: f64) -> Self {
        Self {
            a: if tau > 0.0 { dt / (tau + dt) } else { 1.0 },
            prev: None,
            value: 0.0,
        }
    }

    fn update(&mut self, x: f64, dt: f64) -> f64 {
        if let Some(p) = self.prev {
            self.value += self.a * ((x - p) / dt - self.value);
        }
        self.prev = Some(x);
        self.value
    }
}

/// One joint's motion hierarchy.
#[derive(Debug, Clone)]
pub struct Motion {
    kind: Kind,
    params: MotionParams,
    integrator: Integrator,
    /// The primitive of the next cycle is assembled here at a heel strike, then swapped in.
    spare: Dmp,
    rls: Rls,
    /// The cycle's samples (t, θ_h), their spline eliminated as they come: the refit at the
    /// heel strike only back-substitutes (docs/performance.md).
    cycle: SplineBuilder,
    t_in_cycle: f64,
    truncated_cycles: u32,
    refits: u32,
    dtheta_h: Derivative,
    di: Derivative,
    filtered_h: Option<f64>,
    last: Reference,
    started: bool,
    lagged: Option<(f64, f64)>,
    /// With `phase: "oscillator"`: the clock that sets the primitive's rate (`phase`).
    clock: Option<PhaseClock>,
    /// The angle the oscillator follows this tick (the leg's hip), when the controller gives one.
    phase_signal: Option<f64>,
}

impl Motion {
    /// A motion hierarchy starting from `model`.
    pub fn new(kind: Kind, model: Dmp, params: MotionParams) -> Result<Self, DmpError> {
        let mut rls = Rls::new(
            model.params(),
            model.kernels().clone(),
            params.refit_forgetting,
        )?;
        let cap = (params.max_cycle_s / params.dt_s).ceil() as usize + 2;
        rls.reserve(cap);
        Ok(Self {
            kind,
            params,
            spare: model.clone(),
            integrator: Integrator::new(model, params.dt_s)?,
            rls,
            cycle: SplineBuilder::with_capacity(cap),
            t_in_cycle: 0.0,
            truncated_cycles: 0,
            refits: 0,
            dtheta_h: Derivative::new(params.dt_s, params.derivative_filter_s),
            di: Derivative::new(params.dt_s, params.derivative_filter_s),
            filtered_h: None,
            last: Reference::default(),
            started: false,
            lagged: None,
            clock: None,
            phase_signal: None,
        })
    }

    /// The same motion with its phase from `source`: with the oscillator, an adaptive
    /// oscillator started at the primitive's period sets the rate of the primitive's clock
    /// (`phase::PhaseClock`); heel strikes still end the cycle. Feedback has no phase.
    pub fn with_phase_source(
        mut self,
        source: PhaseSource,
    ) -> Result<Self, crate::phase::oscillator::OscillatorError> {
        self.clock = match (source, self.kind) {
            (PhaseSource::HeelStrike, _) | (_, Kind::Feedback) => None,
            (PhaseSource::Oscillator, _) => Some(PhaseClock::new(&OscillatorParams::gait(
                self.integrator.dmp().period_s(),
            ))?),
        };
        Ok(self)
    }

    /// Whether an oscillator sets the phase (then [`Motion::set_phase_signal`] is read).
    pub fn uses_oscillator(&self) -> bool {
        self.clock.is_some()
    }

    /// The angle the oscillator follows in the next [`Motion::step`], rad (the leg's hip
    /// inclinometer; without it, the joint's own θ_h).
    pub fn set_phase_signal(&mut self, theta: f64) {
        self.phase_signal = Some(theta);
    }

    /// The oscillator's clock, if the phase comes from one.
    pub fn phase_clock(&self) -> Option<&PhaseClock> {
        self.clock.as_ref()
    }

    /// Steps the oscillator (if any) and returns the primitive's clock rate (1 without one).
    fn clock_rate(&mut self, m: &Measurement) -> f64 {
        let Some(clock) = &mut self.clock else {
            return 1.0;
        };
        let theta = self.phase_signal.unwrap_or(m.theta_h);
        let st = self.integrator.state();
        clock.step(
            theta,
            self.params.dt_s,
            st.t_s,
            self.integrator.dmp().period_s(),
        )
    }

    /// The primitive's next state: the heel-strike clock (the paper's), or warped by `rate`.
    fn advance(&mut self, rate: f64, e_y: f64, e_z: f64) -> crate::dmp::State {
        if self.clock.is_none() {
            return self.integrator.step_coupled(e_y, e_z);
        }
        let mut s = self.integrator.step_warped(rate, e_y, e_z);
        // The primitive's own time runs at `rate`: in real time its velocity is rate × its own.
        s.dy *= rate;
        s.ddy *= rate * rate;
        s
    }

    /// The kind.
    pub fn kind(&self) -> Kind {
        self.kind
    }

    /// Replaces Θ (between cycles, by a learner); ignored unless CCP.
    pub fn set_theta(&mut self, theta: Theta) {
        if let Kind::Ccp(_) = self.kind {
            self.kind = Kind::Ccp(theta);
        }
    }

    /// Cycles that were longer than the buffer (only their start was refitted).
    pub fn truncated_cycles(&self) -> u32 {
        self.truncated_cycles
    }

    /// Refits done so far.
    pub fn refits(&self) -> u32 {
        self.refits
    }

    /// The current primitive.
    pub fn dmp(&self) -> &Dmp {
        self.integrator.dmp()
    }

    /// One control tick. Allocation-free.
    pub fn step(&mut self, m: &Measurement) -> Reference {
        let dt = self.params.dt_s;
        let dth = self.dtheta_h.update(m.theta_h, dt);
        if self.cycle.len() < self.cycle.capacity() {
            self.cycle.push(self.t_in_cycle, m.theta_h);
        }
        self.t_in_cycle += dt;
        let (te, dte) = self.lagged_encoder(m);
        let out = match self.kind {
            Kind::Feedback => {
                let y = m.theta_h;
                self.filtered_h = Some(y);
                Reference {
                    y,
                    dy: dth,
                    ddy: 0.0,
                    phase: 0.0,
                    coupling: 0.0,
                    dtheta_h: dth,
                    theta_e_ref: te,
                    dtheta_e_ref: dte,
                }
            }
            Kind::Dmp => {
                let rate = self.clock_rate(m);
                let s = if !self.started {
                    self.integrator.state()
                } else if self.clock.is_some() {
                    self.advance(rate, 0.0, 0.0)
                } else {
                    self.integrator.step()
                };
                Reference {
                    y: s.y,
                    dy: s.dy,
                    ddy: s.ddy,
                    phase: s.phase,
                    coupling: 0.0,
                    dtheta_h: dth,
                    theta_e_ref: te,
                    dtheta_e_ref: dte,
                }
            }
            Kind::Ccp(th) => {
                let i = ccp::interaction(&th, m.theta_h, dth, te, dte);
                let di = self.di.update(i, dt);
                let rate = self.clock_rate(m);
                let s = if self.started {
                    let (e_y, e_z) = ccp::coupling(&th, i, di);
                    self.advance(rate, e_y, e_z)
                } else {
                    self.integrator.state()
                };
                Reference {
                    y: s.y,
                    dy: s.dy,
                    ddy: s.ddy,
                    phase: s.phase,
                    coupling: i,
                    dtheta_h: dth,
                    theta_e_ref: te,
                    dtheta_e_ref: dte,
                }
            }
        };
        self.started = true;
        self.last = out;
        out
    }

    /// The encoder as the coupling sees it: as measured (the paper's), or through the same
    /// first-order lag as the inclinometer (`coupling_lag_s` > 0).
    fn lagged_encoder(&mut self, m: &Measurement) -> (f64, f64) {
        let tau = self.params.coupling_lag_s;
        if tau <= 0.0 {
            return (m.theta_e, m.dtheta_e);
        }
        let a = 1.0 - (-self.params.dt_s / tau).exp();
        let (t, d) = match self.lagged {
            None => (m.theta_e, m.dtheta_e),
            Some((t, d)) => (t + a * (m.theta_e - t), d + a * (m.dtheta_e - d)),
        };
        self.lagged = Some((t, d));
        (t, d)
    }

    /// A heel strike of this joint's leg: the cycle that just ended is refitted (DMP and CCP),
    /// τ follows its period, and the primitive restarts from the current desired angle.
    pub fn heel_strike(&mut self) -> Result<(), DmpError> {
        let period = self.t_in_cycle;
        let full = self.cycle.len() < self.cycle.capacity();
        if !full {
            self.truncated_cycles += 1;
        }
        // The new cycle starts where the pilot is now (the last measured angle) and aims at
        // where the last cycle ended: the fitted demonstration starts and ends there too.
        let here = self.cycle.last_y().unwrap_or(self.last.y);
        let refit = !matches!(self.kind, Kind::Feedback)
            && period >= self.params.min_cycle_s
            && self.cycle.len() >= self.rls_min_samples();
        // The next primitive is built in `spare` and swapped in: no allocation in the tick.
        if refit {
            self.rls.update_built(&mut self.cycle)?;
            if self.rls.write_into(&mut self.spare)? {
                let tau = self.spare.period_s();
                self.spare.set_start_goal_period(here, here, tau)?;
                self.integrator.swap_dmp(&mut self.spare);
                self.refits += 1;
            }
        } else if !matches!(self.kind, Kind::Feedback) {
            let g = self.integrator.dmp().goal_rad();
            self.spare.copy_from(self.integrator.dmp());
            let tau = self.spare.period_s();
            self.spare.set_start_goal_period(here, g, tau)?;
            self.integrator.swap_dmp(&mut self.spare);
        }
        self.cycle.clear();
        self.t_in_cycle = 0.0;
        self.started = false;
        if let Some(c) = &mut self.clock {
            c.heel_strike();
        }
        Ok(())
    }

    fn rls_min_samples(&self) -> usize {
        self.integrator.dmp().kernels().len().max(4)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dmp::{fit, DmpParams, FitOptions, Kernels, Solver};

    fn model(amp: f64, period: f64) -> Dmp {
        let t: Vec<f64> = (0..=100).map(|i| period * i as f64 / 100.0).collect();
        let y: Vec<f64> = t
            .iter()
            .map(|t| amp * (1.0 - (std::f64::consts::TAU * t / period).cos()) / 2.0)
            .collect();
        let opts = FitOptions {
            params: DmpParams::default(),
            kernels: Kernels::paper(25, 2.0).unwrap(),
            solver: Solver::Ls,
        };
        fit(&opts, &t, &y).unwrap()
    }

    fn pilot(amp: f64, period: f64, t: f64) -> f64 {
        amp * (1.0 - (std::f64::consts::TAU * t / period).cos()) / 2.0
    }

    /// Runs `cycles` cycles of a pilot (amp, period) against a motion started from a model of
    /// (1.0, 1.0); the exo follows y exactly (ideal low level). Returns max |θ_h − y| per cycle.
    fn run(kind: Kind, amp: f64, period: f64, cycles: usize) -> Vec<f64> {
        let mut m = Motion::new(kind, model(1.0, 1.0), MotionParams::default()).unwrap();
        follow(&mut m, amp, &vec![period; cycles])
    }

    /// Per cycle of `periods` (amplitude 1.0), max |θ_h − y| of a DMP-HIL started from a
    /// model of (1.0, 1.0), with the phase from `source`; the exo follows y exactly.
    fn walk(source: PhaseSource, periods: &[f64]) -> Vec<f64> {
        let mut m = Motion::new(Kind::Dmp, model(1.0, 1.0), MotionParams::default())
            .unwrap()
            .with_phase_source(source)
            .unwrap();
        follow(&mut m, 1.0, periods)
    }

    /// Walks `m` through one cycle of a pilot (amp, period) per entry of `periods`, the exo
    /// following y exactly, with a heel strike after each; max |θ_h − y| per cycle.
    fn follow(m: &mut Motion, amp: f64, periods: &[f64]) -> Vec<f64> {
        let dt = MotionParams::default().dt_s;
        let (mut y, mut dy) = (0.0, 0.0);
        let mut errs = Vec::new();
        for &period in periods {
            let mut worst = 0.0f64;
            for k in 0..(period / dt).round() as usize {
                let th = pilot(amp, period, k as f64 * dt);
                let out = m.step(&Measurement {
                    theta_e: y,
                    dtheta_e: dy,
                    theta_h: th,
                });
                worst = worst.max((th - out.y).abs());
                (y, dy) = (out.y, out.dy);
            }
            errs.push(worst);
            m.heel_strike().unwrap();
        }
        errs
    }

    /// A change from 1.0 s to 0.75 s cycles: with heel-strike timing the first fast cycle
    /// runs on the old τ; the oscillator's clock speeds the primitive up within the cycle, so
    /// its error there is smaller (measured: 0.38 against 0.63 rad). Before the change the two
    /// agree closely (the oscillator is locked, its rate 1).
    #[test]
    fn the_oscillator_clock_follows_a_speed_change_within_the_cycle() {
        let periods = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.75, 0.75, 0.75];
        let hs = walk(PhaseSource::HeelStrike, &periods);
        let osc = walk(PhaseSource::Oscillator, &periods);
        assert!((osc[5] - hs[5]).abs() < 0.02, "steady: {osc:?} vs {hs:?}");
        assert!(osc[6] < 0.8 * hs[6], "change cycle: {osc:?} vs {hs:?}");
    }

    #[test]
    fn dmp_hil_adapts_after_one_cycle() {
        let e = run(Kind::Dmp, 1.3, 0.8, 3);
        assert!(e[0] > 0.2, "the first cycle follows the old model: {e:?}");
        assert!(e[1] < 0.2 * e[0], "refitted after one cycle: {e:?}");
        assert!(e[2] < 0.02, "{e:?}");
    }

    #[test]
    fn ccp_corrects_within_the_cycle() {
        let dmp = run(Kind::Dmp, 1.3, 0.8, 1)[0];
        let th = Theta {
            c_k: 1.0,
            c_d: 0.0,
            k_p: 20.0,
            k_d: 0.0,
        };
        let ccp = run(Kind::Ccp(th), 1.3, 0.8, 1)[0];
        assert!(ccp < 0.5 * dmp, "ccp {ccp} vs dmp {dmp}");
    }

    #[test]
    fn zero_theta_is_the_dmp() {
        let a = run(Kind::Dmp, 1.3, 0.8, 2);
        let b = run(Kind::Ccp(Theta::default()), 1.3, 0.8, 2);
        assert_eq!(a, b);
    }

    #[test]
    fn feedback_follows_the_measurement() {
        let e = run(Kind::Feedback, 1.3, 0.8, 1);
        assert_eq!(e[0], 0.0);
    }

    /// Eqs (6)–(8) with all four components of Θ non-zero, against a case derived by hand.
    ///
    /// A primitive with no forcing (zero weights) at its goal g, an encoder at rest (θ_e = 0,
    /// θ̇_e = 0) and a pilot moving at constant speed a (θ_h = a t): then θ̇_h = a and eq (6)
    /// gives a ramp I(t) = k_d a + k_p a t, İ = s = k_p a. Eqs (7)–(8),
    /// τż = α(β(g − y) − z) + c_d İ and τẏ = z + c_k I, have for this input the particular
    /// solution y = p + q t (the transient of the critically damped system decays as
    /// e^{−αt/2τ}): from the t-terms q = c_k s / β, and from the constant terms
    ///
    /// ```text
    /// y(t) = g + c_k I(t)/β − τ c_k s/β² + (τ c_k + c_d) s/(αβ),   ẏ = c_k s/β.
    /// ```
    ///
    /// Each tick holds I of the measurement that ends its step (zero-order hold), so the
    /// integrator sees I(t + Δt/2) on average, and the output ẏ adds the held I(t) to that
    /// state: ẏ = c_k s/β − c_k s Δt/(2τ). The derivatives are unfiltered
    /// (`derivative_filter_s` 0: finite differences, exact on a ramp). A sign error in any of
    /// the four terms moves y by more than 1e-3 rad; the tolerance, 1e-7 rad, is the hold's
    /// second-order error at Δt = 0.1 ms (measured: below 2e-8).
    #[test]
    fn the_coupling_with_all_four_theta_components_matches_the_hand_derived_ramp_response() {
        let th = Theta {
            c_k: 0.8,
            c_d: 0.05,
            k_p: 30.0,
            k_d: 2.0,
        };
        let (g, tau, a, dt) = (0.1, 0.25, 0.2, 1e-4);
        let dmp = Dmp::new(
            DmpParams::default(),
            Kernels::paper(5, 2.0).unwrap(),
            vec![0.0; 5],
            g,
            g,
            tau,
        )
        .unwrap();
        let params = MotionParams {
            dt_s: dt,
            derivative_filter_s: 0.0,
            ..MotionParams::default()
        };
        let run = |kind: Kind| {
            let mut m = Motion::new(kind, dmp.clone(), params).unwrap();
            let ticks = 40_000;
            let mut out = Reference::default();
            for k in 0..=ticks {
                out = m.step(&Measurement {
                    theta_e: 0.0,
                    dtheta_e: 0.0,
                    theta_h: a * k as f64 * dt,
                });
            }
            // The first tick only reads the state: after tick k the primitive is at k Δt.
            (out, ticks as f64 * dt)
        };
        let (out, t) = run(Kind::Ccp(th));
        let p = DmpParams::default();
        let (alpha, beta) = (p.alpha_z, p.beta_z);
        let s = th.k_p * a;
        let i_held = th.k_d * a + s * (t + dt / 2.0);
        let y = g + th.c_k * i_held / beta - tau * th.c_k * s / (beta * beta)
            + (tau * th.c_k + th.c_d) * s / (alpha * beta);
        assert!((out.y - y).abs() < 1e-7, "y {} vs {y}", out.y);
        // ẏ = (z + c_k I)/τ with the state's z (of I(t + Δt/2)) and the held I(t).
        let dy = th.c_k * s / beta - th.c_k * s * dt / (2.0 * tau);
        assert!((out.dy - dy).abs() < 1e-7, "dy {} vs {dy}", out.dy);
        // The logged coupling is eq (6) of the last measurement.
        assert!((out.coupling - (th.k_d * a + s * t)).abs() < 1e-9);
        // Each component matters at this tolerance: flipping one's sign moves y by > 1e-3.
        for flip in 0..4 {
            let mut v = [th.c_k, th.c_d, th.k_p, th.k_d];
            v[flip] = -v[flip];
            let other = Theta {
                c_k: v[0],
                c_d: v[1],
                k_p: v[2],
                k_d: v[3],
            };
            let (o, _) = run(Kind::Ccp(other));
            assert!((o.y - y).abs() > 1e-3, "Θ[{flip}] flipped: y {}", o.y);
        }
        // Without coupling the primitive stays at its goal.
        let (d, _) = run(Kind::Dmp);
        assert!((d.y - g).abs() < 1e-12 && d.dy.abs() < 1e-12);
    }
}
