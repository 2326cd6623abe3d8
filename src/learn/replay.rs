//! Replay learning (`learn-ccp --mode replay`): a whole learning run in simulation, every
//! roll-out walking the *same* recorded stretch of a pilot's walk with the same sensor noise.
//!
//! Online, each roll-out walks a different gait cycle, so its cost mostly measures the pilot
//! (the finding, and [`super::schedule`]'s comparable-roll-out weighting). Here the
//! plant model — the knee platform, or the exoskeleton with the session's pilot — is driven by
//! the pilot motion *measured* in a session — the strap inclinometers, the only pilot angles a
//! real exoskeleton has — so every roll-out of an update, and every evaluation, differs only
//! in Θ: a recorded walk of a real pilot can tune Θ before the pilot wears the exoskeleton
//! again.
//!
//! - **The recorded motion** ([`recorded_cycles`]): each joint's measured pilot angle, cut at
//!   the recorded (left) heel strikes into cycles, each resampled at evenly spaced phases by
//!   local means (which also average the inclinometer noise down). The inclinometer lags the
//!   pilot (a first-order lag of `sensors.inclinometer_lag_s`); at gait frequencies that is
//!   nearly a delay, so the pilot at time t is taken as the measurement at t + lag (no
//!   differentiation of a noisy signal). The simulated inclinometer then adds its own lag and
//!   noise again.
//! - **Both legs** (`sim:hualex` sessions): the simulated pilot walks the right leg half a
//!   first cycle behind the left ([`crate::sim::pilot`]), so the right joints' curves of a
//!   cycle are cut from the cycle's window shifted by half the first replayed cycle's period,
//!   and the replayed right heel strikes fall there. The motion replayed is exactly the
//!   recorded one at every instant; only the right heel strikes are placed, not read (in a
//!   simulated session they coincide with the recorded ones; for a real pilot whose right
//!   strikes stray from half a cycle, the right joints' cycles are cut slightly elsewhere).
//! - **A roll-out** ([`ReplaySetup::rollout`]) walks the whole stretch with Θ + ε on every joint at
//!   once; each joint's ε is indexed by the normalised step of its running cycle (ρ steps, as
//!   online), and a step's cost is summed over the stretch's cycles. Each joint's first
//!   cycle, before its DMP is fitted to the pilot, is a warm-up and not counted: it ends at
//!   the joint's first heel strike after ¾ of the first cycle — the left leg's first, the
//!   right leg's second (its first strike ends half a cycle, and the DMP refitted to that
//!   half tracks badly: in a recorded `walk:free*6,fast*4` of pilot B without coupling, the
//!   right hip's first full cycle has a mean strap torque of 78 N·m against 17–21 in the
//!   next free cycles, online as in replay). Nor is a right leg's last half cycle counted,
//!   which no heel strike ends. Replaying that recording at its own Θ gives each joint's
//!   mean strap torque within 2.3 % of the recording's over the same stretch
//!   (`tests/cli/learn.rs` checks a shorter walk). The cost is eq (11) per step as online
//!   ([`CostSignal`]).
//! - **An iteration** ([`learn`]): K noisy roll-outs around Θ, per joint the update of the
//!   online schedule ([`apply_update_in`], bounds included), σ decay or covariance
//!   adaptation, and one noiseless evaluation. Sensor noise is seeded once for the whole run,
//!   so evaluations are comparable and the run is deterministic. With `elites` = E > 0 the E
//!   cheapest roll-outs of earlier iterations join each update beside the K new ones,
//!   re-expressed around the current Θ (ε′ = Θ_old + ε_old − Θ): elitism, which only makes
//!   sense where costs compare (online, an elite would be a lucky cycle, so the online
//!   schedule has none). A joint stops learning at R < η or when its last three evaluations
//!   are within `tolerance` of its best, as online (its Θ then stays, unexplored); the run
//!   stops when every joint has.

