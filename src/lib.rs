//! # ccp — coupled cooperative primitives for lower-limb exoskeletons
//!
//! The library behind the `ccp` command-line toolkit: an implementation of "Learning physical
//! human–robot interaction with coupled cooperative primitives for a lower exoskeleton".
//! Each module holds one part of the method and does no file or terminal I/O; the `ccp`
//! binary's stages (`src/cmd/`, part of the binary, not of this library) do that.
//!
//! | module | paper | what |
//! |---|---|---|
//! | [`dmp`] | Sec. II-A1, eqs (1)–(5) | discrete DMP, kernels, integrator, LWR / LS / RLS fits |
//! | [`gait`] | Sec. III-B2 | clinical gait curves and time series, walking-speed periods |
//! | [`model`] | — | the versioned RON artifact of fitted primitives |
//! | [`numeric`] | — | splines and error measures |
//! | [`sim`] | Sec. III-A1, III-B | pilot protocols, knee platform, sensors |
//! | [`control`] | eqs (6)–(8), Sec. II-B | motion hierarchy (DMP-HIL, CCP, feedback), low level, safety |
//! | [`theta`] | eqs (6)–(8) | the Θ artifact `ccp_params` |
//! | [`learn`] | Sec. II-C, eqs (9)–(17) | PI², PI^BB, the online schedule, replay learning |
//! | [`can`] | Sec. III-B1 | CAN frames, E2E protection, the node protocol, field buses |
//! | [`drive`] | — | commercial drive protocols: CubeMars AK (MIT mode), CANopen CiA 402 (CST) |
//! | [`session`] | — | MCAP sessions: writer thread, reader, schemas |
//! | [`platform`] | Sec. III-A, III-B | the knee platform and the exoskeleton: joints, primitives, bus nodes |
//! | [`runtime`] | — | the control loop: tick, learning hand-off, stop policy, logging, summary |
//! | [`rt`] | — | absolute deadlines, SCHED_FIFO, timing statistics of the wall-clock loop |
//! | [`report`] | Sec. III | the paper's tables and figures from sessions |
//! | [`invalid`], [`ron_error`] | — | errors shared by the checks: a value out of range, a name outside a set, an artifact's kind or version, a RON syntax error |
//!
//! # Example: fit a primitive to one cycle and roll it out
//!
//! ```
//! use ccp::dmp::{fit, fit::reproduction, DmpParams, FitOptions, Integrator, Kernels, Solver};
//!
//! // One 1.1 s cycle of a knee-like curve, sampled every 2 % of the cycle.
//! let times: Vec<f64> = (0..=50).map(|i| 1.1 * i as f64 / 50.0).collect();
//! let knee: Vec<f64> = times.iter().map(|t| 0.5 - 0.4 * (std::f64::consts::TAU * t / 1.1).cos()).collect();
//!
//! let params = DmpParams::default(); // Table II: α_z = 4, β_z = 1, α_x = 2
//! let opts = FitOptions { params, kernels: Kernels::paper(25, params.alpha_x)?, solver: Solver::Ls };
//! let dmp = fit(&opts, &times, &knee)?;
//! assert!(reproduction(&dmp, &times, &knee)?.nmse < 1e-4);
//!
//! // Integrate at 1 kHz: after one period the phase is e^{-α_x}.
//! let mut it = Integrator::new(dmp, 0.001)?;
//! for _ in 0..1100 {
//!     it.step();
//! }
//! assert!((it.state().phase - (-2.0f64).exp()).abs() < 1e-9);
//! assert!((it.state().y - knee[50]).abs() < 1e-3);
//! # Ok::<(), ccp::dmp::DmpError>(())
//! ```

// Range checks are written `!(v > lo)` on purpose: NaN fails them (STYLE.md, practice 3).
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod can;
pub mod config;
pub mod control;
pub mod dmp;
pub mod drive;
pub mod gait;
pub mod invalid;
pub mod learn;
pub mod model;
pub mod numeric;
pub mod phase;
pub mod platform;
pub mod report;
pub mod ron_error;
pub mod rt;
pub mod runtime;
pub mod sensor;
pub mod session;
pub mod sim;
pub mod theta;

/// The toolkit's version, recorded in every artifact it writes.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// [`VERSION`] with the git commit of the build (`build.rs`): `0.1.0+git.<12 hex digits>`,
/// `.dirty` appended when the sources differed from that commit; plain [`VERSION`] when the
/// commit is unknown (built outside git). `ccp --version` prints it and every session records
/// it as its `toolkit_version`.
pub const FULL_VERSION: &str = env!("CCP_FULL_VERSION");

/// The git commit the toolkit was built from (40 hex digits), when known.
pub const GIT_COMMIT: Option<&str> = match env!("CCP_GIT_COMMIT").len() {
    0 => None,
    _ => Some(env!("CCP_GIT_COMMIT")),
};
