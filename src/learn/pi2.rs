//! PI² — policy improvement with path integrals — for Θ = [c_k, c_d, k_p, k_d] (Sec. II-C,
//! Table I, eqs 9–17), and its black-box variant PI^BB.
//!
//! # The paper's update (`pi2`)
//! K noisy gait cycles (roll-outs) are run with Θ + ε_t, where ε_t is drawn afresh at each of
//! the ρ normalised time steps of the cycle (Table I line 4). Each cycle's immediate costs r_t
//! (eq 11) are averaged onto the same ρ steps. Then, per roll-out k and step i:
//!
//! ```text
//! M_{i,k} = H⁻¹ G_i G_iᵀ / (G_iᵀ H⁻¹ G_i)                                   (12)
//! S_{i,k} = Σ_{j=i}^{ρ−1} r_{j,k} + ½ Σ_{j=i}^{ρ−1} (Θ + M_{j,k} ε_{j,k})ᵀ H (Θ + M_{j,k} ε_{j,k})   (13)
//! P_{i,k} = exp(−h (S_{i,k} − min_k S_{i,k}) / (max_k S_{i,k} − min_k S_{i,k})) / Σ_k …   (14)
//! ΔΘ_i   = Σ_k P_{i,k} M_{i,k} ε_{i,k}                                        (15)
//! [ΔΘ]_j = Σ_i (ρ − i) G_{j,i} [ΔΘ_i]_j / Σ_i (ρ − i) G_{j,i}                    (16)
//! Θ ← Θ + ΔΘ
//! ```
//!
//! and one noiseless cycle gives the trajectory cost R = Σ_i r_i (17).
//!
//! # Where the paper is ambiguous, and what we chose
//! - **Eqs (9)–(10)** define an action a_t = G_tᵀ(Θ + ε_t), one scalar mixing four parameters of
//!   different units. We do not form that scalar: Θ + ε_t is applied as it is (each parameter
//!   in its own place in eqs 6–8), and G_t — n = 4 normalised Gaussians of eq (4) spaced evenly
//!   over the ρ steps, one per parameter — serves only where PI² needs a basis: the projection
//!   (12) and the time weighting (16), which thereby make parameter j learn mostly from the part
//!   of the cycle where its basis function is active. This is the paper's algorithm read
//!   literally with a per-parameter basis; [`Algorithm::PiBB`] drops the basis altogether.
//! - **Eq (13)**'s second sum mixes indices (`… M_{t_j,k} ε_{t_j,k})ᵀ H (Θ + M_{t_i,k} ε_{t_i,k})`,
//!   from j = i + 1). We use the standard form of Theodorou et al. (2010): the same j in both
//!   factors, summed from j = i.
//! - **λ** is called a discount factor (Table II: 0.9) but acts in (14) as a temperature. With
//!   the usual normalisation of S to [0, 1] per step ("λ is set automatically", Sec. II-C), the
//!   exponent's scale is h = 1/λ = 1.11 for the paper's λ — flat weights, slow but safe. The
//!   common PI² choice is h = 10 (Stulp & Sigaud 2012); `temperature_h` sets it.
//! - **H**: "a positive semidefinite weight matrix". M does not depend on a scalar H = c·I, so we
//!   use H = c·I with c = `control_cost` (default 0: the tracking cost alone decides).
//!
//! # PI^BB (`pibb`)
//! Stulp & Sigaud (2012): one constant ε_k per roll-out, total costs R_k, weights
//! P_k = exp(−h (R_k − min R)/(max R − min R)) / Σ, and Θ ← Σ_k P_k (Θ + ε_k) — reward-weighted
//! averaging, no basis and no time weighting. It is the better-behaved variant when the cost of
//! a cycle depends on Θ as a whole, which it does here.
//!
//! # References
//! - Theodorou, Buchli, Schaal. A generalized path integral control approach to reinforcement
//!   learning. JMLR 11, 2010.
//! - Stulp, Sigaud. Path integral policy improvement with covariance matrix adaptation. ICML 2012.

