//! Replay learning (`learn-ccp --mode replay`): a whole learning run in simulation, every
//! roll-out walking the *same* recorded stretch of a pilot's walk with the same sensor noise.
//!
//! Online, each roll-out walks a different gait cycle, so its cost mostly measures the pilot
//! (the finding, and [`super::schedule`]'s comparable-roll-out weighting). Here the
//! knee platform model is driven by the pilot motion *measured* in a session — the strap
//! inclinometer, the only pilot angle a real exoskeleton has — so every roll-out of an update,
//! and every evaluation, differs only in Θ: a recorded walk of a real pilot can tune Θ before
//! the pilot wears the exoskeleton again.
//!
//! - **The recorded motion** ([`recorded_cycles`]): the measured pilot angle, cut at the
//!   recorded heel strikes into cycles, each resampled at evenly spaced phases by local means
//!   (which also average the inclinometer noise down). The inclinometer lags the pilot (a
//!   first-order lag of `sensors.inclinometer_lag_s`); at gait frequencies that is nearly a
//!   delay, so the pilot at time t is taken as the measurement at t + lag (no differentiation
//!   of a noisy signal). The simulated inclinometer then adds its own lag and noise again.
//! - **A roll-out** ([`World::rollout`]) walks the whole stretch with Θ + ε; ε is indexed by
//!   the normalised step of the running cycle (ρ steps, as online), and a step's cost is summed
//!   over the stretch's cycles (the first, before the DMP is fitted to the pilot, is a warm-up
//!   and not counted). The cost is eq (11) per step as online ([`CostSignal`]).
//! - **An iteration** ([`learn`]): K noisy roll-outs around Θ, the update of the online
//!   schedule ([`apply_update_in`], bounds included), σ decay or covariance adaptation, and
//!   one noiseless evaluation. Sensor noise is seeded once for the whole run, so evaluations are comparable and the
//!   run is deterministic. With `elites` = E > 0 the E cheapest roll-outs of earlier
//!   iterations join each update beside the K new ones, re-expressed around the current Θ
//!   (ε′ = Θ_old + ε_old − Θ): elitism, which only makes sense where costs compare (online, an
//!   elite would be a lucky cycle, so the online schedule has none). Learning stops at R < η or when the last three evaluations are
//!   within `tolerance` of the best, as online.

use super::pi2::{Rollout, N_THETA};
use super::schedule::{
    apply_update_in, explore, within_tolerance_of_best, CostSample, CostSignal, LearnParams,
    StepCosts,
};
use crate::can::protocol::Foot;
use crate::control::lowlevel::LowLevelParams;
use crate::control::primitive::{Kind, Motion, MotionParams, Theta};
use crate::control::runner::{Controller, JointSetup};
use crate::control::safety::SafetyParams;
use crate::dmp::Dmp;
use crate::sim::bus::SimBus;
use crate::sim::knee::{KneeParams, KneePlant};
use crate::sim::pilot::{Layout, Pilot, Protocol};
use crate::sim::sensors::SensorParams;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Cuts a recorded pilot angle at heel strikes into cycles for [`Protocol::recorded`]:
/// `(period, samples)` per complete cycle, `samples` values at evenly spaced phases 0..=1.
///
/// `t_s` must be increasing; `strikes_s` are the heel strikes that start cycles. The pilot at
/// time t is the measurement at t + `lag_s` (module doc); each sample is the mean of the
/// measurements within half a sample spacing of its time. Cycles without a measurement near
/// every sample (gaps, the end of the recording) are left out.
pub fn recorded_cycles(
    t_s: &[f64],
    theta: &[f64],
    strikes_s: &[f64],
    lag_s: f64,
    samples: usize,
) -> Vec<(f64, Vec<f64>)> {
    let mut out = Vec::new();
    let n = samples.max(4);
    for w in strikes_s.windows(2) {
        let (a, b) = (w[0], w[1]);
        let period = b - a;
        if !(period > 0.0) {
            continue;
        }
        let half = 0.5 * period / (n - 1) as f64;
        let mut values = Vec::with_capacity(n);
        for i in 0..n {
            let t = a + lag_s + period * i as f64 / (n - 1) as f64;
            let lo = t_s.partition_point(|&x| x < t - half);
            let hi = t_s.partition_point(|&x| x <= t + half);
            if hi <= lo {
                break;
            }
            values.push(theta[lo..hi].iter().sum::<f64>() / (hi - lo) as f64);
        }
        if values.len() == n {
            out.push((period, values));
        }
    }
    out
}

