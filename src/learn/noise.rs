//! The exploration noise ε of the roll-outs and how it changes between updates.
//!
//! - `decay` (the paper's set-up, Table I): ε_j ~ N(0, σ_j²) independently per parameter, and
//!   σ is multiplied by `sigma_decay` after every update.
//! - `cma`: covariance matrix adaptation as in PI²-CMA / PI^BB-CMA (Stulp & Sigaud 2012).
//!   ε ~ N(0, C), drawn as L z with C = L Lᵀ (Cholesky) and z standard normal; after every
//!   update C ← (1 − `cma_rate`) C + `cma_rate` Σ_k P_k ε_k ε_kᵀ, the covariance of the
//!   exploration weighted by the update's own probabilities
//!   ([`super::pi2::weighted_covariance`]). C then points along the
//!   directions in which cheap roll-outs lay — here the correlated directions of the products
//!   c·k that alone enter eqs (6)–(8) — and narrows where the cost stops rewarding
//!   exploration. Stulp & Sigaud replace C outright (rate 1) with K = 10 roll-outs; with the
//!   paper's K = 4 and a sharp temperature, P concentrates on one roll-out and the estimate is
//!   nearly rank 1, so the default blends (rate 0.5). Each parameter's standard deviation
//!   √C_jj is then held within [`sigma_floor`, `sigma_ceiling`] × its initial σ_j by scaling
//!   its row and column (D C D stays positive semi-definite), so exploration neither collapses
//!   on a noisy cost nor grows into gains the bounds on Θ would clip anyway; a parameter with
//!   σ_j = 0 stays pinned. `sigma_decay` does not apply.
//!
//! C is estimated from the draws as drawn, not from the ε the bounds clamped them to: c_k
//! starts at its lower bound 0, where half the draws are clamped to ε = 0, and the covariance
//! of the clamped ε shrank C in every update (measured with it: online on the knee, cycle 5
//! mean 7.6 against `decay`'s 4.7 N·m; docs/learning.md).
//!
//! Both draw four standard normals per ε in the same order, and `decay` computes σ_j z_j
//! exactly as before the matrix existed, so seeded runs with `decay` are unchanged.
//!
//! [`Exploration::draw`] does not allocate; [`Exploration::adapt`] computes in the learner's
//! [`Workspace`] and does not allocate either once its buffers fit.
//!
//! [`sigma_floor`]: super::params::LearnParams::sigma_floor
//! [`sigma_ceiling`]: super::params::LearnParams::sigma_ceiling

pub use super::params::Adaptation;
use super::params::LearnParams;
use super::pi2::{weighted_covariance_in, Covariance, Rollout, UpdateError, Workspace, N_THETA};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// An exploration distribution as the Θ file keeps it between offline steps (`run --explore`
/// → `learn-ccp --mode update` → `run --explore --params …`), as dmpbbo's step-wise scripts
/// keep theirs: the SDs with `decay`, the covariance with `cma`. (`run --learn --params`
/// starts afresh from the configuration's σ: a new learning run, say of another pilot.)
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExplorationState {
    /// `decay` or `cma`: how it was adapted, and how it is drawn from.
    pub adaptation: Adaptation,
    /// Each parameter's SD (with `cma`: √C_jj).
    pub sigma: [f64; N_THETA],
    /// With `cma`: C.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<Covariance>,
}