use crate::invalid::InvalidValue;
/// Number of parameters in Θ.
pub const N_THETA: usize = 4;

/// Which update rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algorithm {
    /// The paper's PI² (per-step noise, eqs 12–16).
    Pi2,
    /// PI^BB (constant noise per roll-out, weights from total cost).
    PiBB,
}

impl Algorithm {
    /// Its name on the command line and in files (`pi2`, `pibb`).
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Pi2 => "pi2",
            Algorithm::PiBB => "pibb",
        }
    }

    /// The update rule called `name`.
    pub fn parse(name: &str) -> Result<Self, InvalidValue> {
        match name {
            "pi2" => Ok(Algorithm::Pi2),
            "pibb" => Ok(Algorithm::PiBB),
            other => Err(InvalidValue::UnknownName {
                what: "update rule",
                value: other.to_string(),
                expected: "pi2, pibb",
            }),
        }
    }
}

/// Settings of the update (Table II defaults).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Pi2Params {
    /// ρ, normalised time steps per cycle (Table II: 50).
    pub steps: usize,
    /// K, noisy roll-outs per update (Table II: 4).
    pub rollouts: usize,
    /// h, the exponent's scale in eq (14) (1/λ with the paper's λ = 0.9).
    pub temperature_h: f64,
    /// c of H = c·I in eq (13).
    pub control_cost: f64,
}

impl Default for Pi2Params {
    fn default() -> Self {
        Self {
            steps: 50,
            rollouts: 4,
            temperature_h: 1.0 / 0.9,
            control_cost: 0.0,
        }
    }
}

impl Pi2Params {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        let count = |field: &str, value: usize, expected| InvalidValue::CountOutOfRange {
            field: field.to_string(),
            value: value as u64,
            expected,
        };
        if !(2..=10_000).contains(&self.steps) {
            return Err(count("learning.steps", self.steps, "2 to 10000"));
        }
        if !(2..=1000).contains(&self.rollouts) {
            return Err(count("learning.rollouts", self.rollouts, "2 to 1000"));
        }
        InvalidValue::positive("learning.temperature_h", self.temperature_h)?;
        InvalidValue::non_negative("learning.control_cost", self.control_cost)
    }
}

/// One roll-out: the exploration and the immediate cost at each of the ρ steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    /// ε at each step (constant over the steps for PI^BB).
    pub eps: Vec<[f64; N_THETA]>,
    /// r at each step (eq 11, averaged over the step).
    pub cost: Vec<f64>,
}

impl Rollout {
    /// R = Σ r (eq 17).
    pub fn total_cost(&self) -> f64 {
        self.cost.iter().sum()
    }
}

/// The basis G of eq (10): `steps` rows of `N_THETA` normalised Gaussian activations, one
/// Gaussian per parameter, centres evenly over the steps, each a standard deviation of half a
/// spacing wide.
pub fn basis(steps: usize) -> Vec<[f64; N_THETA]> {
    let spacing = (steps - 1) as f64 / (N_THETA - 1) as f64;
    let width = 0.5 * spacing;
    (0..steps)
        .map(|i| {
            let mut g = [0.0; N_THETA];
            for (j, v) in g.iter_mut().enumerate() {
                let d = (i as f64 - j as f64 * spacing) / width;
                *v = (-0.5 * d * d).exp();
            }
            let s: f64 = g.iter().sum();
            g.iter_mut().for_each(|v| *v /= s);
            g
        })
        .collect()
}

/// Normalised exponential weights of eq (14) over `costs` (uniform when all are equal).
pub fn weights(costs: &[f64], h: f64) -> Vec<f64> {
    let mut out = vec![0.0; costs.len()];
    weights_into(costs, h, &mut out);
    out
}