use super::cycle::CycleClock;
use super::pi2::{Rollout, Workspace, N_THETA};
use super::schedule::{
    apply_update_in, explore, within_tolerance_of_best, CostSample, CostSignal, LearnParams,
    StepCosts,
};
use crate::can::protocol::Foot;
use crate::control::controller::{Controller, JointSetup};
use crate::control::lowlevel::LowLevelParams;
use crate::control::primitive::{Kind, Motion, MotionParams, Theta};
use crate::control::safety::SafetyParams;
use crate::dmp::Dmp;
use crate::sim::bus::{Plant, SimBus};
use crate::sim::hualex::{HualexParams, HualexPlant};
use crate::sim::knee::{KneeParams, KneePlant};
use crate::sim::pilot::{Layout, Pilot, PilotBody, Protocol};
use crate::sim::sensors::SensorParams;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Cuts recorded pilot angles at heel strikes into cycles for [`Protocol::recorded`]:
/// `(period, curves)` per complete cycle, one curve per series, each `samples` values at
/// evenly spaced phases 0..=1.
///
/// `t_s` must be increasing; `strikes_s` are the heel strikes that start cycles. Each series
/// is `(angles at t_s, shift_s)`: its curve of a cycle spans the cycle's window moved by
/// `shift_s` (0 for the left leg, half the first cycle's period for the right, module doc).
/// The pilot at time t is the measurement at t + `lag_s` (module doc); each sample is the mean
/// of the measurements within half a sample spacing of its time. Cycles without a measurement
/// near every sample of every series (gaps, the end of the recording) are left out.
pub fn recorded_cycles(
    t_s: &[f64],
    series: &[(&[f64], f64)],
    strikes_s: &[f64],
    lag_s: f64,
    samples: usize,
) -> Vec<(f64, Vec<Vec<f64>>)> {
    let mut out = Vec::new();
    let n = samples.max(4);
    'cycles: for w in strikes_s.windows(2) {
        let (a, b) = (w[0], w[1]);
        let period = b - a;
        if !(period > 0.0) {
            continue;
        }
        let half = 0.5 * period / (n - 1) as f64;
        let mut curves = Vec::with_capacity(series.len());
        for &(theta, shift) in series {
            let mut values = Vec::with_capacity(n);
            for i in 0..n {
                let t = a + shift + lag_s + period * i as f64 / (n - 1) as f64;
                let lo = t_s.partition_point(|&x| x < t - half);
                let hi = t_s.partition_point(|&x| x <= t + half);
                if hi <= lo {
                    continue 'cycles;
                }
                values.push(theta[lo..hi].iter().sum::<f64>() / (hi - lo) as f64);
            }
            curves.push(values);
        }
        out.push((period, curves));
    }
    out
}

/// The plant a replay drives.
#[derive(Debug, Clone)]
pub enum PlantModel {
    /// The single-DOF knee platform.
    Knee(KneeParams),
    /// The 4-joint exoskeleton worn by `body`.
    Hualex {
        /// The exoskeleton.
        params: HualexParams,
        /// The pilot wearing it (segments, cuffs).
        body: PilotBody,
    },
}

/// One replayed joint: what the controller drives it with.
#[derive(Debug, Clone)]
pub struct ReplayJoint {
    /// Plant joint name (`knee`, `left_hip`, …).
    pub name: String,
    /// The primitive the CCP starts from.
    pub model: Dmp,
    /// The low level.
    pub low_level: LowLevelParams,
    /// The limits.
    pub safety: SafetyParams,
    /// The leg whose heel strikes end its cycles.
    pub foot: Foot,
}

/// Everything a roll-out needs besides Θ: the plant, its sensors, the controller's settings
/// per joint and the recorded walk.
#[derive(Debug, Clone)]
pub struct ReplaySetup {
    /// The plant model.
    pub plant: PlantModel,
    /// Its sensors.
    pub sensors: SensorParams,
    /// The motion hierarchy's settings (`dt_s` is set from `dt_ns`).
    pub motion: MotionParams,
    /// The joints, in plant order (1 for the knee, 4 for the exoskeleton).
    pub joints: Vec<ReplayJoint>,
    /// The recorded walk ([`Protocol::recorded`]).
    pub protocol: Protocol,
    /// Control period, ns.
    pub dt_ns: u64,
}

