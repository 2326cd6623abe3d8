//! Controllers: motion primitives (DMP, CCP, feedback), the low-level controller, the runner.
