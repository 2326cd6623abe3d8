//! The discrete dynamic movement primitive of the paper, eqs (1)–(5), in velocity form:
//!
//! ```text
//! τ ż = α_z (β_z (g − y) − z)           (1)
//! τ ẏ = z + f(x)                         (2)
//! f(x) = Σ w_i Ψ_i(x) / Σ Ψ_i(x) · x     (3)
//! Ψ_i(x) = exp(−h_i (x − c_i)²)          (4)
//! τ ẋ = −α_x x,  x(0) = 1                (5)
//! ```
//!
//! The forcing term enters the *velocity* equation (as in Ijspeert, Nakanishi & Schaal 2002,
//! the paper's ref. 10), so z is not τẏ: it is the state of a first-order filter of g − y, and the
//! forcing term carries the demonstrated velocity. Because x is still e^{−α_x} = 0.135 at the end
//! of a cycle (α_x = 2), f can carry a non-zero end velocity, which a gait cycle has.
//!
//! A primitive starts at y(0) = y₀ and z(0) = 0 (so the whole initial velocity is carried by
//! f(1)/τ). Module map: [`kernels`] holds eqs (3)–(4), [`integrate`] the time stepping of
//! (1), (2) and (5), [`mod@fit`] the regression of the weights w_i (LWR, least squares and the
//! incremental recursive least squares).
//!
//! # References
//! - Ijspeert, Nakanishi, Schaal. Movement imitation with nonlinear dynamical systems in
//!   humanoid robots. ICRA 2002.
//! - Schaal, Atkeson. Constructive incremental learning from only local information.
//!   Neural Computation 10(8), 1998 (locally weighted regression).

mod batch;
pub mod fit;
pub mod integrate;
pub mod kernels;

pub use fit::{fit, FitOptions, Fitter, ForcingTargets, Rls, Solver};
pub use integrate::{Integrator, State};
pub use kernels::Kernels;

use thiserror::Error;

/// What is wrong with a primitive's parameters or data.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum DmpError {
    /// A primitive needs at least one kernel.
    #[error("the number of kernels must be at least 1")]
    NoKernels,
    /// A value that must be finite and positive (or just finite) is not.
    #[error("{0} must be a finite positive number, got {1}")]
    Invalid(&'static str, f64),
    /// A value that must be finite is not.
    #[error("{0} must be finite, got {1}")]
    NotFinite(&'static str, f64),
    /// Two lists that must have one entry per kernel differ in length.
    #[error("{0}: expected {1} entries (one per kernel), got {2}")]
    Lengths(&'static str, usize, usize),
    /// Too little data for the number of kernels.
    #[error("{samples} samples cannot determine {kernels} kernel weights (need at least as many samples as kernels)")]
    TooFewSamples {
        /// Samples given.
        samples: usize,
        /// Kernels asked for.
        kernels: usize,
    },
    /// The regression could not be solved.
    #[error("the least-squares system is singular ({0})")]
    Singular(&'static str),
}

/// The constants of eqs (1), (2) and (5). The default is the paper's Table II.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DmpParams {
    /// α_z of eq (1).
    pub alpha_z: f64,
    /// β_z of eq (1); α_z = 4β_z makes the transformation system critically damped.
    pub beta_z: f64,
    /// α_x of eq (5).
    pub alpha_x: f64,
}

impl Default for DmpParams {
    fn default() -> Self {
        Self {
            alpha_z: 4.0,
            beta_z: 1.0,
            alpha_x: 2.0,
        }
    }
}

impl DmpParams {
    /// Checks that every constant is finite and positive.
    pub fn validate(&self) -> Result<(), DmpError> {
        positive("alpha_z", self.alpha_z)?;
        positive("beta_z", self.beta_z)?;
        positive("alpha_x", self.alpha_x)?;
        Ok(())
    }
}

pub(crate) fn positive(name: &'static str, v: f64) -> Result<f64, DmpError> {
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(DmpError::Invalid(name, v))
    }
}

pub(crate) fn finite(name: &'static str, v: f64) -> Result<f64, DmpError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(DmpError::NotFinite(name, v))
    }
}