/// Everything a roll-out needs besides Θ: the knee platform, its sensors, the controller's
/// settings and the recorded walk.
#[derive(Debug, Clone)]
pub struct World {
    /// The platform model.
    pub knee: KneeParams,
    /// Its sensors.
    pub sensors: SensorParams,
    /// The motion hierarchy's settings (`dt_s` is set from `dt_ns`).
    pub motion: MotionParams,
    /// The low level.
    pub low_level: LowLevelParams,
    /// The limits.
    pub safety: SafetyParams,
    /// The knee primitive the CCP starts from.
    pub model: Dmp,
    /// The recorded walk ([`Protocol::recorded`]).
    pub protocol: Protocol,
    /// Control period, ns.
    pub dt_ns: u64,
}

/// What one roll-out cost.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// r per normalised step, summed over the stretch's cycles (warm-up excluded).
    pub cost: Vec<f64>,
    /// R = Σ r.
    pub total: f64,
    /// Mean |physical strap torque| over the counted cycles, N·m.
    pub mean_torque_nm: f64,
    /// Largest |physical strap torque| over the counted cycles, N·m.
    pub max_torque_nm: f64,
    /// The run ended in the safe state.
    pub safe_stop: bool,
}

impl World {
    /// Walks the recorded stretch with Θ + ε\[step\]; `eps` has one entry per normalised step.
    pub fn rollout(
        &self,
        theta: &[f64; N_THETA],
        eps: &[[f64; N_THETA]],
        signal: CostSignal,
        seed: u64,
    ) -> Result<Outcome, String> {
        let rho = eps.len();
        let pilot = Pilot::new(self.protocol.clone(), Layout::Knee)?;
        let duration = pilot.duration_s();
        let mut period = self.protocol.cycles[0].period_s;
        let plant = KneePlant::new(self.knee, pilot.sample(0.0).angle[0]);
        let bus = SimBus::new(plant, pilot, &self.sensors, self.dt_ns, seed);
        let mut motion = self.motion;
        motion.dt_s = self.dt_ns as f64 * 1e-9;
        let motion = Motion::new(Kind::Ccp(to_theta(theta)), self.model.clone(), motion)
            .map_err(|e| e.to_string())?;
        let setup = JointSetup {
            name: "knee".into(),
            motion,
            low_level: self.low_level,
            safety: self.safety,
            foot: Foot::Left,
        };
        let mut c = Controller::new(bus, vec![setup])?;
        let dt = self.dt_ns as f64 * 1e-9;
        let ticks = (duration / dt).round() as u64;
        let mut steps = StepCosts::new(rho);
        let mut cost = vec![0.0; rho];
        let (mut t_in_cycle, mut cycle) = (0.0, 0u32);
        let (mut sum_nm, mut max_nm, mut n) = (0.0, 0.0f64, 0u64);
        let mut safe_stop = false;
        for k in 0..ticks {
            let i = ((t_in_cycle / period * rho as f64) as usize).min(rho - 1);
            let e = &eps[i];
            c.motion_mut(0)
                .set_theta(to_theta(&std::array::from_fn(|j| theta[j] + e[j])));
            let r = c.tick(k * self.dt_ns);
            let tick = &r.joints[0];
            if tick.heel_strike {
                if cycle > 0 {
                    let step = steps.costs(signal, period);
                    cost.iter_mut().zip(step).for_each(|(a, b)| *a += b);
                }
                cycle += 1;
                if t_in_cycle > 0.0 {
                    period = t_in_cycle;
                }
                t_in_cycle = 0.0;
                steps.clear();
            }
            let i = ((t_in_cycle / period * rho as f64) as usize).min(rho - 1);
            steps.add(i, &CostSample::of(tick));
            t_in_cycle += dt;
            safe_stop |= r.safe;
            if cycle > 0 {
                let tau = c.bus().truth().strap_torque_nm[0].abs();
                sum_nm += tau;
                max_nm = max_nm.max(tau);
                n += 1;
            }
        }
        Ok(Outcome {
            total: cost.iter().sum(),
            cost,
            mean_torque_nm: if n > 0 { sum_nm / n as f64 } else { 0.0 },
            max_torque_nm: max_nm,
            safe_stop,
        })
    }
}