/// [`weights`] into `out` (the length of `costs`), without allocating.
pub fn weights_into(costs: &[f64], h: f64, out: &mut [f64]) {
    let (lo, hi) = costs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &c| {
            (a.min(c), b.max(c))
        });
    let span = hi - lo;
    for (o, &c) in out.iter_mut().zip(costs) {
        *o = if span > 0.0 {
            (-h * (c - lo) / span).exp()
        } else {
            1.0
        };
    }
    let sum: f64 = out.iter().sum();
    out.iter_mut().for_each(|w| *w /= sum);
}

/// Why an update could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UpdateError {
    /// Fewer roll-outs than two.
    #[error("an update needs at least 2 roll-outs, got {0}")]
    TooFewRollouts(usize),
    /// A roll-out has the wrong number of steps.
    #[error("roll-out {index} has {got} steps, expected {expected}")]
    Steps {
        /// Roll-out index.
        index: usize,
        /// Its steps.
        got: usize,
        /// ρ.
        expected: usize,
    },
    /// A cost or ε is not finite.
    #[error("roll-out {0} has a non-finite cost or exploration value")]
    NotFinite(usize),
}

fn check(rollouts: &[Rollout], steps: usize) -> Result<(), UpdateError> {
    if rollouts.len() < 2 {
        return Err(UpdateError::TooFewRollouts(rollouts.len()));
    }
    for (k, r) in rollouts.iter().enumerate() {
        if r.eps.len() != steps || r.cost.len() != steps {
            return Err(UpdateError::Steps {
                index: k,
                got: r.cost.len().min(r.eps.len()),
                expected: steps,
            });
        }
        let finite =
            r.cost.iter().all(|c| c.is_finite()) && r.eps.iter().flatten().all(|e| e.is_finite());
        if !finite {
            return Err(UpdateError::NotFinite(k));
        }
    }
    Ok(())
}

/// The buffers of an update, so that the online learner updates without allocating: sized
/// for ρ steps and K roll-outs on construction, grown (allocating) only when an update has
/// more roll-outs or steps than any before it.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    /// The basis G of eq (10) for `g.len()` steps.
    g: Vec<[f64; N_THETA]>,
    /// M_{i,k} ε_{i,k}, `[k][i]`.
    me: Vec<Vec<[f64; N_THETA]>>,
    /// Cost-to-go S_{i,k} of eq (13), `[k][i]`.
    s: Vec<Vec<f64>>,
    /// P_{i,k} of eq (14), `[i][k]`.
    probs: Vec<Vec<f64>>,
    /// One step's S over the roll-outs, and the roll-outs' totals.
    col: Vec<f64>,
    /// P^BB's weights.
    w: Vec<f64>,
}

impl Workspace {
    /// Buffers for updates of `rollouts` roll-outs of `steps` steps.
    pub fn new(steps: usize, rollouts: usize) -> Self {
        let mut ws = Self::default();
        ws.fit(steps, rollouts);
        ws
    }

    fn fit(&mut self, steps: usize, k: usize) {
        if self.g.len() != steps {
            self.g = basis(steps);
        }
        if self.me.len() < k {
            self.me.resize(k, Vec::new());
            self.s.resize(k, Vec::new());
        }
        for (m, s) in self.me.iter_mut().zip(&mut self.s) {
            m.resize(steps, [0.0; N_THETA]);
            s.resize(steps, 0.0);
        }
        if self.probs.len() < steps {
            self.probs.resize(steps, Vec::new());
        }
        for p in &mut self.probs {
            if p.len() < k {
                p.resize(k, 0.0);
            }
        }
        if self.col.len() < k {
            self.col.resize(k, 0.0);
            self.w.resize(k, 0.0);
        }
    }

