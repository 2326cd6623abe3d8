//! The online learning schedule of one joint (Table I): K noisy gait cycles with Θ + ε, an
//! update of Θ, one noiseless cycle whose cost R (eq 17) decides convergence, and again.
//!
//! Time within a cycle is normalised to ρ steps (Table II: ρ = 50) by the expected period
//! (the previous cycle's): the tick at time t of a cycle belongs to step ⌊ρ t / T⌋ (the last
//! step takes any overrun). A step that got no tick (a cycle shorter than expected) takes its
//! predecessor's values. How a step's immediate cost r (eq 11) is formed is `cost_signal`:
//!
//! - `step` (the default): eq (11) on the step means of the two angles, θ̄_e and θ̄_h, with both
//!   velocities differentiated alike from those means (central differences over neighbouring
//!   steps, one-sided at the ends). The paper does not say how θ̇_h is obtained; differentiating
//!   the inclinometer tick by tick (0.2° noise at 1 kHz) gives a velocity noise of about
//!   0.8 rad/s even through a 10 ms filter, and β₂ = 500 turns that into a floor of ≈ 3000 per
//!   cycle that does not depend on Θ and drowns what does (measured: R ≈ 3000 ± 500 for every
//!   Θ). Over a step of T/ρ ≈ 22 ms the mean angle's noise is 0.04° and the velocity's
//!   ≈ 0.03 rad/s, a floor of ≈ 20.
//! - `tick`: the mean over the step's ticks of r computed each tick from the measured angles
//!   and their filtered derivatives ([`crate::control::primitive::immediate_cost`]), the
//!   literal reading.
//!
//! **Comparable roll-outs** ([`LearnParams::baseline`]): online, each roll-out
//! walks a different cycle, and a cycle in which the pilot changes pattern costs ten to a
//! hundred times a steady one whatever Θ is (measured on `learning`: R from 45 to 63 000 around
//! one Θ), so the raw costs mostly rank the pilot, not Θ. With `baseline` > 0 each cycle's
//! costs are divided by 1 + S/b before the update and the guard, where S is the *pilot's
//! surprise*: eq (11) applied to the inclinometer's step means of this cycle against the last
//! (Σ β₁(θ̄_h,k − θ̄′_h,k)² + β₂(…velocities…)²), which no Θ changes. The DMP is refitted to the
//! last cycle, so S is what the coupling has to absorb; R/(1 + S/b) measures how much of it Θ
//! leaves. In steady cycles S ≪ b and the cost is the paper's. `baseline = 0` is the paper's
//! raw cost. The factor is logged with each roll-out (`weight`), so the offline update
//! recomputes the same Θ.
//!
//! The first cycle (before the first heel strike) is a warm-up: the DMP is not yet fitted to the
//! pilot, so its costs say nothing about Θ.
//!
//! Exploration ε ~ N(0, diag σ²): `pi2` draws it afresh at every step, `pibb` once per cycle;
//! σ decays by `sigma_decay` after every update, or, with `adaptation: cma`, the covariance
//! of ε adapts to the cheap roll-outs ([`super::noise`]). Θ after an update, and Θ + ε while exploring,
//! are clamped to the bounds (default: every component ≥ 0, since negative products c·k feed
//! back positively and saturate the motor). Convergence (Table I line 14): the mean of the last three evaluations
//! within `tolerance` (relative) of the best, or R < η (η = 10, Sec. III-B2) — learning then
//! stops and Θ stays (noiseless cycles continue).
//!
//! The guard (the finding: an evaluation can be much worse than the best, and plain
//! PI² then drifts on): when a noiseless evaluation costs more than `guard_factor` × the best so
//! far, Θ reverts to the best evaluated Θ and σ shrinks by `guard_shrink` (the cost compared is
//! the weighted one with `baseline`). It is off by default (`guard_factor = 0`): online, the
//! best evaluation is a lucky steady cycle, and an evaluation twice (even ten times) as costly
//! is an ordinary pattern change, so the guard reverted 8–11 of 23 updates and stalled two of
//! three seeds on `learning:120` (knee, PI^BB, b = 100, guard 10×), where all five seeds
//! learned without it; the bounds on Θ already keep the explored gains from feeding back
//! positively. It is for evaluations that are comparable (repeated motion, replay).
//!
//! [`Learner::tick`] does not allocate; nor does [`Learner::heel_strike`], which computes
//! the update (a few thousand flops) in buffers sized on construction (the roll-outs, the step
//! costs, the update's [`Workspace`]): only the update history and the list of evaluations
//! grow, and [`Learner::reserve_cycles`] reserves them for the walk (`run` does, for the
//! protocol's length or four hours). `tests/alloc.rs` counts the allocations of 61 learning
//! cycles for both update rules and both adaptations: none. The cycle just ended is read
//! through [`Learner::last_eps`] and [`Learner::last_cost`].

