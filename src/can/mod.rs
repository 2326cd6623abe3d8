//! CAN frames, the `Bus` trait, AUTOSAR E2E profile 1 protection and the node protocol.
