//! Time stepping of the primitive, eqs (1), (2) and (5).
//!
//! For a given phase the transformation system is *linear* in s = (y, z):
//!
//! ```text
//! ṡ = A s + u/τ,   A = [[0, 1/τ], [−α_z β_z/τ, −α_z/τ]],   u = (f(x) + e_y, α_z β_z g + e_z)
//! ```
//!
//! where e_y, e_z are extra inputs that the coupled primitive (eqs 7–8) adds at velocity and
//! acceleration level (zero for a plain DMP). We discretise it exactly with a first-order hold on
//! the forcing term (f varies linearly across the step, since f at the end of the step is known
//! from the exactly propagated phase) and a zero-order hold on e_y, e_z (a measurement arrives
//! once per tick):
//!
//! ```text
//! s_{k+1} = Φ s_k + Γ₁ u_k + Γ₂ (u_{k+1} − u_k),   x_{k+1} = x_k e^{−α_x Δt/τ}
//! ```
//!
//! with Φ, Γ₁, Γ₂ read off the exponential of the augmented matrix
//! [[AΔt, Δt/τ·I, 0], [0, 0, I], [0, 0, 0]] (Franklin, Powell & Workman, *Digital Control of
//! Dynamic Systems*, §6.3). The scheme is unconditionally stable (Φ has the continuous system's
//! eigenvalues mapped inside the unit circle) and second-order accurate in the variation of f,
//! with one kernel evaluation per step. The matrices are computed once per (Δt, τ) pair, so a
//! fixed-rate step does no allocation, no matrix exponential and no division, only a handful of
//! multiply–adds and the activations of the kernels near the phase ([`super::kernels`]); after
//! the forcing term has faded out (below) no kernel is evaluated at all.
//!
//! **After the cycle** (t > τ) the forcing term fades out linearly over [`FADE_OF_TAU`]·τ and is
//! zero from then on, so the primitive settles at its goal like the point attractor it is.
//! The paper is silent here, and it matters: with α_x = 2 the phase is still e⁻² ≈ 0.135 at
//! t = τ, beyond the last kernel the normalised mixture is the last weight, so f = x·w_N keeps
//! pushing at velocity level for several more tenths of a second. When a pilot's cycle lasts
//! longer than the previous one (a change to slower walking), the reference then drifted far
//! past the demonstration (measured on the exoskeleton: the knee reference at 100° while the
//! pilot was at 5°), and the jump back at the heel strike drove the knee past its 20 rad/s
//! limit.

use super::{positive, Dmp, DmpError};

/// After t = τ the forcing fades to zero over this fraction of τ.
pub const FADE_OF_TAU: f64 = 0.2;

/// The factor on the forcing term at time `t` of a primitive of period `tau`.
fn gate(t: f64, tau: f64) -> f64 {
    if t <= tau {
        1.0
    } else {
        (1.0 - (t - tau) / (FADE_OF_TAU * tau)).max(0.0)
    }
}
use nalgebra::SMatrix;

/// The primitive's output at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Time since the start of the primitive, s.
    pub t_s: f64,
    /// Phase x.
    pub phase: f64,
    /// Position y, rad.
    pub y: f64,
    /// Velocity ẏ, rad/s.
    pub dy: f64,
    /// Acceleration ÿ, rad/s² (from the zero-order-held extra inputs: their change is not seen).
    pub ddy: f64,
    /// The internal state z of eq (1), rad.
    pub z: f64,
}

/// The discrete transition for one (Δt, τ) pair.
#[derive(Debug, Clone, Copy)]
struct Transition {
    dt: f64,
    tau: f64,
    phi: [[f64; 2]; 2],
    gamma1: [[f64; 2]; 2],
    gamma2: [[f64; 2]; 2],
    decay: f64,
    /// 1/τ, α_x/τ and α_z β_z g (the constant input of eq 1), so that a step divides by nothing.
    inv_tau: f64,
    alpha_x_per_tau: f64,
    goal_input: f64,
}