use super::costs::{differentiate_into, step_cost};
pub use super::costs::{weight, CostSample, Scratch, StepCosts};
use super::cycle::CycleClock;
use super::noise::Exploration;
pub use super::params::{Adaptation, CostSignal, LearnParams};
use super::pi2::{pi2_update_in, pibb_update_in, Algorithm, Rollout, Workspace, N_THETA};
use crate::control::primitive::Theta;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What kind of cycle is running.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CycleKind {
    /// Before the first heel strike.
    WarmUp,
    /// Noisy roll-out k (0-based).
    Noisy(usize),
    /// The noiseless evaluation.
    Noiseless,
}

/// One update of Θ from K roll-outs around it, clamped to the bounds: what the online learner
/// does after its K noisy cycles, and what `learn-ccp --mode update` does with logged ones.
pub fn apply_update(
    theta: &[f64; N_THETA],
    rollouts: &[Rollout],
    p: &LearnParams,
) -> Result<[f64; N_THETA], super::pi2::UpdateError> {
    let mut ws = Workspace::new(p.update.steps, rollouts.len());
    apply_update_in(&mut ws, theta, rollouts, p)
}

/// [`apply_update`] in the buffers of `ws` (no allocation once they fit).
pub fn apply_update_in(
    ws: &mut Workspace,
    theta: &[f64; N_THETA],
    rollouts: &[Rollout],
    p: &LearnParams,
) -> Result<[f64; N_THETA], super::pi2::UpdateError> {
    let delta = match p.algorithm {
        Algorithm::Pi2 => pi2_update_in(ws, theta, rollouts, &p.update)?,
        Algorithm::PiBB => pibb_update_in(ws, rollouts, &p.update)?,
    };
    Ok(std::array::from_fn(|j| {
        (theta[j] + delta[j]).clamp(p.theta_min[j], p.theta_max[j])
    }))
}

/// A finished cycle, for logging (`/ccp/rollout`); its ε and r per step are
/// [`Learner::last_eps`] and [`Learner::last_cost`] until the next heel strike.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleRecord {
    /// Its kind.
    pub kind: CycleKind,
    /// Θ around which it explored.
    pub theta: [f64; N_THETA],
    /// R = Σ r.
    pub total: f64,
    /// The pilot's surprise S of this cycle (module doc; 0 without a previous cycle).
    pub surprise: f64,
    /// The factor 1 / (1 + S/b) the update and the guard apply to the costs (1 without
    /// `baseline`).
    pub weight: f64,
}

/// An update of Θ, for logging (`/ccp/update`) and the Θ file's history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateRecord {
    /// Update number, from 1.
    pub iteration: usize,
    /// Θ before.
    pub before: [f64; N_THETA],
    /// Θ after (clamped to the bounds).
    pub after: [f64; N_THETA],
    /// R of the noiseless cycle that followed (filled in when it ends).
    pub eval_cost: Option<f64>,
    /// A revert by the guard (Θ back to the best evaluated), not an update.
    pub guard: bool,
}

/// The schedule of one joint.
#[derive(Debug, Clone)]
pub struct Learner {
    params: LearnParams,
    theta: [f64; N_THETA],
    noise: Exploration,
    rng: ChaCha8Rng,
    kind: CycleKind,
    eps: Vec<[f64; N_THETA]>,
    /// This cycle's draws before clamping, and those of the roll-outs of this update
    /// (`n_rollouts` of the K preallocated ones are filled).
    draws: Vec<[f64; N_THETA]>,
    rollout_draws: Vec<Vec<[f64; N_THETA]>>,
    steps: StepCosts,
    /// The last cycle's step means of θ_h (valid with `has_prev`).
    prev_h: Vec<f64>,
    has_prev: bool,
    rollouts: Vec<Rollout>,
    n_rollouts: usize,
    /// The cycle just ended: ε and r per step (for its record).
    last_eps: Vec<[f64; N_THETA]>,
    last_draws: Vec<[f64; N_THETA]>,
    last_cost: Vec<f64>,
    scratch: Scratch,
    workspace: Workspace,
    /// Time within the running cycle (Table I's normalised steps).
    clock: CycleClock,
    history: Vec<UpdateRecord>,
    evals: Vec<f64>,
    /// Whether each evaluation was steady (surprise S ≤ b).
    steady: Vec<bool>,
    best: Option<(f64, [f64; N_THETA])>,
    reverts: usize,
    converged: bool,
    explore_only: bool,
}