    /// M ε of eq (12) for every roll-out and step (H = c·I, so H⁻¹ cancels), then the
    /// probabilities P_{i,k} of eq (14) from the cost-to-go of eq (13).
    fn probabilities(&mut self, theta: &[f64; N_THETA], rollouts: &[Rollout], p: &Pi2Params) {
        let rho = p.steps;
        let k = rollouts.len();
        self.fit(rho, k);
        for (r, m) in rollouts.iter().zip(&mut self.me) {
            for ((o, e), gi) in m.iter_mut().zip(&r.eps).zip(&self.g) {
                let gg: f64 = gi.iter().map(|v| v * v).sum();
                let ge: f64 = gi.iter().zip(e).map(|(a, b)| a * b).sum();
                for (oj, gv) in o.iter_mut().zip(gi) {
                    *oj = gv * ge / gg;
                }
            }
        }
        for ((r, m), out) in rollouts.iter().zip(&self.me).zip(&mut self.s) {
            let mut acc = 0.0;
            for i in (0..rho).rev() {
                let ctl: f64 = theta
                    .iter()
                    .zip(&m[i])
                    .map(|(t, v)| (t + v) * (t + v))
                    .sum();
                acc += r.cost[i] + 0.5 * p.control_cost * ctl;
                out[i] = acc;
            }
        }
        for i in 0..rho {
            for (c, sk) in self.col[..k].iter_mut().zip(&self.s) {
                *c = sk[i];
            }
            weights_into(&self.col[..k], p.temperature_h, &mut self.probs[i][..k]);
        }
    }

    /// P^BB's weights from the roll-outs' total costs, into `w[..K]`.
    fn total_weights(&mut self, rollouts: &[Rollout], p: &Pi2Params) {
        let k = rollouts.len();
        self.fit(p.steps, k);
        for (c, r) in self.col[..k].iter_mut().zip(rollouts) {
            *c = r.total_cost();
        }
        weights_into(&self.col[..k], p.temperature_h, &mut self.w[..k]);
    }
}

/// The paper's update, eqs (12)–(16): ΔΘ from the roll-outs around `theta`.
pub fn pi2_update(
    theta: &[f64; N_THETA],
    rollouts: &[Rollout],
    p: &Pi2Params,
) -> Result<[f64; N_THETA], UpdateError> {
    pi2_update_in(
        &mut Workspace::new(p.steps, rollouts.len()),
        theta,
        rollouts,
        p,
    )
}

/// [`pi2_update`] in the buffers of `ws` (no allocation once they fit).
pub fn pi2_update_in(
    ws: &mut Workspace,
    theta: &[f64; N_THETA],
    rollouts: &[Rollout],
    p: &Pi2Params,
) -> Result<[f64; N_THETA], UpdateError> {
    check(rollouts, p.steps)?;
    let rho = p.steps;
    ws.probabilities(theta, rollouts, p);
    let k = rollouts.len();
    // Per step: ΔΘ_i (15); then the time average (16).
    let (mut num, mut den) = ([0.0; N_THETA], [0.0; N_THETA]);
    for (i, pk) in ws.probs[..rho].iter().enumerate() {
        let mut d = [0.0; N_THETA];
        for (w, m) in pk[..k].iter().zip(&ws.me) {
            for (dj, mj) in d.iter_mut().zip(&m[i]) {
                *dj += w * mj;
            }
        }
        let tw = (rho - i) as f64;
        for j in 0..N_THETA {
            num[j] += tw * ws.g[i][j] * d[j];
            den[j] += tw * ws.g[i][j];
        }
    }
    let mut out = [0.0; N_THETA];
    for j in 0..N_THETA {
        out[j] = num[j] / den[j];
    }
    Ok(out)
}

/// A 4 × 4 covariance matrix of Θ's exploration.
pub type Covariance = [[f64; N_THETA]; N_THETA];