/// What one roll-out cost one joint.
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

/// Per joint of one roll-out: where its cycle stands and what it has cost.
struct Tally {
    steps: StepCosts,
    cost: Vec<f64>,
    /// The joint's own gait-cycle clock (the same steps as the online learner's).
    clock: CycleClock,
    counting: bool,
    sum_nm: f64,
    max_nm: f64,
    n: u64,
}

/// Why a replay roll-out or run failed.
#[derive(Debug, Clone, thiserror::Error)]
pub enum ReplayError {
    /// The pilot cannot walk the recorded protocol.
    #[error(transparent)]
    Pilot(#[from] crate::sim::pilot::PilotError),
    /// The joints, Θ and ε given do not match the plant's joints.
    #[error("the plant has {plant} joints; the replay was given {joints} joints, {thetas} Θ and {eps} ε")]
    Joints {
        /// The plant's joints.
        plant: usize,
        /// The joints given.
        joints: usize,
        /// The Θ given.
        thetas: usize,
        /// The ε sequences given.
        eps: usize,
    },
    /// A joint's motion could not be built from its primitive.
    #[error("{joint}: {source}")]
    Motion {
        /// The joint.
        joint: String,
        /// Why.
        #[source]
        source: crate::dmp::DmpError,
    },
    /// The controller refused the joints.
    #[error(transparent)]
    Controller(#[from] crate::control::controller::ControllerError),
    /// The recorded walk is too short to learn over.
    #[error(
        "the recorded walk has {cycles} complete cycles; replay needs at least 2 (one warm-up)"
    )]
    TooShort {
        /// Its complete cycles.
        cycles: usize,
    },
    /// A joint's update or exploration adaptation failed.
    #[error("{joint}: {source}")]
    Update {
        /// The joint.
        joint: String,
        /// Why.
        #[source]
        source: super::pi2::UpdateError,
    },
}

impl ReplaySetup {
    /// Walks the recorded stretch with Θ_j + ε_j\[step\] on every joint j; `eps[j]` has one
    /// entry per normalised step. One [`Outcome`] per joint.
    pub fn rollout(
        &self,
        theta: &[[f64; N_THETA]],
        eps: &[Vec<[f64; N_THETA]>],
        signal: CostSignal,
        seed: u64,
    ) -> Result<Vec<Outcome>, ReplayError> {
        let layout = match self.plant {
            PlantModel::Knee(_) => Layout::Knee,
            PlantModel::Hualex { .. } => Layout::TwoLegs,
        };
        let pilot = Pilot::new(self.protocol.clone(), layout)?;
        let n = self.joints.len();
        if pilot.joints() != n || theta.len() != n || eps.len() != n {
            return Err(ReplayError::Joints {
                plant: pilot.joints(),
                joints: n,
                thetas: theta.len(),
                eps: eps.len(),
            });
        }
        match &self.plant {
            PlantModel::Knee(k) => {
                let plant = KneePlant::new(*k, pilot.sample(0.0).angle[0]);
                self.walk(plant, pilot, theta, eps, signal, seed)
            }
            PlantModel::Hualex { params, body } => {
                let plant = HualexPlant::new(*params, body, &pilot.sample(0.0));
                self.walk(plant, pilot, theta, eps, signal, seed)
            }
        }
    }