/// Draws the exploration ε of one roll-out into `eps` (one per normalised step): afresh at
/// every step for `pi2`, once for the whole roll-out for `pibb`. Explored values respect the
/// bounds too (a negative c·k explored for one cycle feeds back positively just the same); ε
/// is the clamped offset, which the update then uses.
///
/// `draws` receives the same draws before clamping (for covariance adaptation).
pub fn explore(
    theta: &[f64; N_THETA],
    noise: &Exploration,
    p: &LearnParams,
    rng: &mut ChaCha8Rng,
    eps: &mut [[f64; N_THETA]],
    draws: &mut [[f64; N_THETA]],
) {
    let (lo, hi) = (p.theta_min, p.theta_max);
    let mut draw = || -> ([f64; N_THETA], [f64; N_THETA]) {
        let e = noise.draw(rng);
        let clamped = std::array::from_fn(|j| (theta[j] + e[j]).clamp(lo[j], hi[j]) - theta[j]);
        (clamped, e)
    };
    match p.algorithm {
        Algorithm::Pi2 => eps
            .iter_mut()
            .zip(draws.iter_mut())
            .for_each(|(e, d)| (*e, *d) = draw()),
        Algorithm::PiBB => {
            let (e, d) = draw();
            eps.iter_mut().for_each(|x| *x = e);
            draws.iter_mut().for_each(|x| *x = d);
        }
    }
}

/// Table I line 14's test: the mean of the last three of `evals` within `tolerance`
/// (relative) of the best of them all (false with fewer than three). Does not allocate.
pub fn within_tolerance_of_best(evals: impl IntoIterator<Item = f64>, tolerance: f64) -> bool {
    let (mut n, mut best, mut last) = (0usize, f64::INFINITY, [0.0; 3]);
    for r in evals {
        best = best.min(r);
        last = [last[1], last[2], r];
        n += 1;
    }
    if n < 3 {
        return false;
    }
    let recent = (last[0] + last[1] + last[2]) / 3.0;
    recent <= best * (1.0 + tolerance)
}

fn to_array(t: &Theta) -> [f64; N_THETA] {
    t.to_array()
}

fn to_theta(a: &[f64; N_THETA]) -> Theta {
    Theta::from_array(*a)
}

impl Learner {
    /// A learner starting from Θ, with control period `dt_s` and expected first period.
    pub fn new(params: LearnParams, start: Theta, dt_s: f64, period_s: f64, seed: u64) -> Self {
        let rho = params.update.steps;
        Self {
            params,
            theta: to_array(&start),
            noise: Exploration::new(&params),
            rng: ChaCha8Rng::seed_from_u64(seed),
            kind: CycleKind::WarmUp,
            eps: vec![[0.0; N_THETA]; rho],
            draws: vec![[0.0; N_THETA]; rho],
            rollout_draws: vec![vec![[0.0; N_THETA]; rho]; params.update.rollouts],
            steps: StepCosts::new(rho),
            prev_h: vec![0.0; rho],
            has_prev: false,
            rollouts: vec![
                Rollout {
                    eps: vec![[0.0; N_THETA]; rho],
                    cost: vec![0.0; rho],
                };
                params.update.rollouts
            ],
            n_rollouts: 0,
            last_eps: vec![[0.0; N_THETA]; rho],
            last_draws: vec![[0.0; N_THETA]; rho],
            last_cost: vec![0.0; rho],
            scratch: Scratch::new(rho),
            workspace: Workspace::new(rho, params.update.rollouts),
            clock: CycleClock::new(dt_s, period_s),
            history: Vec::new(),
            evals: Vec::new(),
            steady: Vec::new(),
            best: None,
            reverts: 0,
            converged: false,
            explore_only: false,
        }
    }

