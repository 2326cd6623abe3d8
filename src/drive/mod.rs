//! Drive protocols: the wire formats and state machines of commercial motor drives, as plain
//! code (no I/O, no clock, no allocation per frame).
//!
//! `ccp run` speaks the project's own node protocol ([`crate::can::protocol`]) by default. Open
//! exoskeletons drive off-the-shelf actuators instead; this module holds their codecs so that a
//! drive task can translate the controller's torque commands and the drive's replies:
//!
//! | module | drive | what |
//! |---|---|---|
//! | [`ak_mit`] | CubeMars AK in MIT mode | model ranges (`schemas/ak_models.ron`), command packing, enter / exit / zero frames, replies filtered by the id in the payload, current-instead-of-torque firmware |
//! | [`cia402`] | CANopen CiA 402 drives in cyclic synchronous torque (maxon EPOS4, …) | NMT, SYNC, heartbeat, SDO expedited transfers and aborts, the start-up SDO sequence, the controlword / statusword state machine, PDOs, EMCY, SI scaling |
//! | [`plan`] | the run configuration's `drives` | one entry per joint, validated into a [`DrivePlan`]; `--drive`'s uniform set-up |
//! | [`host`] | the drive layer of `run` | per joint a drive task between the controller and the bus: commands to frames, replies to joint state, [`DriveFault`]s, start-up, safe state, shutdown |
//!
//! The frames, ids and ranges, with their sources, are in `schemas/drives.md`;
//! `tests/drive.rs` checks both codecs against implementations that are not ours
//! (TMotorCANControl and the Python `canopen` package).

pub mod ak_mit;
pub mod calibrate;
pub mod cia402;
pub mod host;
pub mod plan;

pub use host::{DriveBus, DriveFault, DriveKind, DrivePlan};
