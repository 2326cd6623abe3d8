//! CubeMars AK actuators in MIT mode: the per-model scaling table, command packing, the special
//! frames, reply decoding.
//!
//! MIT mode (named after the MIT Mini Cheetah drive it copies) carries one impedance command per
//! classic 8-byte frame, sent on the drive's CAN id:
//!
//! ```text
//! τ_motor = kp·(p_des − p) + kd·(v_des − v) + τ_ff
//! byte  0      1      2      3         4      5      6         7
//!       p[15:8] p[7:0] v[11:4] v[3:0]kp[11:8] kp[7:0] kd[11:4] kd[3:0]t[11:8] t[7:0]
//! ```
//!
//! Each field is a float mapped linearly onto an unsigned integer over its model's range,
//! `u = trunc((x − min)·(2^bits − 1)/(max − min))` after clamping into the range (the manual's
//! `float_to_uint`), and back with `x = u·(max − min)/(2^bits − 1) + min`. The drive answers
//! each frame with its state: the drive id in byte 0 (several drives may answer on the same CAN
//! id, so replies are told apart by that byte, [`AkCodec::decode_reply`]), then position (16
//! bits), velocity (12), torque (12), temperature and error code (absent in 6-byte replies).
//! Three payloads are commands of their own: enter motor mode `FF…FC`, exit motor mode `FF…FD`,
//! set the current position as zero `FF…FE`; [`AkCodec::encode_command`] never produces them.
//!
//! Some firmware takes (and reports) the q-axis current in amperes in the torque field instead
//! of N·m ([`Firmware::Current`]); the codec converts with the torque constant from the
//! configuration, so callers always speak N·m.
//!
//! The ranges come from `schemas/ak_models.ron` (with its sources and their disagreements);
//! `schemas/drives.md` documents the frames. Encoding and decoding do not allocate.
//!
//! # References
//! - CubeMars, *AK Series Actuator Driver Manual* V1.0.8, sec. 5.3 (MIT power mode).
//! - B. Katz, *A low cost modular actuator for dynamic robots*, MIT MS thesis, 2018 (the
//!   protocol's origin).

use serde::Deserialize;
use thiserror::Error;

use crate::can::load::Traffic;
use crate::can::{Frame, MAX_DLC};

/// The model table shipped with ccp (`schemas/ak_models.ron`).
pub const SHIPPED_MODELS: &str = include_str!("../../schemas/ak_models.ron");

/// The `format_version` of `ak_models` this toolkit reads.
pub const MODELS_FORMAT_VERSION: u32 = 1;

/// Last byte of the enter-motor-mode frame (`FF FF FF FF FF FF FF FC`).
pub const ENTER_MOTOR_MODE: u8 = 0xFC;
/// Last byte of the exit-motor-mode frame (`FF FF FF FF FF FF FF FD`).
pub const EXIT_MOTOR_MODE: u8 = 0xFD;
/// Last byte of the set-zero frame (`FF FF FF FF FF FF FF FE`).
pub const SET_ZERO: u8 = 0xFE;

/// Errors of the MIT-mode codec and its model table.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AkError {
    /// The model table is not valid RON or has fields of the wrong type.
    #[error("ak_models: {0}")]
    Table(String),
    /// The model table has a `format_version` or `kind` this ccp does not read.
    #[error("ak_models: {0}")]
    Version(String),
    /// A model's row has a value outside what the protocol can scale.
    #[error("ak_models: model {model}: {field} = {value} (expected {expected})")]
    BadRange {
        model: String,
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    /// The configuration names a model the table does not have.
    #[error("AK model {name:?} is not in the table (known: {known})")]
    UnknownModel { name: String, known: String },
    /// A drive id outside 1..=255: the reply names its drive in one byte, and 0 is the
    /// master's id by default.
    #[error("AK drive CAN id {0} is outside 1..=255 (the reply carries the id in one byte)")]
    BadCanId(u16),
    /// A torque constant that is not a positive finite number.
    #[error("AK torque constant {0} N·m/A is not a positive finite number")]
    BadTorqueConstant(f64),
    /// A command field is NaN or infinite.
    #[error("AK command field {field} is not a finite number ({value})")]
    NonFinite { field: &'static str, value: f64 },
    /// A reply with a length other than 6 or 8 bytes.
    #[error("AK reply on id 0x{id:03X} has {len} bytes (expected 6 or 8)")]
    ReplyLength { id: u16, len: usize },
    /// A command frame with a length other than 8 bytes (the simulated drive's side).
    #[error("AK command on id 0x{id:03X} has {len} bytes (expected 8)")]
    CommandLength { id: u16, len: usize },
}

/// A symmetric range `[-limit, limit]` or `[0, limit]` of one field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub min: f64,
    pub max: f64,
}