impl Transition {
    /// Out of line: a step calls it only when Δt or τ changed.
    #[inline(never)]
    fn new(dmp: &Dmp, dt: f64) -> Self {
        let p = dmp.params();
        let tau = dmp.period_s();
        let mut m = SMatrix::<f64, 6, 6>::zeros();
        m[(0, 1)] = dt / tau;
        m[(1, 0)] = -p.alpha_z * p.beta_z * dt / tau;
        m[(1, 1)] = -p.alpha_z * dt / tau;
        m[(0, 2)] = dt / tau;
        m[(1, 3)] = dt / tau;
        m[(2, 4)] = 1.0;
        m[(3, 5)] = 1.0;
        let e = m.exp();
        let block = |c: usize| [[e[(0, c)], e[(0, c + 1)]], [e[(1, c)], e[(1, c + 1)]]];
        Self {
            dt,
            tau,
            phi: block(0),
            gamma1: block(2),
            gamma2: block(4),
            decay: (-p.alpha_x * dt / tau).exp(),
            inv_tau: 1.0 / tau,
            alpha_x_per_tau: p.alpha_x / tau,
            goal_input: p.alpha_z * p.beta_z * dmp.goal_rad(),
        }
    }
}

impl Transition {
    /// The transition of `dmp` at this one's Δt with only the scalars that
    /// [`Integrator::state`] reads brought up to date; the 6×6 matrix exponential is left to
    /// the first step, which recomputes the whole transition because τ is marked unknown
    /// (NaN, unequal to every period). A heel strike's swap then does not pay for it in its
    /// tick (docs/performance.md, "The worst tick"): the tick after it only reads the state,
    /// and the one after that steps with exactly the transition `new` gives.
    fn deferred(&self, dmp: &Dmp) -> Self {
        let p = dmp.params();
        let tau = dmp.period_s();
        Self {
            tau: f64::NAN,
            decay: (-p.alpha_x * self.dt / tau).exp(),
            inv_tau: 1.0 / tau,
            alpha_x_per_tau: p.alpha_x / tau,
            goal_input: p.alpha_z * p.beta_z * dmp.goal_rad(),
            ..*self
        }
    }
}

fn mul(m: &[[f64; 2]; 2], v: [f64; 2]) -> [f64; 2] {
    [
        m[0][0] * v[0] + m[0][1] * v[1],
        m[1][0] * v[0] + m[1][1] * v[1],
    ]
}

/// Integrates one primitive forward in time from its start state.
#[derive(Debug, Clone)]
pub struct Integrator {
    dmp: Dmp,
    tr: Transition,
    t: f64,
    x: f64,
    y: f64,
    z: f64,
    f: f64,
    df: f64,
    extra: [f64; 2],
    /// The Δt it was made with (a warped step changes the transition's).
    nominal_dt: f64,
}

impl Integrator {
    /// An integrator at the primitive's start state, stepping by `dt_s` by default.
    pub fn new(dmp: Dmp, dt_s: f64) -> Result<Self, DmpError> {
        positive("time step", dt_s)?;
        let tr = Transition::new(&dmp, dt_s);
        let mut it = Self {
            dmp,
            tr,
            t: 0.0,
            x: 1.0,
            y: 0.0,
            z: 0.0,
            f: 0.0,
            df: 0.0,
            extra: [0.0; 2],
            nominal_dt: dt_s,
        };
        it.reset();
        Ok(it)
    }

    /// Back to the start state: t = 0, x = 1, y = y₀, z = 0.
    pub fn reset(&mut self) {
        self.t = 0.0;
        self.x = 1.0;
        self.y = self.dmp.start_rad();
        self.z = 0.0;
        self.extra = [0.0; 2];
        (self.f, self.df) = self.dmp.forcing(self.x);
    }

    /// The primitive being integrated.
    pub fn dmp(&self) -> &Dmp {
        &self.dmp
    }

    /// Exchanges the primitive with `other` and restarts from the new one's start state, at
    /// the same Δt (a refit at a heel strike): no allocation; the new transition's 6×6 matrix
    /// exponential is computed by the next step, not here.
    pub fn swap_dmp(&mut self, other: &mut Dmp) {
        std::mem::swap(&mut self.dmp, other);
        self.tr = self.tr.deferred(&self.dmp);
        self.reset();
    }