    /// The schedule without updates (`run --explore`): K noisy roll-outs and one noiseless
    /// cycle around the starting Θ, again and again, for an offline update (`learn-ccp`).
    pub fn explore_only(mut self) -> Self {
        self.explore_only = true;
        self
    }

    /// The current Θ (without exploration).
    pub fn theta(&self) -> Theta {
        to_theta(&self.theta)
    }

    /// The running cycle's kind.
    pub fn kind(&self) -> CycleKind {
        self.kind
    }

    /// Its settings.
    pub fn params(&self) -> &LearnParams {
        &self.params
    }

    /// Whether this learner only explores (`run --explore`).
    pub fn explores_only(&self) -> bool {
        self.explore_only
    }

    /// Whether learning has converged.
    pub fn converged(&self) -> bool {
        self.converged
    }

    /// Updates so far.
    pub fn history(&self) -> &[UpdateRecord] {
        &self.history
    }

    /// R of every noiseless evaluation so far.
    pub fn evaluations(&self) -> &[f64] {
        &self.evals
    }

    fn step_index(&self) -> usize {
        self.clock.step_index(self.params.update.steps)
    }

    /// The Θ (+ ε) to use in this tick.
    pub fn tick_theta(&self) -> Theta {
        match self.kind {
            CycleKind::Noisy(_) => {
                let e = &self.eps[self.step_index()];
                to_theta(&std::array::from_fn(|j| self.theta[j] + e[j]))
            }
            _ => to_theta(&self.theta),
        }
    }

    /// Records this tick's measurements for the cost and advances time. Allocation-free.
    /// Non-finite samples are skipped.
    pub fn tick(&mut self, s: CostSample) {
        let i = self.step_index();
        self.steps.add(i, &s);
        self.clock.advance();
    }

    /// A heel strike ends the cycle: returns what it was (none for the warm-up) and the update
    /// it completed or the guard's revert, if any, and starts the next cycle.
    ///
    /// It does not allocate, apart from the growth of the update history and the list of
    /// evaluations beyond what [`Learner::reserve_cycles`] reserved.
    pub fn heel_strike(&mut self) -> (Option<CycleRecord>, Option<UpdateRecord>) {
        self.steps.costs_into(
            self.params.cost_signal,
            self.clock.period_s(),
            &mut self.scratch,
            &mut self.last_cost,
        );
        let surprise = self.surprise();
        let weight = self.weight(surprise);
        let kind = self.kind;
        self.last_eps.copy_from_slice(&self.eps);
        self.last_draws.copy_from_slice(&self.draws);
        let total: f64 = self.last_cost.iter().sum();
        let record = (kind != CycleKind::WarmUp).then_some(CycleRecord {
            kind,
            theta: self.theta,
            total,
            surprise,
            weight,
        });
        self.steps.means_h_into(&mut self.prev_h);
        self.has_prev = true;
        let mut update = None;
        match kind {
            CycleKind::WarmUp => self.kind = self.first_kind(),
            CycleKind::Noisy(k) => {
                let n = self.n_rollouts;
                let r = &mut self.rollouts[n];
                r.eps.copy_from_slice(&self.eps);
                for (c, l) in r.cost.iter_mut().zip(&self.last_cost) {
                    *c = l * weight;
                }
                self.rollout_draws[n].copy_from_slice(&self.draws);
                self.n_rollouts += 1;
                if k + 1 < self.params.update.rollouts {
                    self.kind = CycleKind::Noisy(k + 1);
                } else {
                    if self.explore_only {
                        self.n_rollouts = 0;
                    } else {
                        update = self.update();
                    }
                    self.kind = CycleKind::Noiseless;
                }
            }
            CycleKind::Noiseless => {
                let r = total;
                self.evals.push(r);
                self.steady.push(weight >= 0.5);
                if let Some(last) = self.history.last_mut() {
                    last.eval_cost = Some(r);
                }
                if !self.explore_only {
                    update = self.guard(r * weight);
                    self.converged = self.converged || self.check_converged();
                }
                self.kind = self.first_kind();
            }
        }
        self.clock.restart();
        self.start_cycle();
        (record, update)
    }

    fn first_kind(&self) -> CycleKind {
        if self.converged {
            CycleKind::Noiseless
        } else {
            CycleKind::Noisy(0)
        }
    }

