//! Controllers: the motion hierarchy of each joint ([`primitive`]: DMP-HIL, CCP, feedback), the
//! low-level controller that tracks it ([`lowlevel`]), and the safety supervisor ([`safety`]).

pub mod lowlevel;
pub mod primitive;
pub mod runner;
pub mod safety;
pub mod tap;