    /// The current output.
    pub fn state(&self) -> State {
        let p = self.dmp.params();
        let inv_tau = self.tr.inv_tau;
        let dz = (p.alpha_z * (p.beta_z * (self.dmp.goal_rad() - self.y) - self.z) + self.extra[1])
            * inv_tau;
        let dx = -self.tr.alpha_x_per_tau * self.x;
        State {
            t_s: self.t,
            phase: self.x,
            y: self.y,
            dy: (self.z + self.f + self.extra[0]) * inv_tau,
            ddy: (dz + self.df * dx) * inv_tau,
            z: self.z,
        }
    }

    /// One step of the nominal Δt of a plain DMP.
    pub fn step(&mut self) -> State {
        self.advance(self.tr.dt, 0.0, 0.0)
    }

    /// One step of the nominal Δt with extra inputs e_y (added to eq 2's right-hand side) and
    /// e_z (added to eq 1's), held over the step.
    pub fn step_coupled(&mut self, extra_y: f64, extra_z: f64) -> State {
        self.advance(self.tr.dt, extra_y, extra_z)
    }

    /// One tick of the nominal Δt in which the primitive's own time advances by `rate`·Δt
    /// (a time-warped step: τ is effectively τ/rate for the tick), with extra inputs held over
    /// it. A continuous phase estimate sets the rate (`phase`); the discretisation is
    /// recomputed when the rate changes, so a caller holds it between changes. At rate 1 this
    /// is [`Integrator::step_coupled`].
    pub fn step_warped(&mut self, rate: f64, extra_y: f64, extra_z: f64) -> State {
        let dt = if rate == 1.0 {
            self.nominal_dt
        } else {
            self.nominal_dt * rate
        };
        self.advance(dt, extra_y, extra_z)
    }

    /// One step of an arbitrary `dt_s` > 0 (recomputes the discretisation when Δt or τ changed
    /// since the last step; that allocates nothing but costs a 6×6 matrix exponential).
    pub fn step_by(&mut self, dt_s: f64) -> State {
        self.advance(dt_s, 0.0, 0.0)
    }