/// The reward-weighted covariance of the exploration (PI²-CMA and PI^BB-CMA, Stulp & Sigaud
/// 2012): Σ_k P_k d_k d_kᵀ for PI^BB (P_k from the total costs, as in its update), and for the
/// paper's PI² the same per step with the probabilities of eq (14), time-averaged with the
/// weights ρ − i of eq (16): Σ_i (ρ − i) Σ_k P_{i,k} d_{i,k} d_{i,k}ᵀ / Σ_i (ρ − i). The
/// probabilities come from the roll-outs (their ε and costs); d is `draws` — roll-out k's
/// exploration per step as drawn, before the bounds clamped it (the clamped ε of a Θ at its
/// bound would shrink the estimate every update) — not projected by M, so the matrix
/// estimates where in Θ-space the cheap roll-outs were aimed.
pub fn weighted_covariance(
    algorithm: Algorithm,
    theta: &[f64; N_THETA],
    rollouts: &[Rollout],
    draws: &[Vec<[f64; N_THETA]>],
    p: &Pi2Params,
) -> Result<Covariance, UpdateError> {
    let mut ws = Workspace::new(p.steps, rollouts.len());
    weighted_covariance_in(&mut ws, algorithm, theta, rollouts, draws, p)
}

/// [`weighted_covariance`] in the buffers of `ws`.
pub fn weighted_covariance_in(
    ws: &mut Workspace,
    algorithm: Algorithm,
    theta: &[f64; N_THETA],
    rollouts: &[Rollout],
    draws: &[Vec<[f64; N_THETA]>],
    p: &Pi2Params,
) -> Result<Covariance, UpdateError> {
    check(rollouts, p.steps)?;
    for (k, d) in draws.iter().enumerate() {
        if d.len() != p.steps {
            return Err(UpdateError::Steps {
                index: k,
                got: d.len(),
                expected: p.steps,
            });
        }
    }
    if draws.len() != rollouts.len() {
        return Err(UpdateError::Steps {
            index: draws.len(),
            got: 0,
            expected: p.steps,
        });
    }
    let mut c = [[0.0; N_THETA]; N_THETA];
    let mut add = |w: f64, e: &[f64; N_THETA]| {
        for a in 0..N_THETA {
            for b in 0..N_THETA {
                c[a][b] += w * e[a] * e[b];
            }
        }
    };
    let k = rollouts.len();
    match algorithm {
        Algorithm::PiBB => {
            ws.total_weights(rollouts, p);
            for (w, d) in ws.w[..k].iter().zip(draws) {
                add(*w, &d[0]);
            }
        }
        Algorithm::Pi2 => {
            let rho = p.steps;
            ws.probabilities(theta, rollouts, p);
            let norm: f64 = (0..rho).map(|i| (rho - i) as f64).sum();
            for (i, pk) in ws.probs[..rho].iter().enumerate() {
                let tw = (rho - i) as f64 / norm;
                for (w, d) in pk[..k].iter().zip(draws) {
                    add(tw * w, &d[i]);
                }
            }
        }
    }
    Ok(c)
}

/// PI^BB: ΔΘ = Σ_k P_k ε_k with P_k from the total costs (ε_k is the roll-out's constant noise,
/// its first step's ε).
pub fn pibb_update(rollouts: &[Rollout], p: &Pi2Params) -> Result<[f64; N_THETA], UpdateError> {
    pibb_update_in(&mut Workspace::new(p.steps, rollouts.len()), rollouts, p)
}