impl Range {
    /// `x` as an unsigned integer of `bits` bits over the range (clamped first; NaN is refused
    /// by the caller).
    pub fn to_uint(&self, x: f64, bits: u32) -> u16 {
        let top = f64::from((1u32 << bits) - 1);
        let q = (x.clamp(self.min, self.max) - self.min) * top / (self.max - self.min);
        // Truncation, as the manual's float_to_uint (the firmware decodes with the inverse);
        // a value within float noise (1e-9 LSB) of an integer is that integer, so that
        // decode → encode gives the same integer back.
        let n = q.round();
        if (q - n).abs() < 1e-9 {
            n as u16
        } else {
            q as u16
        }
    }

    /// The float an unsigned integer of `bits` bits stands for.
    pub fn from_uint(&self, u: u16, bits: u32) -> f64 {
        let top = f64::from((1u32 << bits) - 1);
        f64::from(u) * (self.max - self.min) / top + self.min
    }

    /// One least significant bit of a `bits`-bit field over this range.
    pub fn lsb(&self, bits: u32) -> f64 {
        (self.max - self.min) / f64::from((1u32 << bits) - 1)
    }
}

/// The scaling ranges of one AK model in MIT mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AkRanges {
    pub position_rad: Range,
    pub velocity_rad_s: Range,
    /// Torque in N·m, or current in A for [`Firmware::Current`] (the same field).
    pub torque: Range,
    pub kp: Range,
    pub kd: Range,
}

/// One row of `schemas/ak_models.ron`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AkModel {
    pub name: String,
    pub gear_ratio: f64,
    /// Position range ±this, rad (motor output shaft).
    pub position_rad: f64,
    /// Velocity range ±this, rad/s.
    pub velocity_rad_s: f64,
    /// Torque range ±this, N·m (or A for firmware that takes current).
    pub torque_nm: f64,
    /// Position gain range 0..this, N·m/rad.
    pub kp_max: f64,
    /// Velocity gain range 0..this, N·m·s/rad.
    pub kd_max: f64,
    /// Where the numbers come from.
    pub sources: String,
}

impl AkModel {
    /// The model's field ranges.
    pub fn ranges(&self) -> AkRanges {
        let sym = |l: f64| Range { min: -l, max: l };
        AkRanges {
            position_rad: sym(self.position_rad),
            velocity_rad_s: sym(self.velocity_rad_s),
            torque: sym(self.torque_nm),
            kp: Range {
                min: 0.0,
                max: self.kp_max,
            },
            kd: Range {
                min: 0.0,
                max: self.kd_max,
            },
        }
    }

    fn validate(&self) -> Result<(), AkError> {
        let fields = [
            ("gear_ratio", self.gear_ratio),
            ("position_rad", self.position_rad),
            ("velocity_rad_s", self.velocity_rad_s),
            ("torque_nm", self.torque_nm),
            ("kp_max", self.kp_max),
            ("kd_max", self.kd_max),
        ];
        for (field, value) in fields {
            // Written so that NaN fails.
            if !(value > 0.0 && value.is_finite()) {
                return Err(AkError::BadRange {
                    model: self.name.clone(),
                    field,
                    value,
                    expected: "a positive finite number",
                });
            }
        }
        Ok(())
    }
}

/// The table of AK models (`schemas/ak_models.ron`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AkModelTable {
    pub format_version: u32,
    pub kind: String,
    pub models: Vec<AkModel>,
}

impl AkModelTable {
    /// The table shipped with ccp.
    pub fn shipped() -> Self {
        // The shipped file is checked by the unit tests; a broken one is a build defect.
        Self::from_ron(SHIPPED_MODELS).expect("schemas/ak_models.ron is valid")
    }

    /// Parses and validates a table (a user's own, with their firmware's ranges).
    pub fn from_ron(text: &str) -> Result<Self, AkError> {
        let table: Self = ron::from_str(text)
            .map_err(|e| AkError::Table(crate::ron_error::describe(text, &e)))?;
        if table.kind != "ak_models" || table.format_version != MODELS_FORMAT_VERSION {
            return Err(AkError::Version(format!(
                "kind {:?} format_version {} is not supported (this ccp reads kind \"ak_models\" \
                 format_version {MODELS_FORMAT_VERSION})",
                table.kind, table.format_version
            )));
        }
        for m in &table.models {
            m.validate()?;
        }
        Ok(table)
    }

    /// The row of `name` (exact, e.g. `"AK80-9"`).
    pub fn get(&self, name: &str) -> Result<&AkModel, AkError> {
        self.models
            .iter()
            .find(|m| m.name == name)
            .ok_or_else(|| AkError::UnknownModel {
                name: name.to_string(),
                known: self
                    .models
                    .iter()
                    .map(|m| m.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }
}

/// What the drive's firmware carries in the torque field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Firmware {
    /// N·m at the output shaft (the manual's MIT mode).
    Torque,
    /// q-axis current in A; `torque = current · torque_constant_nm_per_a` at the output shaft.
    Current { torque_constant_nm_per_a: f64 },
}

/// One MIT-mode command, in SI at the drive's output shaft.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MitCommand {
    pub position_rad: f64,
    pub velocity_rad_s: f64,
    pub kp_nm_per_rad: f64,
    pub kd_nm_s_per_rad: f64,
    pub torque_ff_nm: f64,
}

impl MitCommand {
    /// Torque only: the drive's own PD off (kp = kd = 0), the host's low level decides.
    pub fn torque(torque_nm: f64) -> Self {
        Self {
            torque_ff_nm: torque_nm,
            ..Self::default()
        }
    }