/// One iteration of a replay run: the Θ after its update and its noiseless evaluation
/// (iteration 0: the starting Θ, evaluated before any update).
#[derive(Debug, Clone, PartialEq)]
pub struct Iteration {
    /// Iteration number (0: the start).
    pub iteration: usize,
    /// Θ evaluated.
    pub theta: [f64; N_THETA],
    /// Its noiseless evaluation.
    pub eval: Outcome,
}

/// A whole replay run: at most `iterations` updates from `start`; `report` sees every
/// iteration as it finishes. Deterministic for a seed.
pub fn learn(
    world: &World,
    start: &[f64; N_THETA],
    p: &LearnParams,
    iterations: usize,
    elites: usize,
    seed: u64,
    mut report: impl FnMut(&Iteration),
) -> Result<Vec<Iteration>, String> {
    if world.protocol.cycles.len() < 2 {
        return Err(format!(
            "the recorded walk has {} complete cycles; replay needs at least 2 (one warm-up)",
            world.protocol.cycles.len()
        ));
    }
    let rho = p.update.steps;
    let sensor_seed = seed;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5e7_1a7);
    let (mut theta, mut noise) = (*start, super::noise::Exploration::new(p));
    let mut ws = super::pi2::Workspace::new(rho, p.update.rollouts + elites);
    let zero = vec![[0.0; N_THETA]; rho];
    // Earlier roll-outs as (Θ + ε per step, cost per step, R), the cheapest `elites` kept.
    let mut archive: Vec<(Vec<[f64; N_THETA]>, Vec<f64>, f64)> = Vec::new();
    let mut out = vec![Iteration {
        iteration: 0,
        theta,
        eval: world.rollout(&theta, &zero, p.cost_signal, sensor_seed)?,
    }];
    report(&out[0]);
    for it in 1..=iterations {
        let mut rollouts = Vec::with_capacity(p.update.rollouts);
        let mut draws = Vec::with_capacity(p.update.rollouts + archive.len());
        for _ in 0..p.update.rollouts {
            let mut eps = vec![[0.0; N_THETA]; rho];
            let mut drawn = vec![[0.0; N_THETA]; rho];
            explore(&theta, &noise, p, &mut rng, &mut eps, &mut drawn);
            draws.push(drawn);
            let o = world.rollout(&theta, &eps, p.cost_signal, sensor_seed)?;
            rollouts.push(Rollout { eps, cost: o.cost });
        }
        let fresh = rollouts.len();
        for (abs, cost, _) in &archive {
            rollouts.push(Rollout {
                eps: abs
                    .iter()
                    .map(|a| std::array::from_fn(|j| a[j] - theta[j]))
                    .collect(),
                cost: cost.clone(),
            });
        }
        if elites > 0 {
            for r in &rollouts[..fresh] {
                let abs = r
                    .eps
                    .iter()
                    .map(|e| std::array::from_fn(|j| theta[j] + e[j]))
                    .collect();
                archive.push((abs, r.cost.clone(), r.cost.iter().sum()));
            }
            archive.sort_by(|a, b| a.2.total_cmp(&b.2));
            archive.truncate(elites);
        }
        let next = apply_update_in(&mut ws, &theta, &rollouts, p).map_err(|e| e.to_string())?;
        // The elites' offsets from Θ stand in for their draws.
        draws.extend(rollouts[fresh..].iter().map(|r| r.eps.clone()));
        noise
            .adapt(&mut ws, &theta, &rollouts, &draws, p)
            .map_err(|e| e.to_string())?;
        theta = next;
        let eval = world.rollout(&theta, &zero, p.cost_signal, sensor_seed)?;
        out.push(Iteration {
            iteration: it,
            theta,
            eval,
        });
        report(&out[out.len() - 1]);
        if converged(&out, p) {
            break;
        }
    }
    Ok(out)
}