    fn walk<P: Plant>(
        &self,
        plant: P,
        pilot: Pilot,
        theta: &[[f64; N_THETA]],
        eps: &[Vec<[f64; N_THETA]>],
        signal: CostSignal,
        seed: u64,
    ) -> Result<Vec<Outcome>, ReplayError> {
        let duration = pilot.duration_s();
        let first = self.protocol.cycles[0].period_s;
        let bus = SimBus::new(plant, pilot, &self.sensors, self.dt_ns, seed);
        let mut motion = self.motion;
        motion.dt_s = self.dt_ns as f64 * 1e-9;
        let mut setups = Vec::with_capacity(self.joints.len());
        for (j, joint) in self.joints.iter().enumerate() {
            let m = Motion::new(Kind::Ccp(to_theta(&theta[j])), joint.model.clone(), motion)
                .map_err(|source| ReplayError::Motion {
                    joint: joint.name.clone(),
                    source,
                })?;
            setups.push(JointSetup {
                name: joint.name.clone(),
                motion: m,
                low_level: joint.low_level,
                safety: joint.safety,
                foot: joint.foot,
            });
        }
        let mut c = Controller::new(bus, setups)?;
        let dt = self.dt_ns as f64 * 1e-9;
        let ticks = (duration / dt).round() as u64;
        let mut tally: Vec<Tally> = eps
            .iter()
            .map(|e| Tally {
                steps: StepCosts::new(e.len()),
                cost: vec![0.0; e.len()],
                clock: CycleClock::new(dt, first),
                counting: false,
                sum_nm: 0.0,
                max_nm: 0.0,
                n: 0,
            })
            .collect();
        let mut safe_stop = false;
        for k in 0..ticks {
            for (j, t) in tally.iter().enumerate() {
                let e = &eps[j][t.clock.step_index(eps[j].len())];
                c.motion_mut(j)
                    .set_theta(to_theta(&std::array::from_fn(|m| theta[j][m] + e[m])));
            }
            let r = c.tick(k * self.dt_ns);
            safe_stop |= r.safe;
            for (j, t) in tally.iter_mut().enumerate() {
                let rho = eps[j].len();
                let tick = &r.joints[j];
                if tick.heel_strike {
                    if t.counting {
                        let step = t.steps.costs(signal, t.clock.period_s());
                        t.cost.iter_mut().zip(step).for_each(|(a, b)| *a += b);
                    }
                    // The warm-up ends at the first heel strike after ¾ of the first cycle:
                    // the left leg's first, the right leg's second (its first ends half a
                    // cycle, to which its DMP was refitted).
                    t.counting |= k as f64 * dt >= 0.75 * first;
                    t.clock.restart();
                    t.steps.clear();
                }
                t.steps.add(t.clock.step_index(rho), &CostSample::of(tick));
                t.clock.advance();
                if t.counting {
                    let tau = c.bus().truth().strap_torque_nm[j].abs();
                    t.sum_nm += tau;
                    t.max_nm = t.max_nm.max(tau);
                    t.n += 1;
                }
            }
        }
        Ok(tally
            .into_iter()
            .map(|t| Outcome {
                total: t.cost.iter().sum(),
                cost: t.cost,
                mean_torque_nm: if t.n > 0 { t.sum_nm / t.n as f64 } else { 0.0 },
                max_torque_nm: t.max_nm,
                safe_stop,
            })
            .collect())
    }
}

/// One iteration of a replay run: the Θ after its update and its noiseless evaluation, per
/// joint (iteration 0: the starting Θ, evaluated before any update).
#[derive(Debug, Clone, PartialEq)]
pub struct Iteration {
    /// Iteration number (0: the start).
    pub iteration: usize,
    /// Θ evaluated, per joint.
    pub theta: Vec<[f64; N_THETA]>,
    /// Its noiseless evaluation, per joint.
    pub eval: Vec<Outcome>,
    /// Per joint: whether it had stopped learning (converged) by this iteration.
    pub converged: Vec<bool>,
}

impl Iteration {
    /// Σ over joints of R.
    pub fn total(&self) -> f64 {
        self.eval.iter().map(|o| o.total).sum()
    }

    /// The evaluation ended in the safe state.
    pub fn safe_stop(&self) -> bool {
        self.eval.iter().any(|o| o.safe_stop)
    }
}

/// Earlier roll-outs of one joint as (Θ + ε per step, cost per step, R), the cheapest kept.
type Archive = Vec<(Vec<[f64; N_THETA]>, Vec<f64>, f64)>;