    /// The drive's own PD (`mode: "drive-pd"`): the split of the host's command
    /// (`control::lowlevel::drive_pd`, joint coordinates) in the drive's coordinates, where
    /// drive angle = `sign` · (joint angle + `zero_offset_rad`) (`sign` −1 for an inverted
    /// joint). p_des and v_des are the reference mapped so; kp and kd are unchanged (the
    /// sign cancels in kp·(p_des − p)); t_ff turns with the joint.
    pub fn drive_pd(
        terms: &crate::control::lowlevel::DrivePdTerms,
        sign: f64,
        zero_offset_rad: f64,
    ) -> Self {
        Self {
            position_rad: sign * (terms.position_rad + zero_offset_rad),
            velocity_rad_s: sign * terms.velocity_rad_s,
            kp_nm_per_rad: terms.kp_nm_per_rad,
            kd_nm_s_per_rad: terms.kd_nms_per_rad,
            torque_ff_nm: sign * terms.torque_ff_nm,
        }
    }
}

/// How the host uses an AK drive in motor mode (`mode` of a `drives` entry).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AkMode {
    /// `torque` (the default): kp = kd = 0, the whole low level on the host, the torque in
    /// t_ff.
    Torque,
    /// `drive-pd`: the drive runs kp, kd (the configuration's `drive_kp`, `drive_kd`, within
    /// the model's ranges) on the reference; the rest of the host's law is t_ff.
    DrivePd {
        /// kp at full torque scale, N·m/rad.
        kp_nm_per_rad: f64,
        /// kd at full torque scale, N·m·s/rad.
        kd_nms_per_rad: f64,
    },
}

/// How far the torque a `drive-pd` drive reports may exceed the joint's limit τ_max before it
/// is a fault: the drive's PD reacts to its own encoder between the host's samples, so its
/// torque is not bounded by the host's saturation; beyond 1.1 τ_max it is no longer that.
pub const DRIVE_PD_TORQUE_MARGIN: f64 = 1.1;

/// The MIT command of a torque command `torque_nm` (joint side) computed against `r`: in
/// [`AkMode::DrivePd`], the split of `control::lowlevel::drive_pd` mapped to the drive by
/// [`MitCommand::drive_pd`]; in [`AkMode::Torque`], torque only.
pub fn drive_pd_command(
    mode: AkMode,
    torque_nm: f64,
    r: &crate::can::DriveReference,
    sign: f64,
    zero_offset_rad: f64,
) -> MitCommand {
    match mode {
        AkMode::Torque => MitCommand::torque(sign * torque_nm),
        AkMode::DrivePd {
            kp_nm_per_rad,
            kd_nms_per_rad,
        } => {
            let terms =
                crate::control::lowlevel::drive_pd(torque_nm, r, kp_nm_per_rad, kd_nms_per_rad);
            MitCommand::drive_pd(&terms, sign, zero_offset_rad)
        }
    }
}

/// The supervisor's check of a `drive-pd` drive's reply: its torque (joint side) beyond
/// [`DRIVE_PD_TORQUE_MARGIN`] × the joint's limit (`limit_nm`, from the controller's latest
/// reference) is [`crate::drive::host::DriveFault::TorqueAboveLimit`]. Torque mode: no check
/// (the host bounds every torque it sends).
pub fn drive_pd_torque_check(
    mode: AkMode,
    torque_nm: f64,
    limit_nm: Option<f64>,
) -> Option<crate::drive::host::DriveFault> {
    match (mode, limit_nm) {
        (AkMode::DrivePd { .. }, Some(limit))
            if torque_nm.abs() > DRIVE_PD_TORQUE_MARGIN * limit =>
        {
            Some(crate::drive::host::DriveFault::TorqueAboveLimit {
                torque_nm,
                limit_nm: limit,
            })
        }
        _ => None,
    }
}

impl AkRanges {
    /// Whether a command's p_des and v_des are inside the model's ranges (outside, the
    /// packing would clamp them and the drive would track another reference).
    pub fn holds_reference(&self, cmd: &MitCommand) -> bool {
        let inside = |r: &Range, x: f64| x >= r.min && x <= r.max;
        inside(&self.position_rad, cmd.position_rad)
            && inside(&self.velocity_rad_s, cmd.velocity_rad_s)
    }
}

/// What a drive frame of MIT mode says (the simulated drive's side of the codec).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MitFrame {
    EnterMotorMode,
    ExitMotorMode,
    SetZero,
    Command(MitCommand),
}

/// The fault a drive reports in byte 7 of its reply (codes as TMotorCANControl lists them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AkFault {
    OverTemperature,
    OverCurrent,
    OverVoltage,
    UnderVoltage,
    Encoder,
    PhaseCurrentUnbalance,
    Other(u8),
}