/// R < η, or (after at least three updates and at least `min_updates`) the last three
/// evaluations within `tolerance` of the best. Every evaluation replays the same walk, so all
/// of them count (`converge_on_steady` is for online learning).
fn converged(its: &[Iteration], p: &LearnParams) -> bool {
    let r: Vec<f64> = its.iter().map(|i| i.eval.total).collect();
    if r[r.len() - 1] < p.eta {
        return true;
    }
    let updates = r.len() - 1;
    updates >= 3.max(p.min_updates) && within_tolerance_of_best(r, p.tolerance)
}

fn to_theta(a: &[f64; N_THETA]) -> Theta {
    Theta {
        c_k: a[0],
        c_d: a[1],
        k_p: a[2],
        k_d: a[3],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recorded_cycles_are_cut_at_heel_strikes_and_shifted_by_the_lag() {
        // θ(t) = t, measured 10 ms late: θ_meas(t) = t − 0.01. Cycles of 1 s from t = 0.
        let t: Vec<f64> = (0..3000).map(|k| k as f64 * 0.001).collect();
        let m: Vec<f64> = t.iter().map(|t| t - 0.01).collect();
        let c = recorded_cycles(&t, &m, &[0.5, 1.5, 2.5, 3.5], 0.01, 11);
        // The third cycle ends after the recording: left out.
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].0, 1.0);
        for (i, v) in c[0].1.iter().enumerate() {
            let want = 0.5 + i as f64 * 0.1;
            assert!((v - want).abs() < 1e-3, "sample {i}: {v} vs {want}");
        }
    }

    fn world() -> World {
        use crate::dmp::{self, FitOptions, Kernels, Solver};
        let knee =
            |phi: f64| (5.0 + 27.5 * (1.0 - (std::f64::consts::TAU * phi).cos())).to_radians();
        let cycles = (0..3)
            .map(|k| {
                (
                    1.0 + 0.1 * k as f64,
                    (0..51).map(|i| knee(i as f64 / 50.0)).collect(),
                )
            })
            .collect();
        let t: Vec<f64> = (0..=50).map(|i| i as f64 / 50.0).collect();
        let y: Vec<f64> = t.iter().map(|&p| knee(p)).collect();
        let opts = FitOptions {
            params: Default::default(),
            kernels: Kernels::paper(25, 2.0).unwrap(),
            solver: Solver::Ls,
        };
        World {
            knee: KneeParams::default(),
            sensors: SensorParams::default(),
            motion: MotionParams::default(),
            low_level: LowLevelParams::default(),
            safety: SafetyParams::default(),
            model: dmp::fit(&opts, &t, &y).unwrap(),
            protocol: Protocol::recorded("test", cycles).unwrap(),
            dt_ns: 1_000_000,
        }
    }

    #[test]
    fn a_replay_run_is_deterministic_and_elites_change_the_updates() {
        let w = world();
        let p = LearnParams {
            algorithm: crate::learn::pi2::Algorithm::PiBB,
            sigma: [1.0, 0.2, 20.0, 0.5],
            eta: 0.0,
            tolerance: 0.0,
            ..LearnParams::default()
        };
        let start = [0.0, 0.0, 0.0, 0.0];
        let run = |elites| learn(&w, &start, &p, 2, elites, 3, |_| {}).unwrap();
        let (a, b, e) = (run(0), run(0), run(2));
        assert_eq!(a, b);
        assert_eq!(a.len(), 3);
        // Iteration 1 has no earlier roll-outs; from iteration 2 on the elites take part.
        assert_eq!(a[1], e[1]);
        assert_ne!(a[2].theta, e[2].theta);
        for it in &a {
            assert!(it.eval.total.is_finite() && it.eval.cost.len() == 50);
            for j in 0..4 {
                assert!(it.theta[j] >= p.theta_min[j] && it.theta[j] <= p.theta_max[j]);
            }
        }
    }
}
