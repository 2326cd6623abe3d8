//! # ccp — coupled cooperative primitives for lower-limb exoskeletons
//!
//! The library behind the `ccp` command-line toolkit: an implementation of "Learning physical
//! human–robot interaction with coupled cooperative primitives for a lower exoskeleton".
//! Each module holds one part of the method and does no file or terminal I/O; the `ccp`
//! binary's stages (in `cmd`) do that.
//!
//! | module | paper | what |
//! |---|---|---|
//! | [`dmp`] | Sec. II-A1, eqs (1)–(5) | discrete DMP, kernels, integrator, LWR / LS / RLS fits |
//! | [`gait`] | Sec. III-B2 | clinical gait curves and time series, walking-speed periods |
//! | [`model`] | — | the versioned RON artifact of fitted primitives |
//! | [`numeric`] | — | splines and error measures |

// Range checks are written `!(v > lo)` on purpose: NaN fails them (STYLE.md, practice 3).
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod cmd;
pub mod dmp;
pub mod gait;
pub mod model;
pub mod numeric;

/// The toolkit's version, recorded in every artifact it writes.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