impl AkFault {
    /// The fault of an error code; `None` for 0 (no error).
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0 => return None,
            1 => Self::OverTemperature,
            2 => Self::OverCurrent,
            3 => Self::OverVoltage,
            4 => Self::UnderVoltage,
            5 => Self::Encoder,
            6 => Self::PhaseCurrentUnbalance,
            c => Self::Other(c),
        })
    }

    /// The error code on the wire.
    pub fn code(self) -> u8 {
        match self {
            Self::OverTemperature => 1,
            Self::OverCurrent => 2,
            Self::OverVoltage => 3,
            Self::UnderVoltage => 4,
            Self::Encoder => 5,
            Self::PhaseCurrentUnbalance => 6,
            Self::Other(c) => c,
        }
    }
}

/// One decoded reply, in SI at the drive's output shaft.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MitReply {
    /// The drive id in byte 0.
    pub drive_id: u8,
    pub position_rad: f64,
    pub velocity_rad_s: f64,
    /// Torque (for current firmware: current × torque constant).
    pub torque_nm: f64,
    /// The q-axis current, for firmware that reports it.
    pub current_a: Option<f64>,
    /// Driver temperature, °C as the byte says (8-byte replies only).
    pub temperature_c: Option<u8>,
    /// Error code (8-byte replies only); 0 is no error.
    pub error_code: Option<u8>,
}

impl MitReply {
    /// The fault the reply reports, if any.
    pub fn fault(&self) -> Option<AkFault> {
        self.error_code.and_then(AkFault::from_code)
    }
}

/// The codec of one AK drive: its CAN id, its model's ranges and its firmware variant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AkCodec {
    can_id: u16,
    ranges: AkRanges,
    firmware: Firmware,
}

impl AkCodec {
    /// A codec for the drive at `can_id` (1..=255, the id its replies carry in byte 0).
    pub fn new(can_id: u16, ranges: AkRanges, firmware: Firmware) -> Result<Self, AkError> {
        if can_id == 0 || can_id > 0xFF {
            return Err(AkError::BadCanId(can_id));
        }
        if let Firmware::Current {
            torque_constant_nm_per_a: kt,
        } = firmware
        {
            if !(kt > 0.0 && kt.is_finite()) {
                return Err(AkError::BadTorqueConstant(kt));
            }
        }
        Ok(Self {
            can_id,
            ranges,
            firmware,
        })
    }

    /// The drive's CAN id (commands are sent on it).
    pub fn can_id(&self) -> u16 {
        self.can_id
    }

    /// What the drive's firmware carries in the torque field.
    pub fn firmware(&self) -> Firmware {
        self.firmware
    }

    /// The ranges this codec scales with.
    pub fn ranges(&self) -> &AkRanges {
        &self.ranges
    }

    /// The frame that enters motor mode (the drive holds still until the first command).
    pub fn enter_motor_mode(&self) -> Frame {
        self.special(ENTER_MOTOR_MODE)
    }

    /// The frame that exits motor mode (the drive stops driving its phases).
    pub fn exit_motor_mode(&self) -> Frame {
        self.special(EXIT_MOTOR_MODE)
    }

    /// The frame that makes the current position the drive's zero.
    pub fn set_zero(&self) -> Frame {
        self.special(SET_ZERO)
    }

    fn special(&self, last: u8) -> Frame {
        let mut data = [0xFF; MAX_DLC];
        data[7] = last;
        Frame::from_protocol(self.can_id, MAX_DLC, data)
    }

    /// The torque field's value for `torque_nm` (N·m, or A for current firmware).
    fn torque_field(&self, torque_nm: f64) -> f64 {
        match self.firmware {
            Firmware::Torque => torque_nm,
            Firmware::Current {
                torque_constant_nm_per_a: kt,
            } => torque_nm / kt,
        }
    }

    /// Packs a command. Values outside the model's ranges are clamped into them (as the
    /// manual's `pack_cmd` does); NaN or infinite values are refused.
    pub fn encode_command(&self, cmd: &MitCommand) -> Result<Frame, AkError> {
        let fields = [
            ("position_rad", cmd.position_rad),
            ("velocity_rad_s", cmd.velocity_rad_s),
            ("kp_nm_per_rad", cmd.kp_nm_per_rad),
            ("kd_nm_s_per_rad", cmd.kd_nm_s_per_rad),
            ("torque_ff_nm", cmd.torque_ff_nm),
        ];
        for (field, value) in fields {
            if !value.is_finite() {
                return Err(AkError::NonFinite { field, value });
            }
        }
        let r = &self.ranges;
        let mut p = r.position_rad.to_uint(cmd.position_rad, 16);
        let v = r.velocity_rad_s.to_uint(cmd.velocity_rad_s, 12);
        let kp = r.kp.to_uint(cmd.kp_nm_per_rad, 12);
        let kd = r.kd.to_uint(cmd.kd_nm_s_per_rad, 12);
        let t = r.torque.to_uint(self.torque_field(cmd.torque_ff_nm), 12);
        let mut data = pack(p, v, kp, kd, t);
        if is_special(&data) {
            // Every field at its maximum reads as a mode command: one LSB less position (the
            // drive's own 16-bit resolution, 0.4 mrad on ±12.5 rad) keeps it a command.
            p -= 1;
            data = pack(p, v, kp, kd, t);
        }
        Ok(Frame::from_protocol(self.can_id, MAX_DLC, data))
    }