/// [`pibb_update`] in the buffers of `ws`.
pub fn pibb_update_in(
    ws: &mut Workspace,
    rollouts: &[Rollout],
    p: &Pi2Params,
) -> Result<[f64; N_THETA], UpdateError> {
    check(rollouts, p.steps)?;
    ws.total_weights(rollouts, p);
    let mut d = [0.0; N_THETA];
    for (wk, r) in ws.w[..rollouts.len()].iter().zip(rollouts) {
        for (dj, e) in d.iter_mut().zip(&r.eps[0]) {
            *dj += wk * e;
        }
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const TARGET: [f64; N_THETA] = [2.0, -1.0, 0.5, 3.0];

    /// A toy task: the cost of a step is the squared distance of the step's parameters to a
    /// target, so the optimum is known.
    fn rollout(theta: &[f64; N_THETA], eps: Vec<[f64; N_THETA]>) -> Rollout {
        let cost = eps
            .iter()
            .map(|e| {
                (0..N_THETA)
                    .map(|j| (theta[j] + e[j] - TARGET[j]).powi(2))
                    .sum()
            })
            .collect();
        Rollout { eps, cost }
    }

    fn distance(t: &[f64; N_THETA]) -> f64 {
        (0..N_THETA)
            .map(|j| (t[j] - TARGET[j]).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    #[test]
    fn the_basis_is_normalised_and_each_parameter_owns_a_part_of_the_cycle() {
        let g = basis(50);
        assert!(g
            .iter()
            .all(|row| (row.iter().sum::<f64>() - 1.0).abs() < 1e-12));
        // Neighbouring centres are two standard deviations apart: an end kernel holds
        // 1/(1 + e^-2) = 0.88 of the weight at its centre, an inner one 1/(1 + 2e^-2) = 0.79.
        assert!((g[0][0] - 1.0 / (1.0 + (-2.0f64).exp())).abs() < 1e-3 && g[49][3] > 0.85);
        assert!(g[16][1] > 0.75 && g[33][2] > 0.75);
    }

    #[test]
    fn weights_favour_the_cheapest_and_are_uniform_for_ties() {
        let w = weights(&[3.0, 1.0, 2.0], 10.0);
        assert!(w[1] > w[2] && w[2] > w[0]);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert_eq!(weights(&[5.0, 5.0], 10.0), [0.5, 0.5]);
    }

    fn learn(algorithm: Algorithm, h: f64, updates: usize) -> f64 {
        let p = Pi2Params {
            temperature_h: h,
            ..Pi2Params::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let noise = Normal::new(0.0, 0.5).unwrap();
        let mut theta = [0.0; N_THETA];
        for _ in 0..updates {
            let rollouts: Vec<Rollout> = (0..p.rollouts)
                .map(|_| {
                    let eps: Vec<[f64; N_THETA]> = match algorithm {
                        Algorithm::Pi2 => (0..p.steps)
                            .map(|_| std::array::from_fn(|_| noise.sample(&mut rng)))
                            .collect(),
                        Algorithm::PiBB => {
                            let e: [f64; N_THETA] = std::array::from_fn(|_| noise.sample(&mut rng));
                            vec![e; p.steps]
                        }
                    };
                    rollout(&theta, eps)
                })
                .collect();
            let d = match algorithm {
                Algorithm::Pi2 => pi2_update(&theta, &rollouts, &p).unwrap(),
                Algorithm::PiBB => pibb_update(&rollouts, &p).unwrap(),
            };
            for j in 0..N_THETA {
                theta[j] += d[j];
            }
        }
        distance(&theta)
    }

    #[test]
    fn pi2_moves_towards_the_optimum() {
        let start = distance(&[0.0; N_THETA]);
        let d = learn(Algorithm::Pi2, 10.0, 200);
        assert!(
            d < 0.3 * start,
            "PI²: {d} from the optimum (started {start})"
        );
    }

    #[test]
    fn pibb_converges_to_the_optimum() {
        let start = distance(&[0.0; N_THETA]);
        let d = learn(Algorithm::PiBB, 10.0, 100);
        assert!(
            d < 0.15 * start,
            "PI^BB: {d} from the optimum (started {start})"
        );
    }

    #[test]
    fn the_papers_temperature_learns_more_slowly_than_h_10() {
        let paper = learn(Algorithm::PiBB, 1.0 / 0.9, 30);
        let sharp = learn(Algorithm::PiBB, 10.0, 30);
        assert!(sharp < paper, "h = 10: {sharp}, h = 1/0.9: {paper}");
    }

    #[test]
    fn the_weighted_covariance_weights_the_draws_by_the_rollouts_costs() {
        let p = Pi2Params {
            temperature_h: 10.0,
            ..Pi2Params::default()
        };
        // Two roll-outs whose executed ε were clamped to 0 in c_k; the draws were ±2.
        let cheap = Rollout {
            eps: vec![[0.0, 1.0, 0.0, 0.0]; 50],
            cost: vec![1.0; 50],
        };
        let dear = Rollout {
            eps: vec![[0.0, -1.0, 0.0, 0.0]; 50],
            cost: vec![2.0; 50],
        };
        let draws = vec![
            vec![[2.0, 1.0, 0.0, 0.0]; 50],
            vec![[-2.0, -1.0, 0.0, 0.0]; 50],
        ];
        let rollouts = [cheap, dear];
        let w = weights(&[50.0, 100.0], 10.0);
        for alg in [Algorithm::PiBB, Algorithm::Pi2] {
            let c = weighted_covariance(alg, &[0.0; 4], &rollouts, &draws, &p).unwrap();
            // Both draws are ±[2, 1]: the covariance is [2, 1][2, 1]ᵀ whatever the weights
            // (they sum to 1), and the clamped ε (zero in c_k) play no part.
            assert!(
                (c[0][0] - 4.0).abs() < 1e-12 && (c[0][1] - 2.0).abs() < 1e-12,
                "{alg:?}: {c:?}"
            );
            assert_eq!(c[2], [0.0; 4]);
        }
        // The weights are the update's: P^BB's of the total costs.
        assert!(w[0] > 0.99);
        let lopsided = vec![
            vec![[2.0, 0.0, 0.0, 0.0]; 50],
            vec![[0.0, 0.0, 0.0, 10.0]; 50],
        ];
        let c = weighted_covariance(Algorithm::PiBB, &[0.0; 4], &rollouts, &lopsided, &p).unwrap();
        assert!((c[0][0] - 4.0 * w[0]).abs() < 1e-12 && (c[3][3] - 100.0 * w[1]).abs() < 1e-12);
        assert!(
            weighted_covariance(Algorithm::PiBB, &[0.0; 4], &rollouts, &lopsided[..1], &p).is_err()
        );
    }

    #[test]
    fn zero_noise_gives_no_update() {
        let p = Pi2Params::default();
        let r = vec![rollout(&[0.0; N_THETA], vec![[0.0; N_THETA]; 50]); 4];
        assert_eq!(pi2_update(&[0.0; N_THETA], &r, &p).unwrap(), [0.0; N_THETA]);
        assert_eq!(pibb_update(&r, &p).unwrap(), [0.0; N_THETA]);
    }

    #[test]
    fn bad_rollouts_are_refused() {
        let p = Pi2Params::default();
        let good = rollout(&[0.0; N_THETA], vec![[0.1; N_THETA]; 50]);
        assert_eq!(
            pibb_update(std::slice::from_ref(&good), &p),
            Err(UpdateError::TooFewRollouts(1))
        );
        let mut short = good.clone();
        short.cost.pop();
        assert!(matches!(
            pi2_update(&[0.0; 4], &[good.clone(), short], &p),
            Err(UpdateError::Steps { index: 1, .. })
        ));
        let mut nan = good.clone();
        nan.cost[3] = f64::NAN;
        assert_eq!(
            pibb_update(&[good, nan], &p),
            Err(UpdateError::NotFinite(1))
        );
    }

    /// A worked example of eqs (12)–(16): 3 roll-outs of 5 steps around a Θ with all four
    /// components non-zero, exploration and costs that differ per step (so that P changes from
    /// step to step), a control cost and h = 2. Every intermediate — G, M ε, S, P, ΔΘ_i — and
    /// the result are compared to 1e-12 with an independent implementation of the equations in
    /// plain Python (`tests/python/pi2_reference.py`, standard library only), run here.
    #[test]
    fn a_worked_example_matches_an_independent_implementation_to_1e_12() {
        let theta = [1.5, -0.4, 20.0, 0.8];
        let eps: Vec<Vec<[f64; N_THETA]>> = (0..3)
            .map(|k| {
                (0..5)
                    .map(|i| {
                        let (k, i) = (k as f64, i as f64);
                        [
                            0.3 * (k - 1.0) + 0.05 * i,
                            -0.2 * k + 0.1 * (i - 2.0).powi(2),
                            2.0 * (1.3 * k + 0.7 * i).sin(),
                            0.1 * (k + 1.0) * (i - 1.5),
                        ]
                    })
                    .collect()
            })
            .collect();
        let cost: Vec<Vec<f64>> = vec![
            vec![1.0, 0.5, 2.0, 0.25, 3.0],
            vec![0.2, 2.5, 0.75, 1.5, 0.1],
            vec![4.0, 0.0, 1.25, 0.5, 2.0],
        ];
        let p = Pi2Params {
            steps: 5,
            rollouts: 3,
            temperature_h: 2.0,
            control_cost: 0.01,
        };
        let rollouts: Vec<Rollout> = eps
            .iter()
            .zip(&cost)
            .map(|(e, c)| Rollout {
                eps: e.clone(),
                cost: c.clone(),
            })
            .collect();
        let problem = serde_json::json!({
            "theta": theta, "eps": eps, "cost": cost, "h": 2.0, "control_cost": 0.01,
        });
        let want = python_reference(&problem);
        let mut ws = Workspace::new(5, 3);
        let got = pi2_update_in(&mut ws, &theta, &rollouts, &p).unwrap();
        let close = |a: f64, b: &serde_json::Value, what: &str| {
            let b = b.as_f64().unwrap();
            assert!((a - b).abs() <= 1e-12, "{what}: {a} vs Python's {b}");
        };
        for i in 0..5 {
            for j in 0..N_THETA {
                close(ws.g[i][j], &want["G"][i][j], &format!("G[{i}][{j}]"));
                for k in 0..3 {
                    close(
                        ws.me[k][i][j],
                        &want["Me"][k][i][j],
                        &format!("Mε[{k}][{i}][{j}]"),
                    );
                }
            }
            for k in 0..3 {
                close(ws.s[k][i], &want["S"][k][i], &format!("S[{k}][{i}]"));
                close(ws.probs[i][k], &want["P"][i][k], &format!("P[{i}][{k}]"));
            }
            // Eq (15) from the workspace's P and M ε, against Python's ΔΘ_i.
            for j in 0..N_THETA {
                let d: f64 = (0..3).map(|k| ws.probs[i][k] * ws.me[k][i][j]).sum();
                close(d, &want["dtheta_i"][i][j], &format!("ΔΘ_{i}[{j}]"));
            }
        }
        for j in 0..N_THETA {
            close(got[j], &want["dtheta"][j], &format!("ΔΘ[{j}]"));
        }
        // The example is not degenerate: P differs between steps, and every ΔΘ_j moves.
        assert!((ws.probs[0][1] - ws.probs[1][1]).abs() > 0.3);
        assert!(got.iter().all(|d| d.abs() > 1e-3), "{got:?}");
    }

    /// `tests/python/pi2_reference.py` on `problem`.
    fn python_reference(problem: &serde_json::Value) -> serde_json::Value {
        use std::io::Write;
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/pi2_reference.py");
        let mut child = std::process::Command::new("python3")
            .arg(script)
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("python3 (the reference implementation of the worked example)");
        child
            .stdin
            .take()
            .unwrap()
            .write_all(problem.to_string().as_bytes())
            .unwrap();
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "{script} failed");
        serde_json::from_slice(&out.stdout).unwrap()
    }
}