impl ExplorationState {
    /// Checks it: finite, SDs ≥ 0, a covariance symmetric (to 10⁻⁹ of its scale) with
    /// non-negative diagonal (and only with `cma`), every value within ±1e12.
    pub fn validate(&self) -> Result<(), ExplorationError> {
        let ok = |v: f64| v.is_finite() && v.abs() <= 1e12;
        if !self.sigma.iter().all(|&s| ok(s) && s >= 0.0) {
            return Err(ExplorationError::Sigma(self.sigma));
        }
        match (self.adaptation, &self.covariance) {
            (Adaptation::Decay, Some(_)) => Err(ExplorationError::UnexpectedCovariance),
            (Adaptation::Cma, None) => Err(ExplorationError::MissingCovariance),
            (Adaptation::Cma, Some(c)) => {
                for a in 0..N_THETA {
                    if !(ok(c[a][a]) && c[a][a] >= 0.0) {
                        return Err(ExplorationError::Variance {
                            index: a,
                            value: c[a][a],
                        });
                    }
                    for b in 0..N_THETA {
                        // Symmetric up to rounding: the weighted sum forms c_ab and c_ba as
                        // (w ε_a) ε_b and (w ε_b) ε_a; the Cholesky factor reads the lower half.
                        let tol = 1e-9 * (c[a][a] * c[b][b]).abs().sqrt() + 1e-300;
                        if !ok(c[a][b]) || (c[a][b] - c[b][a]).abs() > tol {
                            return Err(ExplorationError::Asymmetric {
                                row: a,
                                col: b,
                                value: c[a][b],
                                transposed: c[b][a],
                            });
                        }
                    }
                }
                Ok(())
            }
            (Adaptation::Decay, None) => Ok(()),
        }
    }
}

/// An exploration state that [`ExplorationState::validate`] or [`Exploration::resume`] refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExplorationError {
    /// An SD is negative, not finite, or beyond ±1e12.
    #[error("exploration sigma must be finite numbers ≥ 0, got {0:?}")]
    Sigma([f64; N_THETA]),
    /// A covariance with `adaptation: decay`.
    #[error("exploration: a covariance belongs to `adaptation: cma`")]
    UnexpectedCovariance,
    /// `adaptation: cma` without its covariance.
    #[error("exploration: `adaptation: cma` needs its covariance")]
    MissingCovariance,
    /// A variance is negative, not finite, or beyond 1e12.
    #[error("exploration covariance[{index}][{index}] must be finite and ≥ 0, got {value}")]
    Variance {
        /// The diagonal entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// An entry is not finite, or differs from its transposed one beyond rounding.
    #[error("exploration covariance must be finite and symmetric, got [{row}][{col}] = {value} and [{col}][{row}] = {transposed}")]
    Asymmetric {
        /// Row of the entry.
        row: usize,
        /// Column of the entry.
        col: usize,
        /// `C[row][col]`.
        value: f64,
        /// `C[col][row]`.
        transposed: f64,
    },
    /// The state was adapted with another rule than the configuration's.
    #[error("the exploration was adapted with `{}`, the configuration's learning uses `{}`", kept.name(), configured.name())]
    OtherAdaptation {
        /// The state's adaptation.
        kept: Adaptation,
        /// The configuration's.
        configured: Adaptation,
    },
}

/// The exploration distribution of one joint's learner.
#[derive(Debug, Clone, PartialEq)]
pub struct Exploration {
    adaptation: Adaptation,
    /// The initial σ (the configuration's), which the bounds of `cma` refer to.
    sigma0: [f64; N_THETA],
    /// With `decay`: the current σ.
    sigma: [f64; N_THETA],
    /// With `cma`: C and its Cholesky factor L.
    cov: Covariance,
    chol: Covariance,
}

impl Exploration {
    /// The starting distribution: N(0, diag σ²) with the configured σ.
    pub fn new(p: &LearnParams) -> Self {
        let mut cov = [[0.0; N_THETA]; N_THETA];
        for (j, row) in cov.iter_mut().enumerate() {
            row[j] = p.sigma[j] * p.sigma[j];
        }
        Self {
            adaptation: p.adaptation,
            sigma0: p.sigma,
            sigma: p.sigma,
            chol: cholesky(&cov),
            cov,
        }
    }

    /// The distribution `state` left off at (a Θ file's), continued with the settings `p`. A
    /// state of the other adaptation is refused. A file is not trusted with the exploration's
    /// size: each SD is held within `sigma_ceiling` × the configuration's σ (and, with `cma`,
    /// above `sigma_floor` × it, as after every update); the bounds on Θ apply as always.
    pub fn resume(p: &LearnParams, state: &ExplorationState) -> Result<Self, ExplorationError> {
        state.validate()?;
        if state.adaptation != p.adaptation {
            return Err(ExplorationError::OtherAdaptation {
                kept: state.adaptation,
                configured: p.adaptation,
            });
        }
        let mut e = Self::new(p);
        match state.covariance {
            Some(c) => {
                e.cov = c;
                e.bound(p);
                e.chol = cholesky(&e.cov);
            }
            None => {
                e.sigma = std::array::from_fn(|j| state.sigma[j].min(p.sigma_ceiling * p.sigma[j]))
            }
        }
        Ok(e)
    }