    /// One step of `dt` with the extra inputs `ey`, `ez`: on x86-64 with AVX2 the whole step
    /// compiled for AVX2 ([`Integrator::advance_avx2`]), so that the forcing term's kernels are
    /// inlined into it rather than called (the same operations, so the same bits: no FMA).
    #[inline]
    fn advance(&mut self, dt: f64, ey: f64, ez: f64) -> State {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, the only requirement of `advance_avx2`.
            return unsafe { self.advance_avx2(dt, ey, ez) };
        }
        self.advance_baseline(dt, ey, ez)
    }

    /// [`Integrator::advance`] without AVX2 (NEON on AArch64, the portable code elsewhere). Out
    /// of line, so that the AVX2 path of `advance` saves no registers for this one.
    #[inline(never)]
    fn advance_baseline(&mut self, dt: f64, ey: f64, ez: f64) -> State {
        self.advance_with(dt, ey, ez, |dmp, x| dmp.forcing(x))
    }

    /// [`Integrator::advance`] compiled for AVX2, with `Kernels::forcing`'s AVX2 build inlined.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn advance_avx2(&mut self, dt: f64, ey: f64, ez: f64) -> State {
        // Both closures are written here so that they are compiled for AVX2 too (a closure
        // has the target features of the function it is written in): otherwise the
        // intrinsics of `window_sums` would be calls.
        self.advance_with(dt, ey, ez, |dmp, x| {
            dmp.kernels().forcing_with(dmp.weights(), x, |c, h, w, x| {
                // SAFETY: the caller guarantees AVX2, and this function is compiled with it.
                unsafe { super::kernels::avx2::window_sums(c, h, w, x) }
            })
        })
    }

    /// The body of [`Integrator::advance`], with `forcing` for [`Dmp::forcing`] (or its AVX2
    /// build): inlined into each.
    #[inline(always)]
    fn advance_with(
        &mut self,
        dt: f64,
        ey: f64,
        ez: f64,
        forcing: impl Fn(&Dmp, f64) -> (f64, f64),
    ) -> State {
        if dt != self.tr.dt || self.dmp.period_s() != self.tr.tau {
            self.tr = Transition::new(&self.dmp, dt);
        }
        let u0 = [self.f + ey, self.tr.goal_input + ez];
        let x1 = self.x * self.tr.decay;
        let g1 = gate(self.t + dt, self.dmp.period_s());
        // After the fade the forcing term is zero: no kernel need be evaluated.
        let (f1, df1) = if g1 > 0.0 {
            let (f1, df1) = forcing(&self.dmp, x1);
            (f1 * g1, df1 * g1)
        } else {
            (0.0, 0.0)
        };
        let du = [f1 - self.f, 0.0];
        let a = mul(&self.tr.phi, [self.y, self.z]);
        let b = mul(&self.tr.gamma1, u0);
        let c = mul(&self.tr.gamma2, du);
        self.y = a[0] + b[0] + c[0];
        self.z = a[1] + b[1] + c[1];
        self.x = x1;
        (self.f, self.df) = (f1, df1);
        self.t += dt;
        self.extra = [ey, ez];
        self.state()
    }

    /// Integrates to each of the increasing `times_s` (measured from the start state, which is
    /// restored first) with sub-steps no longer than `max_dt_s`, returning the state at each.
    pub fn sample_at(&mut self, times_s: &[f64], max_dt_s: f64) -> Vec<State> {
        self.reset();
        let mut out = Vec::with_capacity(times_s.len());
        for &target in times_s {
            let span = target - self.t;
            if span > 0.0 {
                let n = (span / max_dt_s - 1e-9).ceil().max(1.0) as usize;
                let mut h = span / n as f64;
                // Reuse the cached discretisation when the sub-step differs from it only by
                // rounding (the time is set exactly at each target below).
                if (h - self.tr.dt).abs() <= 1e-9 * h {
                    h = self.tr.dt;
                }
                for _ in 0..n {
                    self.advance(h, 0.0, 0.0);
                }
                self.t = target;
            }
            out.push(self.state());
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dmp::{DmpParams, Kernels};

    fn dmp(weights: Vec<f64>, y0: f64, g: f64, tau: f64) -> Dmp {
        let n = weights.len();
        Dmp::new(
            DmpParams::default(),
            Kernels::paper(n, 2.0).unwrap(),
            weights,
            y0,
            g,
            tau,
        )
        .unwrap()
    }

    /// Reference: RK4 on (x, y, z) with a very small step.
    fn rk4(d: &Dmp, t_end: f64, n: usize) -> (f64, f64) {
        let p = d.params();
        let tau = d.period_s();
        let rhs = |s: [f64; 3]| {
            let (f, _) = d.forcing(s[0]);
            [
                -p.alpha_x * s[0] / tau,
                (s[2] + f) / tau,
                p.alpha_z * (p.beta_z * (d.goal_rad() - s[1]) - s[2]) / tau,
            ]
        };
        let h = t_end / n as f64;
        let mut s = [1.0, d.start_rad(), 0.0];
        let add =
            |a: [f64; 3], b: [f64; 3], k: f64| [a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2]];
        for _ in 0..n {
            let k1 = rhs(s);
            let k2 = rhs(add(s, k1, h / 2.0));
            let k3 = rhs(add(s, k2, h / 2.0));
            let k4 = rhs(add(s, k3, h));
            for i in 0..3 {
                s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        (s[1], s[2])
    }

    fn wavy(n: usize) -> Vec<f64> {
        (0..n).map(|i| 2.0 * (i as f64 * 0.9).sin()).collect()
    }

    /// The step compiled for AVX2 (what `step` runs on such a CPU) must give the bits of the
    /// baseline build, or a session would depend on the CPU it ran on: plain, coupled and
    /// warped steps through and past a cycle, at three kernel counts.
    #[test]
    fn every_build_of_the_step_gives_the_same_bits() {
        for n in [10, 25, 50] {
            let w: Vec<f64> = (0..n).map(|i| 40.0 * (i as f64 * 0.7).sin()).collect();
            let d = dmp(w, 0.1, 0.3, 1.1);
            let mut a = Integrator::new(d.clone(), 0.001).unwrap();
            let mut b = Integrator::new(d, 0.001).unwrap();
            for k in 0..1500 {
                let (ey, ez) = (
                    0.01 * (k as f64 * 0.01).sin(),
                    0.2 * (k as f64 * 0.013).cos(),
                );
                // A plain or coupled step keeps the last step's Δt (a warped one's, every
                // other time).
                let dt = b.tr.dt;
                let rate = if k % 6 == 2 { 1.05 } else { 1.0 };
                let (sa, sb) = match k % 3 {
                    0 => (a.step(), b.advance_baseline(dt, 0.0, 0.0)),
                    1 => (a.step_coupled(ey, ez), b.advance_baseline(dt, ey, ez)),
                    _ => (
                        a.step_warped(rate, ey, ez),
                        b.advance_baseline(0.001 * rate, ey, ez),
                    ),
                };
                let bits = |s: State| [s.t_s, s.phase, s.y, s.dy, s.ddy, s.z].map(f64::to_bits);
                assert_eq!(bits(sa), bits(sb), "N = {n}, step {k}");
            }
        }
    }

    #[test]
    fn a_swapped_primitive_runs_bit_identically_to_a_fresh_integrator() {
        // The swap defers the new transition's matrix exponential to the next step.
        let bits = |s: State| [s.t_s, s.phase, s.y, s.dy, s.ddy, s.z].map(f64::to_bits);
        let (old, new) = (dmp(wavy(25), 0.1, 0.3, 1.3), dmp(wavy(25), 0.2, 0.4, 1.07));
        let mut swapped = Integrator::new(old, 0.001).unwrap();
        for _ in 0..700 {
            swapped.step();
        }
        swapped.swap_dmp(&mut new.clone());
        let mut fresh = Integrator::new(new, 0.001).unwrap();
        assert_eq!(bits(swapped.state()), bits(fresh.state()));
        for k in 0..1200 {
            let (a, b) = if k % 3 == 0 {
                (
                    swapped.step_coupled(0.01, -0.2),
                    fresh.step_coupled(0.01, -0.2),
                )
            } else {
                (swapped.step(), fresh.step())
            };
            assert_eq!(bits(a), bits(b), "step {k}");
        }
    }

    #[test]
    fn canonical_system_decays_exponentially() {
        let mut it = Integrator::new(dmp(vec![0.0; 5], 0.0, 0.0, 1.1), 0.001).unwrap();
        for _ in 0..1100 {
            it.step();
        }
        let s = it.state();
        assert!((s.t_s - 1.1).abs() < 1e-9);
        assert!(
            (s.phase - (-2.0f64).exp()).abs() < 1e-12,
            "x(τ) = {}",
            s.phase
        );
    }

    #[test]
    fn matches_a_fine_rk4_reference_at_1khz_and_100hz() {
        let d = dmp(wavy(25), 0.3, 0.1, 1.1);
        let (y_ref, z_ref) = rk4(&d, 1.1, 110_000);
        for (dt, tol) in [(0.001, 2e-6), (0.01, 2e-4)] {
            let mut it = Integrator::new(d.clone(), dt).unwrap();
            let n = (1.1 / dt).round() as usize;
            for _ in 0..n {
                it.step();
            }
            let s = it.state();
            assert!((s.y - y_ref).abs() < tol, "dt {dt}: y {} vs {y_ref}", s.y);
            assert!(
                (s.z - z_ref).abs() < tol * 10.0,
                "dt {dt}: z {} vs {z_ref}",
                s.z
            );
        }
    }

    #[test]
    fn converges_to_the_goal_without_forcing() {
        let mut it = Integrator::new(dmp(vec![0.0; 3], 1.0, -0.5, 1.0), 0.01).unwrap();
        for _ in 0..1500 {
            it.step();
        }
        let s = it.state();
        assert!((s.y + 0.5).abs() < 1e-6 && s.dy.abs() < 1e-5, "{s:?}");
    }

    #[test]
    fn is_stable_at_large_steps() {
        // dt = 5τ: explicit schemes blow up; the exact discretisation does not.
        let mut it = Integrator::new(dmp(wavy(10), 1.0, 0.0, 0.2), 1.0).unwrap();
        for _ in 0..20 {
            it.step();
        }
        assert!(it.state().y.abs() < 1e-6);
    }

    #[test]
    fn doubling_tau_doubles_the_duration() {
        let d1 = dmp(wavy(25), 0.2, 0.4, 1.0);
        let d2 = d1.clone().with_period(2.0).unwrap();
        let a = Integrator::new(d1, 0.001)
            .unwrap()
            .sample_at(&[0.25, 0.5, 1.0], 0.001);
        let b = Integrator::new(d2, 0.001)
            .unwrap()
            .sample_at(&[0.5, 1.0, 2.0], 0.001);
        for (p, q) in a.iter().zip(&b) {
            assert!((p.y - q.y).abs() < 1e-6, "{} vs {}", p.y, q.y);
            assert!((p.dy - 2.0 * q.dy).abs() < 1e-5, "{} vs {}", p.dy, q.dy);
            assert!((p.phase - q.phase).abs() < 1e-12);
        }
    }

    #[test]
    fn velocity_and_acceleration_are_derivatives_of_the_position() {
        let d = dmp(wavy(25), 0.2, 0.4, 1.0);
        let h = 1e-4;
        let s = Integrator::new(d, h)
            .unwrap()
            .sample_at(&[0.5 - h, 0.5, 0.5 + h], h / 10.0);
        let dy = (s[2].y - s[0].y) / (2.0 * h);
        let ddy = (s[2].dy - s[0].dy) / (2.0 * h);
        assert!(
            (dy - s[1].dy).abs() < 1e-5 * dy.abs().max(1.0),
            "{dy} vs {}",
            s[1].dy
        );
        assert!(
            (ddy - s[1].ddy).abs() < 1e-4 * ddy.abs().max(1.0),
            "{ddy} vs {}",
            s[1].ddy
        );
    }

    #[test]
    fn a_constant_extra_velocity_input_shifts_the_motion() {
        // With e_y constant and f = 0 the steady state is y = g + e_y/(β_z)… (from ż = 0:
        // z = β_z (g − y); ẏ = 0: z = −e_y) → y = g + e_y/β_z.
        let mut it = Integrator::new(dmp(vec![0.0; 3], 0.0, 0.0, 1.0), 0.01).unwrap();
        for _ in 0..3000 {
            it.step_coupled(0.2, 0.0);
        }
        assert!((it.state().y - 0.2).abs() < 1e-6, "{}", it.state().y);
    }

    #[test]
    fn after_the_cycle_the_forcing_fades_and_the_primitive_settles_at_its_goal() {
        use crate::dmp::{fit, FitOptions, Kernels, Solver};
        // A knee-like cycle whose end is still moving fast: without the fade, f = x·w_N keeps
        // driving y long after t = τ.
        let t: Vec<f64> = (0..=50).map(|i| i as f64 / 50.0).collect();
        let y: Vec<f64> = t
            .iter()
            .map(|t| 0.1 + 0.5 * (std::f64::consts::TAU * t).sin().powi(2) * (1.0 - t))
            .collect();
        let opts = FitOptions {
            params: Default::default(),
            kernels: Kernels::paper(25, 2.0).unwrap(),
            solver: Solver::Ls,
        };
        let d = fit(&opts, &t, &y).unwrap();
        let goal = d.goal_rad();
        let mut it = Integrator::new(d, 0.001).unwrap();
        let mut worst: f64 = 0.0;
        for k in 1..=3000 {
            let s = it.step();
            if k > 1000 {
                worst = worst.max((s.y - goal).abs());
            }
        }
        assert!(
            gate(1.0, 1.0) == 1.0 && (gate(1.1, 1.0) - 0.5).abs() < 1e-9 && gate(1.3, 1.0) == 0.0
        );
        assert!(worst < 0.1, "{worst} rad from the goal after the cycle");
        assert!(
            (it.state().y - goal).abs() < 0.005,
            "settled: {}",
            it.state().y
        );
    }
}
