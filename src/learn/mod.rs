//! Learning Θ = [c_k, c_d, k_p, k_d] of the coupled cooperative primitive (Sec. II-C): the
//! update rules ([`pi2`]: the paper's PI² and PI^BB), the online schedule inside `run`
//! ([`schedule`]), and whole learning runs over a recorded walk ([`replay`], `learn-ccp --mode
//! replay`).
//!
//! | module | what |
//! |---|---|
//! | [`params`] | the settings (`learning` in a run configuration) and their validation |
//! | [`pi2`] | PI² (eqs 12–16) and PI^BB: one update from K roll-outs |
//! | [`noise`] | the exploration ε and its adaptation (σ decay, covariance adaptation) |
//! | [`costs`] | eq (11) per tick, onto the cycle's ρ steps; the comparable-roll-out weight |
//! | [`cycle`] | the gait-cycle clock shared by online and replay learning |
//! | [`schedule`] | the Table I learner of one joint: roll-outs, update, evaluation, convergence |
//! | [`replay`] | learning runs over a recorded walk |

pub mod costs;
pub mod cycle;
pub mod noise;
pub mod offline;
pub mod params;
pub mod pi2;
pub mod replay;
pub mod schedule;