    /// The distribution now, for the Θ file.
    pub fn state(&self) -> ExplorationState {
        ExplorationState {
            adaptation: self.adaptation,
            sigma: self.sigma(),
            covariance: (self.adaptation == Adaptation::Cma).then_some(self.cov),
        }
    }

    /// One ε before clamping to the bounds: σ_j z_j (`decay`) or L z (`cma`).
    pub fn draw(&self, rng: &mut ChaCha8Rng) -> [f64; N_THETA] {
        let z: [f64; N_THETA] = std::array::from_fn(|_| StandardNormal.sample(rng));
        match self.adaptation {
            Adaptation::Decay => std::array::from_fn(|j| self.sigma[j] * z[j]),
            Adaptation::Cma => {
                std::array::from_fn(|a| (0..=a).map(|b| self.chol[a][b] * z[b]).sum())
            }
        }
    }

    /// The change after an update from `rollouts` (explored around `theta`; `draws`: each
    /// one's ε per step as drawn, before clamping): σ decays, or C adapts to their weighted
    /// covariance.
    pub fn adapt(
        &mut self,
        ws: &mut Workspace,
        theta: &[f64; N_THETA],
        rollouts: &[Rollout],
        draws: &[Vec<[f64; N_THETA]>],
        p: &LearnParams,
    ) -> Result<(), UpdateError> {
        match self.adaptation {
            Adaptation::Decay => self.sigma.iter_mut().for_each(|s| *s *= p.sigma_decay),
            Adaptation::Cma => {
                let w = weighted_covariance_in(ws, p.algorithm, theta, rollouts, draws, &p.update)?;
                for (row, wrow) in self.cov.iter_mut().zip(&w) {
                    for (c, wv) in row.iter_mut().zip(wrow) {
                        *c = (1.0 - p.cma_rate) * *c + p.cma_rate * wv;
                    }
                }
                self.bound(p);
                self.chol = cholesky(&self.cov);
            }
        }
        Ok(())
    }

    /// Shrinks the exploration by `factor` (the guard's revert).
    pub fn shrink(&mut self, factor: f64) {
        self.sigma.iter_mut().for_each(|s| *s *= factor);
        self.cov
            .iter_mut()
            .flatten()
            .for_each(|c| *c *= factor * factor);
        self.chol.iter_mut().flatten().for_each(|l| *l *= factor);
    }

    /// Each parameter's current standard deviation.
    pub fn sigma(&self) -> [f64; N_THETA] {
        match self.adaptation {
            Adaptation::Decay => self.sigma,
            Adaptation::Cma => std::array::from_fn(|j| self.cov[j][j].max(0.0).sqrt()),
        }
    }

    /// The current covariance (diag σ² with `decay`).
    pub fn covariance(&self) -> Covariance {
        match self.adaptation {
            Adaptation::Decay => std::array::from_fn(|a| {
                std::array::from_fn(|b| {
                    if a == b {
                        self.sigma[a] * self.sigma[a]
                    } else {
                        0.0
                    }
                })
            }),
            Adaptation::Cma => self.cov,
        }
    }

    /// Holds √C_jj within [floor, ceiling] × σ0_j by scaling row and column j; pinned
    /// parameters (σ0_j = 0) keep a zero row and column.
    fn bound(&mut self, p: &LearnParams) {
        for j in 0..N_THETA {
            let s0 = self.sigma0[j];
            let s = self.cov[j][j].max(0.0).sqrt();
            let (lo, hi) = (p.sigma_floor * s0, p.sigma_ceiling * s0);
            if s0 == 0.0 || s == 0.0 || !s.is_finite() {
                for k in 0..N_THETA {
                    self.cov[j][k] = 0.0;
                    self.cov[k][j] = 0.0;
                }
                self.cov[j][j] = lo * lo;
                continue;
            }
            let f = s.clamp(lo, hi) / s;
            for k in 0..N_THETA {
                self.cov[j][k] *= f;
                self.cov[k][j] *= f;
            }
        }
    }
}