/// One joint's primitive: constants, kernels, weights, start, goal and period. Angles in rad.
#[derive(Debug, Clone, PartialEq)]
pub struct Dmp {
    params: DmpParams,
    kernels: Kernels,
    weights: Vec<f64>,
    start_rad: f64,
    goal_rad: f64,
    period_s: f64,
}

impl Dmp {
    /// A validated primitive; τ is the cycle period.
    pub fn new(
        params: DmpParams,
        kernels: Kernels,
        weights: Vec<f64>,
        start_rad: f64,
        goal_rad: f64,
        period_s: f64,
    ) -> Result<Self, DmpError> {
        params.validate()?;
        if weights.len() != kernels.len() {
            return Err(DmpError::Lengths("weights", kernels.len(), weights.len()));
        }
        if let Some(&w) = weights.iter().find(|w| !w.is_finite()) {
            return Err(DmpError::NotFinite("weight", w));
        }
        Ok(Self {
            params,
            kernels,
            weights,
            start_rad: finite("start", start_rad)?,
            goal_rad: finite("goal", goal_rad)?,
            period_s: positive("period", period_s)?,
        })
    }

    /// The constants α_z, β_z, α_x.
    pub fn params(&self) -> DmpParams {
        self.params
    }
    /// The kernels.
    pub fn kernels(&self) -> &Kernels {
        &self.kernels
    }
    /// The weights w_i.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }
    /// y₀ in rad.
    pub fn start_rad(&self) -> f64 {
        self.start_rad
    }
    /// g in rad.
    pub fn goal_rad(&self) -> f64 {
        self.goal_rad
    }
    /// τ in s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// The same primitive with another τ: temporal scaling, the shape is unchanged.
    pub fn with_period(mut self, period_s: f64) -> Result<Self, DmpError> {
        self.period_s = positive("period", period_s)?;
        Ok(self)
    }

    /// The same primitive with another start and goal (for the next gait cycle).
    pub fn with_start_goal(mut self, start_rad: f64, goal_rad: f64) -> Result<Self, DmpError> {
        self.start_rad = finite("start", start_rad)?;
        self.goal_rad = finite("goal", goal_rad)?;
        Ok(self)
    }

    /// Sets start, goal and period together, all or nothing (the next cycle after a refit).
    pub fn set_start_goal_period(
        &mut self,
        start_rad: f64,
        goal_rad: f64,
        period_s: f64,
    ) -> Result<(), DmpError> {
        let (y0, g, tau) = (
            finite("start", start_rad)?,
            finite("goal", goal_rad)?,
            positive("period", period_s)?,
        );
        (self.start_rad, self.goal_rad, self.period_s) = (y0, g, tau);
        Ok(())
    }

    /// Makes this primitive a copy of `other` in its own buffers (no allocation when the
    /// kernel counts match).
    pub fn copy_from(&mut self, other: &Dmp) {
        self.params = other.params;
        if self.kernels != other.kernels {
            self.kernels = other.kernels.clone();
        }
        self.weights.clone_from(&other.weights);
        (self.start_rad, self.goal_rad, self.period_s) =
            (other.start_rad, other.goal_rad, other.period_s);
    }

    /// Replaces the weights (after a refit), keeping the kernels.
    pub fn set_weights(&mut self, weights: &[f64]) -> Result<(), DmpError> {
        if weights.len() != self.weights.len() {
            return Err(DmpError::Lengths(
                "weights",
                self.weights.len(),
                weights.len(),
            ));
        }
        if let Some(&w) = weights.iter().find(|w| !w.is_finite()) {
            return Err(DmpError::NotFinite("weight", w));
        }
        self.weights.copy_from_slice(weights);
        Ok(())
    }

    /// f(x) and df/dx, eq (3).
    pub fn forcing(&self, x: f64) -> (f64, f64) {
        self.kernels.forcing(&self.weights, x)
    }

    /// The phase x(t) = exp(−α_x t/τ), the solution of eq (5).
    pub fn phase_at(&self, t_s: f64) -> f64 {
        (-self.params.alpha_x * t_s / self.period_s).exp()
    }
}