    /// Decodes a reply. `Ok(None)` when byte 0 names another drive (replies of several drives
    /// can share a CAN id), so that a caller can offer every frame to every codec.
    pub fn decode_reply(&self, frame: &Frame) -> Result<Option<MitReply>, AkError> {
        let b = frame.bytes();
        if b.len() != 6 && b.len() != MAX_DLC {
            return Err(AkError::ReplyLength {
                id: frame.can_id(),
                len: b.len(),
            });
        }
        if b[0] != (self.can_id & 0xFF) as u8 {
            return Ok(None);
        }
        let p = u16::from(b[1]) << 8 | u16::from(b[2]);
        let v = u16::from(b[3]) << 4 | u16::from(b[4] >> 4);
        let t = u16::from(b[4] & 0x0F) << 8 | u16::from(b[5]);
        let r = &self.ranges;
        let field = r.torque.from_uint(t, 12);
        let (torque_nm, current_a) = match self.firmware {
            Firmware::Torque => (field, None),
            Firmware::Current {
                torque_constant_nm_per_a: kt,
            } => (field * kt, Some(field)),
        };
        // Temperature and error code only in 8-byte replies (indexing is lazy on purpose).
        let (temperature_c, error_code) = match b {
            [.., temp, err] if b.len() == MAX_DLC => (Some(*temp), Some(*err)),
            _ => (None, None),
        };
        Ok(Some(MitReply {
            drive_id: b[0],
            position_rad: r.position_rad.from_uint(p, 16),
            velocity_rad_s: r.velocity_rad_s.from_uint(v, 12),
            torque_nm,
            current_a,
            temperature_c,
            error_code,
        }))
    }

    /// Decodes a frame sent to the drive (the simulated drive's side).
    pub fn decode_command(&self, frame: &Frame) -> Result<MitFrame, AkError> {
        let b = frame.bytes();
        let data: [u8; MAX_DLC] = b.try_into().map_err(|_| AkError::CommandLength {
            id: frame.can_id(),
            len: b.len(),
        })?;
        if is_special(&data) {
            return Ok(match data[7] {
                ENTER_MOTOR_MODE => MitFrame::EnterMotorMode,
                EXIT_MOTOR_MODE => MitFrame::ExitMotorMode,
                _ => MitFrame::SetZero,
            });
        }
        let p = u16::from(data[0]) << 8 | u16::from(data[1]);
        let v = u16::from(data[2]) << 4 | u16::from(data[3] >> 4);
        let kp = u16::from(data[3] & 0x0F) << 8 | u16::from(data[4]);
        let kd = u16::from(data[5]) << 4 | u16::from(data[6] >> 4);
        let t = u16::from(data[6] & 0x0F) << 8 | u16::from(data[7]);
        let r = &self.ranges;
        let field = r.torque.from_uint(t, 12);
        let torque_ff_nm = match self.firmware {
            Firmware::Torque => field,
            Firmware::Current {
                torque_constant_nm_per_a: kt,
            } => field * kt,
        };
        Ok(MitFrame::Command(MitCommand {
            position_rad: r.position_rad.from_uint(p, 16),
            velocity_rad_s: r.velocity_rad_s.from_uint(v, 12),
            kp_nm_per_rad: r.kp.from_uint(kp, 12),
            kd_nm_s_per_rad: r.kd.from_uint(kd, 12),
            torque_ff_nm,
        }))
    }

    /// Encodes a reply (the simulated drive's side): 8 bytes, sent on `reply_can_id` (the
    /// manual's "0x00 + drive ID": see `schemas/drives.md`). Non-finite values are refused;
    /// others are clamped.
    pub fn encode_reply(&self, reply_can_id: u16, reply: &MitReply) -> Result<Frame, AkError> {
        let fields = [
            ("position_rad", reply.position_rad),
            ("velocity_rad_s", reply.velocity_rad_s),
            ("torque_nm", reply.torque_nm),
        ];
        for (field, value) in fields {
            if !value.is_finite() {
                return Err(AkError::NonFinite { field, value });
            }
        }
        let r = &self.ranges;
        let p = r.position_rad.to_uint(reply.position_rad, 16);
        let v = r.velocity_rad_s.to_uint(reply.velocity_rad_s, 12);
        let t = r.torque.to_uint(self.torque_field(reply.torque_nm), 12);
        let data = [
            (self.can_id & 0xFF) as u8,
            (p >> 8) as u8,
            (p & 0xFF) as u8,
            (v >> 4) as u8,
            (((v & 0x0F) << 4) | (t >> 8)) as u8,
            (t & 0xFF) as u8,
            reply.temperature_c.unwrap_or(0),
            reply.error_code.unwrap_or(0),
        ];
        Ok(Frame::from_protocol(reply_can_id & 0x7FF, MAX_DLC, data))
    }
}

