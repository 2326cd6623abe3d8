//! Simulated platforms on which the paper's experiments run: the pilot's imposed motion
//! ([`pilot`]), the single-DOF knee platform ([`knee`]), and their sensors ([`sensors`]).

pub mod bus;
pub mod drives;
pub mod faults;
pub mod hualex;
pub mod knee;
pub mod pilot;
pub mod population;
pub mod profile;
pub mod sensors;
pub mod split;