/// A whole replay run: at most `iterations` updates from `start` (one Θ per joint); `report`
/// sees every iteration as it finishes. Deterministic for a seed.
pub fn learn(
    world: &ReplaySetup,
    start: &[[f64; N_THETA]],
    p: &LearnParams,
    iterations: usize,
    elites: usize,
    seed: u64,
    mut report: impl FnMut(&Iteration),
) -> Result<Vec<Iteration>, ReplayError> {
    if world.protocol.cycles.len() < 2 {
        return Err(ReplayError::TooShort {
            cycles: world.protocol.cycles.len(),
        });
    }
    let n = start.len();
    let rho = p.update.steps;
    let sensor_seed = seed;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5e7_1a7);
    let mut theta = start.to_vec();
    let mut noise: Vec<_> = (0..n).map(|_| super::noise::Exploration::new(p)).collect();
    let mut ws: Vec<_> = (0..n)
        .map(|_| Workspace::new(rho, p.update.rollouts + elites))
        .collect();
    let zero = vec![vec![[0.0; N_THETA]; rho]; n];
    let mut archive: Vec<Archive> = vec![Vec::new(); n];
    let mut converged = vec![false; n];
    let mut out = vec![Iteration {
        iteration: 0,
        eval: world.rollout(&theta, &zero, p.cost_signal, sensor_seed)?,
        theta: theta.clone(),
        converged: converged.clone(),
    }];
    report(&out[0]);
    for it in 1..=iterations {
        // Per joint: the K roll-outs (ε, cost) and the draws before clamping.
        let mut rollouts: Vec<Vec<Rollout>> = vec![Vec::with_capacity(p.update.rollouts); n];
        let mut draws: Vec<Vec<Vec<[f64; N_THETA]>>> = vec![Vec::new(); n];
        for _ in 0..p.update.rollouts {
            let mut eps = zero.clone();
            for j in (0..n).filter(|&j| !converged[j]) {
                let mut drawn = vec![[0.0; N_THETA]; rho];
                explore(&theta[j], &noise[j], p, &mut rng, &mut eps[j], &mut drawn);
                draws[j].push(drawn);
            }
            let o = world.rollout(&theta, &eps, p.cost_signal, sensor_seed)?;
            for ((r, e), o) in rollouts.iter_mut().zip(eps).zip(o) {
                r.push(Rollout {
                    eps: e,
                    cost: o.cost,
                });
            }
        }
        for j in (0..n).filter(|&j| !converged[j]) {
            let rollouts = &mut rollouts[j];
            let fresh = rollouts.len();
            for (abs, cost, _) in &archive[j] {
                rollouts.push(Rollout {
                    eps: abs
                        .iter()
                        .map(|a| std::array::from_fn(|m| a[m] - theta[j][m]))
                        .collect(),
                    cost: cost.clone(),
                });
            }
            if elites > 0 {
                for r in &rollouts[..fresh] {
                    let abs = r
                        .eps
                        .iter()
                        .map(|e| std::array::from_fn(|m| theta[j][m] + e[m]))
                        .collect();
                    archive[j].push((abs, r.cost.clone(), r.cost.iter().sum()));
                }
                archive[j].sort_by(|a, b| a.2.total_cmp(&b.2));
                archive[j].truncate(elites);
            }
            let update = |source| ReplayError::Update {
                joint: world.joints[j].name.clone(),
                source,
            };
            let next = apply_update_in(&mut ws[j], &theta[j], rollouts, p).map_err(update)?;
            // The elites' offsets from Θ stand in for their draws.
            draws[j].extend(rollouts[fresh..].iter().map(|r| r.eps.clone()));
            noise[j]
                .adapt(&mut ws[j], &theta[j], rollouts, &draws[j], p)
                .map_err(update)?;
            theta[j] = next;
        }
        let eval = world.rollout(&theta, &zero, p.cost_signal, sensor_seed)?;
        out.push(Iteration {
            iteration: it,
            theta: theta.clone(),
            eval,
            converged: converged.clone(),
        });
        for (j, c) in converged.iter_mut().enumerate() {
            *c = *c || joint_converged(&out, j, p);
        }
        let last = out.len() - 1;
        out[last].converged.clone_from(&converged);
        report(&out[last]);
        if converged.iter().all(|&c| c) {
            break;
        }
    }
    Ok(out)
}