    /// The pilot's surprise S: eq (11) on the inclinometer's step means, this cycle against
    /// the last (0 without a last cycle).
    fn surprise(&mut self) -> f64 {
        if !self.has_prev {
            return 0.0;
        }
        let Scratch {
            a: h,
            da: dh,
            db: dp,
            ..
        } = &mut self.scratch;
        let prev = &self.prev_h;
        self.steps.means_h_into(h);
        let dt = self.clock.period_s() / h.len() as f64;
        differentiate_into(h, dt, dh);
        differentiate_into(prev, dt, dp);
        (0..h.len())
            .map(|k| step_cost(h[k] - prev[k], dh[k] - dp[k]))
            .sum()
    }

    /// ε per step of the cycle that the last heel strike ended.
    pub fn last_eps(&self) -> &[[f64; N_THETA]] {
        &self.last_eps
    }

    /// The draws before clamping per step of the cycle that the last heel strike ended.
    pub fn last_draws(&self) -> &[[f64; N_THETA]] {
        &self.last_draws
    }

    /// r per step (unweighted) of the cycle that the last heel strike ended.
    pub fn last_cost(&self) -> &[f64] {
        &self.last_cost
    }

    /// Reserves the update history and the evaluations for a walk of up to `cycles` gait
    /// cycles, so that no heel strike of such a walk allocates.
    pub fn reserve_cycles(&mut self, cycles: usize) {
        let n = cycles / (self.params.update.rollouts + 1) + 2;
        self.history.reserve(n);
        // Once converged, every cycle is an evaluation.
        self.evals.reserve(cycles + 2);
        self.steady.reserve(cycles + 2);
    }

    /// The factor applied to a cycle's costs with surprise `s`.
    pub fn weight(&self, s: f64) -> f64 {
        weight(self.params.baseline, s)
    }

    fn update(&mut self) -> Option<UpdateRecord> {
        let p = self.params;
        let n = self.n_rollouts;
        self.n_rollouts = 0;
        let (rollouts, draws) = (&self.rollouts[..n], &self.rollout_draws[..n]);
        let next =
            apply_update_in(&mut self.workspace, &self.theta, rollouts, &p).and_then(|next| {
                self.noise
                    .adapt(&mut self.workspace, &self.theta, rollouts, draws, &p)?;
                Ok(next)
            });
        let next = next.ok()?;
        let before = self.theta;
        self.theta = next;
        let rec = UpdateRecord {
            iteration: self.history.len() + 1,
            before,
            after: self.theta,
            eval_cost: None,
            guard: false,
        };
        self.history.push(rec);
        Some(rec)
    }

    /// Keeps the best evaluated Θ; reverts to it when an evaluation is much worse, and returns
    /// the revert.
    fn guard(&mut self, r: f64) -> Option<UpdateRecord> {
        let p = self.params;
        match self.best {
            Some((best, _)) if r < best => self.best = Some((r, self.theta)),
            None => self.best = Some((r, self.theta)),
            Some((best, theta)) if p.guard_factor > 0.0 && r > p.guard_factor * best => {
                let before = self.theta;
                self.theta = theta;
                self.noise.shrink(p.guard_shrink);
                self.reverts += 1;
                return Some(UpdateRecord {
                    iteration: self.history.len(),
                    before,
                    after: theta,
                    eval_cost: None,
                    guard: true,
                });
            }
            Some(_) => {}
        }
        None
    }

    /// The exploration distribution now.
    pub fn exploration(&self) -> &Exploration {
        &self.noise
    }

    /// Starts from the exploration distribution a Θ file kept (see [`Exploration::resume`]),
    /// before the first cycle.
    pub fn resume_exploration(
        mut self,
        state: &super::noise::ExplorationState,
    ) -> Result<Self, super::noise::ExplorationError> {
        self.noise = Exploration::resume(&self.params, state)?;
        Ok(self)
    }

    /// How often the guard reverted Θ.
    pub fn reverts(&self) -> usize {
        self.reverts
    }

    /// The best evaluated Θ and its R, if any evaluation has finished.
    pub fn best(&self) -> Option<(f64, Theta)> {
        self.best.map(|(r, t)| (r, to_theta(&t)))
    }

