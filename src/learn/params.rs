//! The settings of online learning (`run --learn`, the run configuration's `learning`): the
//! update rule and its temperature, the schedule (Table I: K roll-outs, ρ steps), how a step's
//! cost is formed, the exploration and its adaptation, bounds, convergence and the guard. Plain
//! data with its validation; the learner is `schedule`, the costs `costs`, the exploration
//! `noise`.

use super::pi2::{Algorithm, Pi2Params, N_THETA};
use crate::invalid::InvalidValue;

/// How the exploration changes between updates (`learn::noise`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Adaptation {
    /// σ × `sigma_decay` after every update.
    #[default]
    Decay,
    /// Reward-weighted covariance matrix adaptation.
    Cma,
}

impl Adaptation {
    /// Its name in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Adaptation::Decay => "decay",
            Adaptation::Cma => "cma",
        }
    }
}

/// How each normalised step's immediate cost (eq 11) is formed (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CostSignal {
    /// Eq (11) on the step means of θ_e and θ_h, velocities differentiated from them.
    Step,
    /// The mean of the per-tick eq (11) with the filtered derivatives.
    Tick,
}

/// Settings of the learning schedule.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnParams {
    /// `pi2` (the paper's) or `pibb`.
    pub algorithm: Algorithm,
    /// How a step's immediate cost is formed.
    pub cost_signal: CostSignal,
    /// ρ, K, h, H of the update.
    pub update: Pi2Params,
    /// b of the comparable-roll-out weighting 1 / (1 + S/b), S the pilot's surprise (module
    /// doc); 0 uses the raw costs, as the paper does.
    pub baseline: f64,
    /// Exploration standard deviation of [c_k, c_d, k_p, k_d].
    pub sigma: [f64; N_THETA],
    /// σ is multiplied by this after every update (with `adaptation: decay`).
    pub sigma_decay: f64,
    /// How the exploration changes between updates: `decay` (σ × `sigma_decay`) or `cma`
    /// (covariance matrix adaptation, [`super::noise`]).
    pub adaptation: Adaptation,
    /// With `cma`: the weight of the new roll-outs' covariance, C ← (1 − rate) C + rate Σ P ε εᵀ.
    pub cma_rate: f64,
    /// With `cma`: no parameter's SD falls below this fraction of its initial σ.
    pub sigma_floor: f64,
    /// With `cma`: no parameter's SD grows beyond this multiple of its initial σ.
    pub sigma_ceiling: f64,
    /// Lower bounds of Θ.
    pub theta_min: [f64; N_THETA],
    /// Upper bounds of Θ.
    pub theta_max: [f64; N_THETA],
    /// η: an evaluation with R below it ends learning (Sec. III-B2).
    pub eta: f64,
    /// Relative tolerance of "the last three evaluations are at the best".
    pub tolerance: f64,
    /// No convergence by the tolerance rule before this many updates (0: the paper's rule as
    /// it stands). Three similar evaluations around the starting Θ otherwise end learning
    /// before it has moved (measured on `sim:hualex` from Θ = 0: a hip converged after 3
    /// updates at c_k ≈ 3.6 while the other hip learned c_k ≈ 30). η still applies.
    pub min_updates: usize,
    /// Only *steady* evaluations count for the tolerance rule: those whose pilot surprise S
    /// is at most the `baseline` b (cost weight ≥ ½). With pattern changes in the walk a
    /// noiseless cycle that meets one costs ten to a hundred times a steady one whatever Θ
    /// is, so "the last three within tolerance of the best" compares the pilot, not Θ.
    /// Needs `baseline` > 0; false is the paper's rule.
    pub converge_on_steady: bool,
    /// Guard: an evaluation worse than `guard_factor` × the best so far reverts Θ to the best
    /// Θ and shrinks σ by `guard_shrink` (0 disables the guard).
    pub guard_factor: f64,
    /// σ is multiplied by this when the guard reverts.
    pub guard_shrink: f64,
}

impl Default for LearnParams {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::Pi2,
            cost_signal: CostSignal::Step,
            baseline: 0.0,
            update: Pi2Params::default(),
            sigma: [0.5, 0.1, 10.0, 0.5],
            sigma_decay: 0.98,
            adaptation: Adaptation::Decay,
            cma_rate: 0.5,
            sigma_floor: 0.1,
            sigma_ceiling: 2.0,
            theta_min: [0.0; N_THETA],
            theta_max: [10.0, 5.0, 200.0, 20.0],
            eta: 10.0,
            tolerance: 0.05,
            min_updates: 0,
            converge_on_steady: false,
            guard_factor: 0.0,
            guard_shrink: 0.5,
        }
    }
}

impl LearnParams {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), LearnParamsError> {
        self.update.validate()?;
        for j in 0..N_THETA {
            let (s, lo, hi) = (self.sigma[j], self.theta_min[j], self.theta_max[j]);
            InvalidValue::non_negative(format_args!("learning.sigma[{j}]"), s)?;
            if !(lo <= hi && lo.is_finite() && hi.is_finite()) {
                return Err(LearnParamsError::Bounds {
                    index: j,
                    min: lo,
                    max: hi,
                });
            }
        }
        InvalidValue::non_negative("learning.baseline", self.baseline)?;
        InvalidValue::unit("learning.sigma_decay", self.sigma_decay)?;
        InvalidValue::unit("learning.cma_rate", self.cma_rate)?;
        if !(self.sigma_floor >= 0.0
            && self.sigma_floor <= 1.0
            && self.sigma_ceiling >= 1.0
            && self.sigma_ceiling.is_finite())
        {
            return Err(LearnParamsError::SigmaBounds {
                floor: self.sigma_floor,
                ceiling: self.sigma_ceiling,
            });
        }
        if !(self.eta >= 0.0
            && self.tolerance >= 0.0
            && self.eta.is_finite()
            && self.tolerance.is_finite())
        {
            return Err(LearnParamsError::Convergence {
                eta: self.eta,
                tolerance: self.tolerance,
            });
        }
        Ok(())
    }
}

/// Learning settings that [`LearnParams::validate`] refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LearnParamsError {
    /// One value out of its range.
    #[error(transparent)]
    Value(#[from] InvalidValue),
    /// A bound on Θ is not finite, or the lower is above the upper.
    #[error("learning.theta_min[{index}] ({min}) must be finite and ≤ theta_max[{index}] ({max})")]
    Bounds {
        /// The component of Θ.
        index: usize,
        /// `theta_min[index]`.
        min: f64,
        /// `theta_max[index]`.
        max: f64,
    },
    /// The exploration's floor or ceiling is out of range.
    #[error("learning.sigma_floor must be in [0, 1] and learning.sigma_ceiling a finite number ≥ 1, got {floor} and {ceiling}")]
    SigmaBounds {
        /// `sigma_floor`.
        floor: f64,
        /// `sigma_ceiling`.
        ceiling: f64,
    },
    /// The convergence thresholds are negative or not finite.
    #[error("learning.eta and learning.tolerance must be finite numbers ≥ 0")]
    Convergence {
        /// `eta`.
        eta: f64,
        /// `tolerance`.
        tolerance: f64,
    },
}