/// R < η, or (after at least three updates and at least `min_updates`) the last three
/// evaluations of joint `j` within `tolerance` of its best. Every evaluation replays the same
/// walk, so all of them count (`converge_on_steady` is for online learning).
fn joint_converged(its: &[Iteration], j: usize, p: &LearnParams) -> bool {
    let r: Vec<f64> = its.iter().map(|i| i.eval[j].total).collect();
    if r[r.len() - 1] < p.eta {
        return true;
    }
    let updates = r.len() - 1;
    updates >= 3.max(p.min_updates) && within_tolerance_of_best(r, p.tolerance)
}

fn to_theta(a: &[f64; N_THETA]) -> Theta {
    Theta::from_array(*a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recorded_cycles_are_cut_at_heel_strikes_and_shifted_by_the_lag() {
        // θ(t) = t, measured 10 ms late: θ_meas(t) = t − 0.01. Cycles of 1 s from t = 0.
        let t: Vec<f64> = (0..3000).map(|k| k as f64 * 0.001).collect();
        let m: Vec<f64> = t.iter().map(|t| t - 0.01).collect();
        let c = recorded_cycles(&t, &[(&m, 0.0)], &[0.5, 1.5, 2.5, 3.5], 0.01, 11);
        // The third cycle ends after the recording: left out.
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].0, 1.0);
        for (i, v) in c[0].1[0].iter().enumerate() {
            let want = 0.5 + i as f64 * 0.1;
            assert!((v - want).abs() < 1e-3, "sample {i}: {v} vs {want}");
        }
        // A series shifted by 0.6 s covers its window 0.6 s later; the second cycle's
        // shifted window then ends after the recording, so that cycle is left out for all.
        let c = recorded_cycles(&t, &[(&m, 0.0), (&m, 0.6)], &[0.5, 1.5, 2.5], 0.01, 11);
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].1.len(), 2);
        for (i, v) in c[0].1[1].iter().enumerate() {
            let want = 1.1 + i as f64 * 0.1;
            assert!((v - want).abs() < 1e-3, "sample {i}: {v} vs {want}");
        }
        let c = recorded_cycles(&t, &[(&m, 0.0)], &[2.0, 2.9], 0.01, 11);
        assert_eq!(c.len(), 1);
        let c = recorded_cycles(&t, &[(&m, 0.0), (&m, 0.6)], &[2.0, 2.9], 0.01, 11);
        assert!(c.is_empty(), "{c:?}");
    }

    fn world() -> ReplaySetup {
        use crate::dmp::{self, FitOptions, Kernels, Solver};
        let knee =
            |phi: f64| (5.0 + 27.5 * (1.0 - (std::f64::consts::TAU * phi).cos())).to_radians();
        let cycles = (0..3)
            .map(|k| {
                (
                    1.0 + 0.1 * k as f64,
                    vec![(0..51).map(|i| knee(i as f64 / 50.0)).collect()],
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
        ReplaySetup {
            plant: PlantModel::Knee(KneeParams::default()),
            sensors: SensorParams::default(),
            motion: MotionParams::default(),
            joints: vec![ReplayJoint {
                name: "knee".into(),
                model: dmp::fit(&opts, &t, &y).unwrap(),
                low_level: LowLevelParams::default(),
                safety: SafetyParams::default(),
                foot: Foot::Left,
            }],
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
        let start = [[0.0, 0.0, 0.0, 0.0]];
        let run = |elites| learn(&w, &start, &p, 2, elites, 3, |_| {}).unwrap();
        let (a, b, e) = (run(0), run(0), run(2));
        assert_eq!(a, b);
        assert_eq!(a.len(), 3);
        // Iteration 1 has no earlier roll-outs; from iteration 2 on the elites take part.
        assert_eq!(a[1], e[1]);
        assert_ne!(a[2].theta, e[2].theta);
        for it in &a {
            assert!(it.eval[0].total.is_finite() && it.eval[0].cost.len() == 50);
            for j in 0..4 {
                assert!(it.theta[0][j] >= p.theta_min[j] && it.theta[0][j] <= p.theta_max[j]);
            }
        }
    }
}