    fn check_converged(&self) -> bool {
        let Some(&last) = self.evals.last() else {
            return false;
        };
        if last < self.params.eta {
            return true;
        }
        if self.history.len() < self.params.min_updates {
            return false;
        }
        let on_steady = self.params.converge_on_steady;
        // The newest evaluation must be one that counts, or an unsteady cycle would re-test
        // the same three steady ones.
        if on_steady && self.steady.last() != Some(&true) {
            return false;
        }
        let counted = self
            .evals
            .iter()
            .zip(&self.steady)
            .filter(|(_, &steady)| steady || !on_steady)
            .map(|(&r, _)| r);
        within_tolerance_of_best(counted, self.params.tolerance)
    }

    fn start_cycle(&mut self) {
        self.steps.clear();
        match self.kind {
            CycleKind::Noisy(_) => {
                explore(
                    &self.theta,
                    &self.noise,
                    &self.params,
                    &mut self.rng,
                    &mut self.eps,
                    &mut self.draws,
                );
            }
            _ => {
                self.eps.iter_mut().for_each(|x| *x = [0.0; N_THETA]);
                self.draws.iter_mut().for_each(|x| *x = [0.0; N_THETA]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::pi2::Pi2Params;

    /// The tests feed costs directly: the per-tick signal.
    fn defaults() -> LearnParams {
        LearnParams {
            cost_signal: CostSignal::Tick,
            ..LearnParams::default()
        }
    }

    fn r(c: f64) -> CostSample {
        CostSample {
            r: c,
            ..CostSample::default()
        }
    }

    /// A stand-in for a walk: the immediate cost is the squared distance of the tick's Θ from
    /// a target, so the learner's path can be checked exactly.
    fn walk(l: &mut Learner, cycles: usize, target: [f64; 4]) {
        for _ in 0..cycles {
            for _ in 0..1000 {
                let t = l.tick_theta();
                let a = [t.c_k, t.c_d, t.k_p, t.k_d];
                let c: f64 = (0..4)
                    .map(|j| ((a[j] - target[j]) / (j as f64 + 1.0)).powi(2))
                    .sum();
                l.tick(r(c));
            }
            l.heel_strike();
        }
    }

    #[test]
    fn the_schedule_is_warm_up_then_k_noisy_then_one_noiseless() {
        let mut l = Learner::new(defaults(), Theta::default(), 0.001, 1.0, 1);
        assert_eq!(l.kind(), CycleKind::WarmUp);
        let mut kinds = Vec::new();
        for _ in 0..11 {
            l.tick(r(1.0));
            let (rec, _) = l.heel_strike();
            kinds.push(rec.map(|r| r.kind));
        }
        use CycleKind::*;
        assert_eq!(kinds[0], None);
        assert_eq!(
            &kinds[1..6],
            &[
                Some(Noisy(0)),
                Some(Noisy(1)),
                Some(Noisy(2)),
                Some(Noisy(3)),
                Some(Noiseless)
            ]
        );
        assert_eq!(l.history().len(), 2);
    }

    #[test]
    fn learning_lowers_the_evaluated_cost_and_respects_the_bounds() {
        for algorithm in [Algorithm::Pi2, Algorithm::PiBB] {
            // h = 10 (the common PI² choice); the paper's h = 1/λ = 1.11 learns this task
            // too, but slowly (16621 → 14180 over 40 updates for pi2).
            let update = Pi2Params {
                temperature_h: 10.0,
                ..Pi2Params::default()
            };
            let p = LearnParams {
                algorithm,
                update,
                sigma: [0.5, 0.5, 5.0, 0.5],
                sigma_decay: 1.0,
                eta: 0.0,
                tolerance: 0.0,
                ..defaults()
            };
            let mut l = Learner::new(
                p,
                Theta {
                    c_k: 0.5,
                    c_d: 0.5,
                    k_p: 5.0,
                    k_d: 0.5,
                },
                0.001,
                1.0,
                2,
            );
            walk(&mut l, 1 + 5 * 40, [3.0, 1.0, 60.0, 2.0]);
            let e = l.evaluations();
            assert_eq!(e.len(), 40);
            assert!(e[39] < 0.5 * e[0], "{algorithm:?}: {} → {}", e[0], e[39]);
            for u in l.history() {
                for j in 0..4 {
                    assert!(u.after[j] >= p.theta_min[j] && u.after[j] <= p.theta_max[j]);
                }
            }
        }
    }

    /// A walk of `cycles` cycles with a constant cost per tick; on the cycles for which
    /// `surprise(cycle)` is true the pilot's angle jumps by 0.3 rad (a pattern change: S ≫ b).
    fn flat_walk(l: &mut Learner, cycles: usize, surprise: impl Fn(usize) -> bool) {
        for k in 0..cycles {
            let h = if surprise(k) { 0.3 } else { 0.0 };
            for _ in 0..1000 {
                l.tick(CostSample {
                    r: 1.0,
                    theta_e: h,
                    theta_h: h,
                });
            }
            l.heel_strike();
        }
    }

    #[test]
    fn min_updates_keeps_a_flat_start_from_converging() {
        // A flat cost: the paper's rule fires at the third evaluation (3 updates).
        let paper = LearnParams {
            eta: 0.0,
            ..defaults()
        };
        let mut l = Learner::new(paper, Theta::default(), 0.001, 1.0, 3);
        flat_walk(&mut l, 1 + 5 * 8, |_| false);
        assert!(l.converged());
        assert_eq!(l.history().len(), 3);
        let late = LearnParams {
            min_updates: 6,
            ..paper
        };
        let mut l = Learner::new(late, Theta::default(), 0.001, 1.0, 3);
        flat_walk(&mut l, 1 + 5 * 8, |_| false);
        assert!(l.converged());
        assert_eq!(l.history().len(), 6);
    }

    #[test]
    fn converging_on_steady_evaluations_ignores_the_surprised_ones() {
        // Every evaluation (cycles 5, 10, …) is steady except that of the 2nd update (cycle
        // 10), which meets a pattern change (and so does the cycle before it: S compares
        // consecutive cycles). Costs are flat, so the 3rd steady evaluation converges.
        let p = LearnParams {
            eta: 0.0,
            baseline: 1.0,
            converge_on_steady: true,
            ..defaults()
        };
        let mut l = Learner::new(p, Theta::default(), 0.001, 1.0, 3);
        flat_walk(&mut l, 1 + 5 * 8, |k| k == 10);
        assert!(l.converged());
        assert_eq!(
            l.history().len(),
            4,
            "the surprised evaluation did not count"
        );
        // Without it the paper's rule converges at the 3rd evaluation, surprise or not.
        let mut l = Learner::new(
            LearnParams {
                converge_on_steady: false,
                ..p
            },
            Theta::default(),
            0.001,
            1.0,
            3,
        );
        flat_walk(&mut l, 1 + 5 * 8, |k| k == 10);
        assert_eq!(l.history().len(), 3);
    }

    #[test]
    fn cma_adapts_the_exploration_and_still_learns() {
        let p = LearnParams {
            algorithm: Algorithm::PiBB,
            adaptation: Adaptation::Cma,
            update: Pi2Params {
                temperature_h: 10.0,
                ..Pi2Params::default()
            },
            sigma: [0.5, 0.5, 5.0, 0.5],
            eta: 0.0,
            tolerance: 0.0,
            ..defaults()
        };
        let start = Theta {
            c_k: 0.5,
            c_d: 0.5,
            k_p: 5.0,
            k_d: 0.5,
        };
        let mut l = Learner::new(p, start, 0.001, 1.0, 2);
        walk(&mut l, 1 + 5 * 30, [3.0, 1.0, 60.0, 2.0]);
        let e = l.evaluations();
        assert!(e[29] < 0.5 * e[0], "{} → {}", e[0], e[29]);
        let (s, c) = (l.exploration().sigma(), l.exploration().covariance());
        assert_ne!(s, p.sigma, "the exploration adapted");
        for (sj, s0) in s.iter().zip(&p.sigma) {
            assert!(*sj >= p.sigma_floor * s0 - 1e-12 && *sj <= p.sigma_ceiling * s0 + 1e-12);
        }
        assert!(c[0][2] != 0.0, "correlations are learned");
    }

    #[test]
    fn a_cost_below_eta_ends_learning() {
        let p = LearnParams {
            eta: 1e9,
            ..defaults()
        };
        let mut l = Learner::new(p, Theta::default(), 0.001, 1.0, 3);
        walk(&mut l, 1 + 5 + 3, [1.0, 1.0, 1.0, 1.0]);
        assert!(l.converged());
        assert_eq!(l.history().len(), 1, "no update after convergence");
        assert_eq!(l.kind(), CycleKind::Noiseless);
    }

    #[test]
    fn the_guard_reverts_to_the_best_theta_after_a_much_worse_evaluation() {
        let p = LearnParams {
            eta: 0.0,
            tolerance: 0.0,
            guard_factor: 2.0,
            ..defaults()
        };
        let mut l = Learner::new(
            p,
            Theta {
                c_k: 1.0,
                c_d: 0.0,
                k_p: 10.0,
                k_d: 0.0,
            },
            0.001,
            1.0,
            5,
        );
        let cost = |l: &mut Learner, c: f64| {
            for _ in 0..1000 {
                l.tick(r(c));
            }
            l.heel_strike()
        };
        cost(&mut l, 0.0); // warm-up
        for _ in 0..4 {
            cost(&mut l, 1.0);
        }
        cost(&mut l, 1.0); // evaluation 1: the best, of the Θ after update 1
        let best = l.theta();
        for _ in 0..4 {
            cost(&mut l, 1.0);
        }
        let drifted = l.theta();
        assert_ne!(drifted, best);
        cost(&mut l, 3.0); // evaluation 2: three times worse
        assert_eq!(l.reverts(), 1);
        assert_eq!(l.theta(), best, "reverted to the best evaluated Θ");
        assert_eq!(l.best().unwrap().0, 50.0);
    }

    #[test]
    fn ticking_does_not_need_the_period_to_match() {
        // A cycle twice as long as expected puts its second half into the last step; a short
        // one leaves the last steps to copy their predecessor.
        let mut l = Learner::new(defaults(), Theta::default(), 0.001, 1.0, 4);
        l.heel_strike();
        for k in 0..400 {
            l.tick(r(k as f64));
        }
        let (rec, _) = l.heel_strike();
        assert!(rec.is_some());
        let c = l.last_cost().to_vec();
        assert_eq!(c.len(), 50);
        assert!(c[19] > 0.0 && c[20] == c[19] && c[49] == c[19], "{c:?}");
    }

    #[test]
    fn the_step_signal_differentiates_the_step_means_of_both_angles() {
        // θ_h = sin(2πt), θ_e = θ_h + 0.01: a constant offset, no velocity error, so every
        // step costs β₁ · 0.01²; noise on θ_h that averages out over a step barely adds.
        let mut l = Learner::new(LearnParams::default(), Theta::default(), 0.001, 1.0, 6);
        l.heel_strike();
        for k in 0..1000 {
            let t = k as f64 * 0.001;
            let wiggle = if k % 2 == 0 { 0.003 } else { -0.003 };
            let h = (std::f64::consts::TAU * t).sin();
            l.tick(CostSample {
                r: 0.0,
                theta_e: h + 0.01,
                theta_h: h + wiggle,
            });
        }
        let (rec, _) = l.heel_strike();
        assert!(rec.is_some());
        let c = l.last_cost().to_vec();
        for (k, v) in c.iter().enumerate() {
            assert!((v - 0.1).abs() < 0.02, "step {k}: {v}");
        }
        // The same offset with a velocity error: θ_e runs 10 % faster.
        for k in 0..1000 {
            let t = k as f64 * 0.001;
            let h = (std::f64::consts::TAU * t).sin();
            l.tick(CostSample {
                r: 0.0,
                theta_e: 1.1 * h,
                theta_h: h,
            });
        }
        let (rec, _) = l.heel_strike();
        let total = rec.unwrap().total;
        // Σ β₂ (0.1 · 2π cos)² over 50 steps = 50 · 500 · 0.01 · 4π² / 2 ≈ 4935, plus the
        // position term Σ β₁ (0.1 sin)² = 50 · 1000 · 0.01 / 2 = 250.
        assert!((total - 5185.0).abs() < 150.0, "{total}");
    }

    #[test]
    fn exploring_only_never_moves_theta() {
        let start = Theta {
            c_k: 1.0,
            c_d: 0.5,
            k_p: 10.0,
            k_d: 1.0,
        };
        let mut l = Learner::new(defaults(), start, 0.001, 1.0, 7).explore_only();
        walk(&mut l, 1 + 5 * 3, [3.0, 1.0, 60.0, 2.0]);
        assert_eq!(l.theta(), start);
        assert!(l.history().is_empty());
        assert_eq!(l.evaluations().len(), 3);
        assert_eq!(l.kind(), CycleKind::Noisy(0));
    }
}