/// The lower Cholesky factor L of a positive semi-definite C (L Lᵀ = C): a pivot at or below
/// 10⁻¹² of its diagonal entry (a direction C does not explore, or one already spanned) gets a
/// zero column.
pub fn cholesky(c: &Covariance) -> Covariance {
    let mut l = [[0.0; N_THETA]; N_THETA];
    for j in 0..N_THETA {
        let d = c[j][j] - (0..j).map(|k| l[j][k] * l[j][k]).sum::<f64>();
        if !(d > 1e-12 * c[j][j]) || d <= 0.0 {
            continue;
        }
        let ljj = d.sqrt();
        l[j][j] = ljj;
        for i in j + 1..N_THETA {
            let s = c[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            l[i][j] = s / ljj;
        }
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn cma() -> LearnParams {
        LearnParams {
            adaptation: Adaptation::Cma,
            sigma: [1.0, 0.5, 0.0, 2.0],
            ..LearnParams::default()
        }
    }

    #[test]
    fn a_kept_state_resumes_exactly_and_bad_ones_are_refused() {
        let p = cma();
        let mut e = Exploration::new(&p);
        let draws = vec![vec![[1.0, 0.5, 0.0, -1.0]; 50]; 2];
        let rollouts: Vec<Rollout> = (0..2)
            .map(|k| Rollout {
                eps: draws[k].clone(),
                cost: vec![k as f64; 50],
            })
            .collect();
        e.adapt(&mut Workspace::default(), &[0.0; 4], &rollouts, &draws, &p)
            .unwrap();
        let state = e.state();
        let resumed = Exploration::resume(&p, &state).unwrap();
        assert_eq!(resumed.state(), state);
        assert_eq!(
            resumed.draw(&mut ChaCha8Rng::seed_from_u64(1)),
            e.draw(&mut ChaCha8Rng::seed_from_u64(1))
        );
        let decay = LearnParams::default();
        let err = Exploration::resume(&decay, &state).unwrap_err().to_string();
        assert!(err.contains("adapted with `cma`"), "{err}");
        let mut bad = state;
        bad.covariance.as_mut().unwrap()[0][1] += 1.0;
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("symmetric"));
        let mut bad = state;
        bad.sigma[2] = f64::NAN;
        assert!(bad.validate().is_err());
        let mut bad = state;
        bad.covariance = None;
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("needs its covariance"));
        let d = Exploration::new(&decay).state();
        assert_eq!(
            (d.adaptation, d.sigma, d.covariance),
            (Adaptation::Decay, decay.sigma, None)
        );
        // A file cannot widen the exploration beyond the configuration's ceiling.
        let wide = ExplorationState {
            sigma: [1e6; 4],
            ..d
        };
        let r = Exploration::resume(&decay, &wide).unwrap().sigma();
        assert_eq!(r, decay.sigma.map(|s| s * decay.sigma_ceiling));
        let mut wide = state;
        let big = [
            [1e6, 0.0, 0.0, 0.0],
            [0.0, 1e6, 0.0, 0.0],
            [0.0; 4],
            [0.0, 0.0, 0.0, 1e6],
        ];
        wide.covariance = Some(big);
        let r = Exploration::resume(&p, &wide).unwrap().sigma();
        for j in [0, 1, 3] {
            assert!((r[j] - p.sigma_ceiling * p.sigma[j]).abs() < 1e-12, "{r:?}");
        }
    }

    #[test]
    fn the_cholesky_factor_reproduces_the_matrix_and_skips_a_pinned_parameter() {
        let c = [
            [4.0, 1.0, 0.0, 0.6],
            [1.0, 2.0, 0.0, 0.3],
            [0.0, 0.0, 0.0, 0.0],
            [0.6, 0.3, 0.0, 1.0],
        ];
        let l = cholesky(&c);
        for a in 0..4 {
            for b in 0..4 {
                let v: f64 = (0..4).map(|k| l[a][k] * l[b][k]).sum();
                assert!((v - c[a][b]).abs() < 1e-12, "({a},{b}): {v} vs {}", c[a][b]);
            }
        }
        assert!(l[2].iter().all(|&v| v == 0.0) && l.iter().all(|row| row[2] == 0.0));
    }

    #[test]
    fn decay_draws_sigma_times_the_normals_in_order() {
        let p = LearnParams::default();
        let e = Exploration::new(&p);
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
        let got = e.draw(&mut a);
        let want: [f64; N_THETA] = std::array::from_fn(|j| {
            let z: f64 = StandardNormal.sample(&mut b);
            p.sigma[j] * z
        });
        assert_eq!(got, want);
    }

    #[test]
    fn cma_draws_have_the_adapted_covariance_and_keep_pinned_parameters_pinned() {
        let p = cma();
        let mut e = Exploration::new(&p);
        // Roll-outs along one correlated direction, the cheapest most extreme.
        let dir = [1.0, 0.5, 0.0, -1.0];
        let rollouts: Vec<Rollout> = (0..4)
            .map(|k| {
                let s = 0.5 + k as f64 * 0.5;
                Rollout {
                    eps: vec![dir.map(|d| d * s); 50],
                    cost: vec![10.0 - k as f64; 50],
                }
            })
            .collect();
        let p = LearnParams {
            algorithm: super::super::pi2::Algorithm::PiBB,
            ..p
        };
        let draws: Vec<_> = rollouts.iter().map(|r| r.eps.clone()).collect();
        e.adapt(
            &mut Workspace::default(),
            &[0.0; N_THETA],
            &rollouts,
            &draws,
            &p,
        )
        .unwrap();
        let c = e.covariance();
        // c_k and k_d became negatively correlated, c_k and c_d positively.
        assert!(c[0][3] < 0.0 && c[0][1] > 0.0, "{c:?}");
        assert_eq!(c[2], [0.0; N_THETA]);
        // The sample covariance of many draws matches C.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let n = 20_000;
        let mut m = [[0.0; N_THETA]; N_THETA];
        for _ in 0..n {
            let d = e.draw(&mut rng);
            assert_eq!(d[2], 0.0);
            for a in 0..4 {
                for b in 0..4 {
                    m[a][b] += d[a] * d[b] / n as f64;
                }
            }
        }
        for a in 0..4 {
            for b in 0..4 {
                let tol = 0.05 * (c[a][a] * c[b][b]).sqrt() + 1e-12;
                assert!(
                    (m[a][b] - c[a][b]).abs() < tol,
                    "({a},{b}) {} vs {}",
                    m[a][b],
                    c[a][b]
                );
            }
        }
    }

    #[test]
    fn cma_keeps_each_sd_within_its_floor_and_ceiling() {
        let p = LearnParams {
            algorithm: super::super::pi2::Algorithm::PiBB,
            cma_rate: 1.0,
            ..cma()
        };
        let huge = Rollout {
            eps: vec![[100.0, 100.0, 0.0, 100.0]; 50],
            cost: vec![1.0; 50],
        };
        let tiny = Rollout {
            eps: vec![[1e-9, 1e-9, 0.0, 1e-9]; 50],
            cost: vec![1.0; 50],
        };
        let mut e = Exploration::new(&p);
        let d = vec![huge.eps.clone(), huge.eps.clone()];
        e.adapt(
            &mut Workspace::default(),
            &[0.0; 4],
            &[huge.clone(), huge],
            &d,
            &p,
        )
        .unwrap();
        let s = e.sigma();
        for j in [0, 1, 3] {
            assert!((s[j] - p.sigma_ceiling * p.sigma[j]).abs() < 1e-9, "{s:?}");
        }
        let d = vec![tiny.eps.clone(), tiny.eps.clone()];
        e.adapt(
            &mut Workspace::default(),
            &[0.0; 4],
            &[tiny.clone(), tiny],
            &d,
            &p,
        )
        .unwrap();
        let s = e.sigma();
        for j in [0, 1, 3] {
            assert!((s[j] - p.sigma_floor * p.sigma[j]).abs() < 1e-9, "{s:?}");
        }
        assert_eq!(s[2], 0.0);
    }
}
