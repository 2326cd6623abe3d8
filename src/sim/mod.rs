//! Simulated platforms: the single-DOF knee and the 4-joint HUALEX-like exoskeleton.