/// The frames `joints` AK drives put on one bus at `tick_hz`: a command and a reply each per
/// tick, 8 bytes both (for [`crate::can::load::bus_load`]).
pub fn traffic(joints: usize, tick_hz: f64) -> [Traffic; 2] {
    let per_s = joints as f64 * tick_hz;
    [
        Traffic {
            name: "AK MIT command",
            dlc: MAX_DLC,
            frames_per_s: per_s,
        },
        Traffic {
            name: "AK MIT reply",
            dlc: MAX_DLC,
            frames_per_s: per_s,
        },
    ]
}

fn pack(p: u16, v: u16, kp: u16, kd: u16, t: u16) -> [u8; MAX_DLC] {
    [
        (p >> 8) as u8,
        (p & 0xFF) as u8,
        (v >> 4) as u8,
        (((v & 0x0F) << 4) | (kp >> 8)) as u8,
        (kp & 0xFF) as u8,
        (kd >> 4) as u8,
        (((kd & 0x0F) << 4) | (t >> 8)) as u8,
        (t & 0xFF) as u8,
    ]
}

/// True for the enter / exit / set-zero payloads.
fn is_special(data: &[u8; MAX_DLC]) -> bool {
    data[..7].iter().all(|&b| b == 0xFF) && (ENTER_MOTOR_MODE..=SET_ZERO).contains(&data[7])
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn ak80_9() -> AkCodec {
        let table = AkModelTable::shipped();
        AkCodec::new(1, table.get("AK80-9").unwrap().ranges(), Firmware::Torque).unwrap()
    }

    #[test]
    fn shipped_table_has_the_issue_models_with_the_manual_ranges() {
        let t = AkModelTable::shipped();
        for (name, v, tq) in [
            ("AK60-6", 45.0, 15.0),
            ("AK70-10", 50.0, 25.0),
            ("AK80-9", 50.0, 18.0),
            ("AK80-64", 8.0, 144.0),
            ("AK10-9", 50.0, 65.0),
        ] {
            let m = t.get(name).unwrap();
            assert_eq!(
                (m.position_rad, m.velocity_rad_s, m.torque_nm),
                (12.5, v, tq)
            );
            assert_eq!((m.kp_max, m.kd_max), (500.0, 5.0));
        }
    }

    #[test]
    fn unknown_model_names_the_known_ones() {
        let e = AkModelTable::shipped()
            .get("AK80-8")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("\"AK80-8\"") && e.contains("AK80-9, AK80-64"),
            "{e}"
        );
    }

    #[test]
    fn a_bad_table_is_refused_with_field_and_value() {
        let text = SHIPPED_MODELS.replace("torque_nm: 18.0", "torque_nm: -18.0");
        let e = AkModelTable::from_ron(&text).unwrap_err().to_string();
        assert!(e.contains("AK80-9") && e.contains("torque_nm = -18"), "{e}");
        let text = SHIPPED_MODELS.replace("format_version: 1", "format_version: 2");
        let e = AkModelTable::from_ron(&text).unwrap_err().to_string();
        assert!(e.contains("format_version 2"), "{e}");
    }

    /// Worked example, by hand from the manual's formulas, AK80-9 (±12.5 rad, ±50 rad/s,
    /// 0–500, 0–5, ±18 N·m): p = 1 rad → 13.5·65535/25 = 35388.9 → 35388 = 0x8A3C;
    /// v = 0 → 50·4095/100 = 2047.5 → 2047 = 0x7FF; kp = 50 → 409.5 → 409 = 0x199;
    /// kd = 1 → 819 = 0x333; τ = 2 N·m → 20·4095/36 = 2275 = 0x8E3.
    #[test]
    fn command_worked_example() {
        let f = ak80_9()
            .encode_command(&MitCommand {
                position_rad: 1.0,
                velocity_rad_s: 0.0,
                kp_nm_per_rad: 50.0,
                kd_nm_s_per_rad: 1.0,
                torque_ff_nm: 2.0,
            })
            .unwrap();
        assert_eq!(f.can_id(), 1);
        assert_eq!(f.bytes(), &[0x8A, 0x3C, 0x7F, 0xF1, 0x99, 0x33, 0x38, 0xE3]);
    }

    #[test]
    fn special_frames_and_no_command_looks_like_one() {
        let c = ak80_9();
        assert_eq!(
            c.enter_motor_mode().bytes(),
            &[0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFC]
        );
        assert_eq!(c.exit_motor_mode().bytes()[7], 0xFD);
        assert_eq!(c.set_zero().bytes()[7], 0xFE);
        // Every field at its maximum with the torque field at FFC…FFE would be a mode command.
        let r = c.ranges();
        for t_lsb in [0xFFC, 0xFFD, 0xFFE] {
            let cmd = MitCommand {
                position_rad: 12.5,
                velocity_rad_s: 50.0,
                kp_nm_per_rad: 500.0,
                kd_nm_s_per_rad: 5.0,
                torque_ff_nm: r.torque.from_uint(t_lsb, 12),
            };
            let f = c.encode_command(&cmd).unwrap();
            assert!(matches!(
                c.decode_command(&f).unwrap(),
                MitFrame::Command(_)
            ));
            assert_eq!(f.bytes()[..2], [0xFF, 0xFE]);
        }
        assert_eq!(
            c.decode_command(&c.enter_motor_mode()).unwrap(),
            MitFrame::EnterMotorMode
        );
        assert_eq!(c.decode_command(&c.set_zero()).unwrap(), MitFrame::SetZero);
    }

    #[test]
    fn out_of_range_clamps_and_nan_is_refused() {
        let c = ak80_9();
        let f = c.encode_command(&MitCommand::torque(100.0)).unwrap();
        assert_eq!(f.bytes()[6] & 0x0F, 0x0F);
        assert_eq!(f.bytes()[7], 0xFF);
        let e = c.encode_command(&MitCommand::torque(f64::NAN)).unwrap_err();
        assert!(matches!(
            e,
            AkError::NonFinite {
                field: "torque_ff_nm",
                ..
            }
        ));
    }

    /// A reply by hand: id 1, p = 0x8A3C (1.000 rad), v = 0x800 (≈ +0.012 rad/s),
    /// τ = 0x8E3 (2.0 N·m), 40 °C, error 0.
    #[test]
    fn reply_worked_example_and_filter_by_payload_id() {
        let c = ak80_9();
        let f = Frame::new(0, &[0x01, 0x8A, 0x3C, 0x80, 0x08, 0xE3, 40, 0]).unwrap();
        let r = c.decode_reply(&f).unwrap().unwrap();
        assert!((r.position_rad - 1.0).abs() < 25.0 / 65535.0);
        assert!((r.velocity_rad_s - 100.0 / 4095.0 / 2.0).abs() < 100.0 / 4095.0);
        assert!((r.torque_nm - 2.0).abs() < 36.0 / 4095.0);
        assert_eq!(
            (r.temperature_c, r.error_code, r.fault()),
            (Some(40), Some(0), None)
        );
        let other = Frame::new(0, &[0x02, 0x8A, 0x3C, 0x80, 0x08, 0xE3, 40, 0]).unwrap();
        assert_eq!(c.decode_reply(&other).unwrap(), None);
        let short = Frame::new(0, &[0x01, 0x8A, 0x3C, 0x80, 0x08, 0xE3]).unwrap();
        assert_eq!(c.decode_reply(&short).unwrap().unwrap().temperature_c, None);
        let bad = Frame::new(0, &[0x01, 0x8A, 0x3C]).unwrap();
        assert!(matches!(
            c.decode_reply(&bad),
            Err(AkError::ReplyLength { len: 3, .. })
        ));
        let fault = Frame::new(0, &[0x01, 0x8A, 0x3C, 0x80, 0x08, 0xE3, 90, 1]).unwrap();
        assert_eq!(
            c.decode_reply(&fault).unwrap().unwrap().fault(),
            Some(AkFault::OverTemperature)
        );
    }

    #[test]
    fn current_firmware_converts_with_the_torque_constant() {
        let t = AkModelTable::shipped();
        let kt = 0.8;
        let c = AkCodec::new(
            3,
            t.get("AK80-9").unwrap().ranges(),
            Firmware::Current {
                torque_constant_nm_per_a: kt,
            },
        )
        .unwrap();
        // 4 N·m is 5 A: the torque field carries 5 on the ±18 range.
        let f = c.encode_command(&MitCommand::torque(4.0)).unwrap();
        let t_uint = u16::from(f.bytes()[6] & 0x0F) << 8 | u16::from(f.bytes()[7]);
        assert_eq!(t_uint, ((5.0 + 18.0) * 4095.0 / 36.0) as u16);
        let reply = MitReply {
            drive_id: 3,
            position_rad: 0.0,
            velocity_rad_s: 0.0,
            torque_nm: 4.0,
            current_a: None,
            temperature_c: Some(30),
            error_code: Some(0),
        };
        let back = c
            .decode_reply(&c.encode_reply(0, &reply).unwrap())
            .unwrap()
            .unwrap();
        assert!((back.current_a.unwrap() - 5.0).abs() < 36.0 / 4095.0);
        assert!((back.torque_nm - 4.0).abs() < kt * 36.0 / 4095.0);
        assert!(AkCodec::new(
            3,
            t.get("AK80-9").unwrap().ranges(),
            Firmware::Current {
                torque_constant_nm_per_a: 0.0
            }
        )
        .is_err());
        assert_eq!(
            AkCodec::new(0, c.ranges, Firmware::Torque),
            Err(AkError::BadCanId(0))
        );
        assert_eq!(
            AkCodec::new(256, c.ranges, Firmware::Torque),
            Err(AkError::BadCanId(256))
        );
    }

    /// The issue's figure: four AK joints at 1 kHz on one classic 1 Mbit/s bus need 108 % of
    /// it (worst-case stuffing); one leg (two joints) 54 %.
    #[test]
    fn drive_pd_checks_the_reported_torque_and_torque_mode_does_not() {
        let pd = AkMode::DrivePd {
            kp_nm_per_rad: 300.0,
            kd_nms_per_rad: 5.0,
        };
        assert_eq!(drive_pd_torque_check(pd, 65.0, Some(60.0)), None);
        assert_eq!(
            drive_pd_torque_check(pd, -66.5, Some(60.0)),
            Some(crate::drive::host::DriveFault::TorqueAboveLimit {
                torque_nm: -66.5,
                limit_nm: 60.0
            })
        );
        // No reference yet (no limit known), or torque mode: nothing to check here.
        assert_eq!(drive_pd_torque_check(pd, 100.0, None), None);
        assert_eq!(
            drive_pd_torque_check(AkMode::Torque, 100.0, Some(60.0)),
            None
        );
        // The split mapped to an inverted drive with a zero offset.
        let r = crate::can::DriveReference {
            angle_rad: 0.5,
            velocity_rad_s: 1.0,
            measured_angle_rad: 0.4,
            measured_velocity_rad_s: 1.0,
            scale: 1.0,
            torque_limit_nm: 60.0,
        };
        let c = drive_pd_command(pd, 40.0, &r, -1.0, 0.2);
        assert!((c.position_rad + 0.7).abs() < 1e-12, "{c:?}");
        assert_eq!(
            (c.velocity_rad_s, c.kp_nm_per_rad, c.kd_nm_s_per_rad),
            (-1.0, 300.0, 5.0)
        );
        assert!(
            (c.torque_ff_nm + (40.0 - 300.0 * 0.1)).abs() < 1e-9,
            "{c:?}"
        );
        assert_eq!(
            drive_pd_command(AkMode::Torque, 40.0, &r, -1.0, 0.2),
            MitCommand::torque(-40.0)
        );
    }

    #[test]
    fn bus_load_of_four_joints_and_of_one_leg() {
        use crate::can::load::bus_load;
        let four = bus_load(&traffic(4, 1000.0), 1e6).unwrap();
        assert!((four - 1.08).abs() < 1e-12, "{four}");
        let leg = bus_load(&traffic(2, 1000.0), 1e6).unwrap();
        assert!((leg - 0.54).abs() < 1e-12, "{leg}");
    }

    proptest! {
        /// Encode then decode gives each field back within one LSB of its range (the
        /// truncation), for every shipped model.
        #[test]
        fn command_round_trip_within_one_lsb(
            model in 0usize..6,
            p in -1.0f64..1.0, v in -1.0f64..1.0, kp in 0.0f64..1.0, kd in 0.0f64..1.0,
            t in -1.0f64..1.0,
        ) {
            let table = AkModelTable::shipped();
            let m = &table.models[model];
            let r = m.ranges();
            let c = AkCodec::new(7, r, Firmware::Torque).unwrap();
            let cmd = MitCommand {
                position_rad: p * r.position_rad.max,
                velocity_rad_s: v * r.velocity_rad_s.max,
                kp_nm_per_rad: kp * r.kp.max,
                kd_nm_s_per_rad: kd * r.kd.max,
                torque_ff_nm: t * r.torque.max,
            };
            let MitFrame::Command(back) = c.decode_command(&c.encode_command(&cmd).unwrap()).unwrap()
            else { panic!("a command decoded as a mode frame") };
            prop_assert!((back.position_rad - cmd.position_rad).abs() <= r.position_rad.lsb(16) * 1.000001);
            prop_assert!((back.velocity_rad_s - cmd.velocity_rad_s).abs() <= r.velocity_rad_s.lsb(12) * 1.000001);
            prop_assert!((back.kp_nm_per_rad - cmd.kp_nm_per_rad).abs() <= r.kp.lsb(12) * 1.000001);
            prop_assert!((back.kd_nm_s_per_rad - cmd.kd_nm_s_per_rad).abs() <= r.kd.lsb(12) * 1.000001);
            prop_assert!((back.torque_ff_nm - cmd.torque_ff_nm).abs() <= r.torque.lsb(12) * 1.000001);
        }

        /// Reply encode then decode, and the integers survive exactly (decode → encode is the
        /// identity on the wire).
        #[test]
        fn reply_round_trip_is_exact_on_the_wire(p in 0u16.., v in 0u16..4096, t in 0u16..4096, temp: u8, err: u8) {
            let c = ak80_9();
            let b = [1, (p >> 8) as u8, p as u8, (v >> 4) as u8, (((v & 0xF) << 4) | (t >> 8)) as u8, t as u8, temp, err];
            let f = Frame::new(0, &b).unwrap();
            let r = c.decode_reply(&f).unwrap().unwrap();
            let back = c.encode_reply(0, &r).unwrap();
            prop_assert_eq!(back.bytes(), &b[..]);
        }
    }
}
