//! One signal of a DBC file, resolved into a plain codec: where its bits are in a frame and how
//! raw bits become a physical value (`physical = raw · factor + offset`, the DBC's own).
//!
//! The file is parsed with the `can-dbc` crate (at start, never in the tick); packing and
//! unpacking are ours, on a copied [`SignalCodec`] that does not allocate. Both byte orders
//! of the format are supported:
//!
//! - `@1` little endian (Intel): the start bit is the least significant bit, bits counted
//!   upwards from bit 0 of byte 0;
//! - `@0` big endian (Motorola): the start bit is the most significant bit in the format's
//!   "sawtooth" numbering (bit 7 of byte 0 is 7, bit 0 of byte 1 is 8 … as `cantools` and
//!   Vector tools read it), the signal then runs towards less significant bits and on into
//!   the following byte.
//!
//! Multiplexed signals, floats (`SIG_VALTYPE_`) and extended (29-bit) ids are refused with a
//! message: the sensors this reads are plain periodic frames. `tests/drive.rs` checks the
//! codec against frames that `cantools` encodes from the same file.

use crate::can::{Frame, MAX_DLC};
use can_dbc::{ByteOrder, Dbc, MessageId, MultiplexIndicator, SignalExtendedValueType, ValueType};

/// Why a DBC signal cannot be read: each names the file, the message and (once found) the
/// signal.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SignalError {
    /// The text does not parse as DBC.
    #[error("{file}: not a DBC file: {source}")]
    NotDbc {
        /// The file.
        file: String,
        /// The DBC reader's error.
        #[source]
        source: can_dbc::DbcError,
    },
    /// No message of that name.
    #[error("{file}: no message `{message}` (its messages: {messages})")]
    NoMessage {
        /// The file.
        file: String,
        /// The message asked for.
        message: String,
        /// The file's messages, joined with `, `.
        messages: String,
    },
    /// A standard id beyond 0x7FF.
    #[error("{file}: message `{message}` has id 0x{id:X}, beyond the 11-bit range")]
    IdBeyond11Bits {
        /// The file.
        file: String,
        /// The message.
        message: String,
        /// Its id.
        id: u32,
    },
    /// An extended (29-bit) id.
    #[error("{file}: message `{message}` has the extended id 0x{id:X}: only 11-bit ids are read")]
    ExtendedId {
        /// The file.
        file: String,
        /// The message.
        message: String,
        /// Its id.
        id: u32,
    },
    /// A message longer than a classic CAN frame.
    #[error("{file}: message `{message}` is {size} bytes long, a classic CAN frame at most 8")]
    TooLong {
        /// The file.
        file: String,
        /// The message.
        message: String,
        /// Its length, bytes.
        size: u64,
    },
    /// No signal of that name in the message.
    #[error("{file}: message `{message}` has no signal `{signal}` (its signals: {signals})")]
    NoSignal {
        /// The file.
        file: String,
        /// The message.
        message: String,
        /// The signal asked for.
        signal: String,
        /// The message's signals, joined with `, `.
        signals: String,
    },
    /// A multiplexed signal.
    #[error("{file}: signal `{message}.{signal}` is multiplexed: only plain signals are read")]
    Multiplexed {
        /// The file.
        file: String,
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
    /// A float signal (`SIG_VALTYPE_`).
    #[error("{file}: signal `{message}.{signal}` is a float (SIG_VALTYPE_): only integer signals are read")]
    Float {
        /// The file.
        file: String,
        /// The message.
        message: String,
        /// The signal.
        signal: String,
    },
    /// A size outside 1–64 bits, or a factor that is zero or not finite.
    #[error("{file}: signal `{message}.{signal}`: size {size} bits and factor {factor} (expected 1 to 64 bits and a finite, non-zero factor)")]
    SizeOrFactor {
        /// The file.
        file: String,
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// Its size, bits.
        size: u64,
        /// Its factor.
        factor: f64,
    },
    /// Bits outside the message.
    #[error("{file}: signal `{message}.{signal}`: start bit {start_bit} and {size} bits do not fit in the message's {dlc} bytes")]
    DoesNotFit {
        /// The file.
        file: String,
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// Its start bit.
        start_bit: u64,
        /// Its size, bits.
        size: u64,
        /// The message's length, bytes.
        dlc: u8,
    },
}

/// One signal of one message, ready to decode and encode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalCodec {
    /// The message's 11-bit id.
    pub id: u16,
    /// The message's length, bytes.
    pub dlc: u8,
    start_bit: u8,
    size: u8,
    little_endian: bool,
    signed: bool,
    factor: f64,
    offset: f64,
}

impl SignalCodec {
    /// Finds `message`.`signal` in the DBC text `dbc` (`file` names it in messages).
    pub fn find(dbc: &str, file: &str, message: &str, signal: &str) -> Result<Self, SignalError> {
        let parsed = Dbc::try_from(dbc).map_err(|source| SignalError::NotDbc {
            file: file.into(),
            source,
        })?;
        let Some(m) = parsed.messages.iter().find(|m| m.name == message) else {
            let names: Vec<&str> = parsed.messages.iter().map(|m| m.name.as_str()).collect();
            return Err(SignalError::NoMessage {
                file: file.into(),
                message: message.into(),
                messages: names.join(", "),
            });
        };
        let id = match m.id {
            MessageId::Standard(id) if id <= 0x7FF => id,
            MessageId::Standard(id) => {
                return Err(SignalError::IdBeyond11Bits {
                    file: file.into(),
                    message: message.into(),
                    id: id.into(),
                })
            }
            MessageId::Extended(id) => {
                return Err(SignalError::ExtendedId {
                    file: file.into(),
                    message: message.into(),
                    id,
                })
            }
        };
        if m.size > MAX_DLC as u64 {
            return Err(SignalError::TooLong {
                file: file.into(),
                message: message.into(),
                size: m.size,
            });
        }
        let Some(s) = m.signals.iter().find(|s| s.name == signal) else {
            let names: Vec<&str> = m.signals.iter().map(|s| s.name.as_str()).collect();
            return Err(SignalError::NoSignal {
                file: file.into(),
                message: message.into(),
                signal: signal.into(),
                signals: names.join(", "),
            });
        };
        let (file, message, signal) = (file.to_string(), message.to_string(), signal.to_string());
        if s.multiplexer_indicator != MultiplexIndicator::Plain {
            return Err(SignalError::Multiplexed {
                file,
                message,
                signal,
            });
        }
        let floating = parsed.signal_extended_value_type_list.iter().any(|v| {
            v.message_id == m.id
                && v.signal_name == s.name
                && v.signal_extended_value_type != SignalExtendedValueType::SignedOrUnsignedInteger
        });
        if floating {
            return Err(SignalError::Float {
                file,
                message,
                signal,
            });
        }
        if s.size == 0 || s.size > 64 || !s.factor.is_finite() || s.factor == 0.0 {
            return Err(SignalError::SizeOrFactor {
                file,
                message,
                signal,
                size: s.size,
                factor: s.factor,
            });
        }
        let little_endian = s.byte_order == ByteOrder::LittleEndian;
        let codec = Self {
            id,
            dlc: m.size as u8,
            start_bit: u8::try_from(s.start_bit).unwrap_or(u8::MAX),
            size: s.size as u8,
            little_endian,
            signed: s.value_type == ValueType::Signed,
            factor: s.factor,
            offset: s.offset,
        };
        let (lo, hi) = codec.span();
        if s.start_bit > 63 || hi > 8 * u32::from(codec.dlc) || lo > hi {
            return Err(SignalError::DoesNotFit {
                file,
                message,
                signal,
                start_bit: s.start_bit,
                size: s.size,
                dlc: codec.dlc,
            });
        }
        Ok(codec)
    }

    /// The bits the signal occupies in the linear numbering of its byte order: [lo, hi).
    fn span(&self) -> (u32, u32) {
        let size = u32::from(self.size);
        if self.little_endian {
            let lo = u32::from(self.start_bit);
            (lo, lo + size)
        } else {
            // Big-endian linear numbering: bit 7 of byte 0 is 0, bit 0 of byte 7 is 63.
            let s = u32::from(self.start_bit);
            let msb = (s / 8) * 8 + (7 - s % 8);
            (msb, msb + size)
        }
    }

    fn mask(&self) -> u64 {
        if self.size >= 64 {
            u64::MAX
        } else {
            (1u64 << self.size) - 1
        }
    }

    /// The physical value in `frame`; `None` when the frame is not this message or too short.
    pub fn decode(&self, frame: &Frame) -> Option<f64> {
        if frame.can_id() != self.id || frame.len() < usize::from(self.dlc) {
            return None;
        }
        let mut b = [0u8; MAX_DLC];
        b[..frame.len()].copy_from_slice(frame.bytes());
        let (lo, hi) = self.span();
        let raw = if self.little_endian {
            (u64::from_le_bytes(b) >> lo) & self.mask()
        } else {
            (u64::from_be_bytes(b) >> (64 - hi)) & self.mask()
        };
        let value = if self.signed && self.size < 64 && raw >> (self.size - 1) & 1 == 1 {
            (raw | !self.mask()) as i64 as f64
        } else if self.signed {
            raw as i64 as f64
        } else {
            raw as f64
        };
        Some(value * self.factor + self.offset)
    }

    /// The raw value nearest `physical`, saturated to the signal's range.
    fn raw(&self, physical: f64) -> u64 {
        let r = ((physical - self.offset) / self.factor).round();
        let r = if r.is_nan() { 0.0 } else { r };
        if self.signed {
            let max = (self.mask() >> 1) as f64;
            let v = r.clamp(-max - 1.0, max) as i64;
            (v as u64) & self.mask()
        } else {
            r.clamp(0.0, self.mask() as f64) as u64 & self.mask()
        }
    }

    /// Writes `physical` into `data` (the message's payload; other bits are kept).
    pub fn write(&self, physical: f64, data: &mut [u8; MAX_DLC]) {
        let raw = self.raw(physical);
        let (lo, hi) = self.span();
        if self.little_endian {
            let mut v = u64::from_le_bytes(*data);
            v = (v & !(self.mask() << lo)) | raw << lo;
            *data = v.to_le_bytes();
        } else {
            let shift = 64 - hi;
            let mut v = u64::from_be_bytes(*data);
            v = (v & !(self.mask() << shift)) | raw << shift;
            *data = v.to_be_bytes();
        }
    }

    /// A frame of this message carrying `physical` (every other bit zero).
    pub fn encode(&self, physical: f64) -> Frame {
        let mut data = [0u8; MAX_DLC];
        self.write(physical, &mut data);
        Frame::new(self.id, &data[..usize::from(self.dlc)]).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DBC: &str = r#"VERSION ""

BU_: IMU SHOE

BO_ 1008 STRAP_0: 8 IMU
 SG_ Pitch : 0|16@1- (0.01,0) [-327.68|327.67] "deg" Vector__XXX
 SG_ Status : 16|4@1+ (1,0) [0|15] "" Vector__XXX

BO_ 1016 SHOE_L: 4 SHOE
 SG_ Force : 7|12@0+ (1,0) [0|4095] "N" Vector__XXX
 SG_ Temp : 11|8@0- (0.5,-10) [-74|53.5] "degC" Vector__XXX
"#;

    #[test]
    fn both_byte_orders_round_trip_and_bad_names_list_what_is_there() {
        let pitch = SignalCodec::find(DBC, "lab.dbc", "STRAP_0", "Pitch").unwrap();
        assert_eq!((pitch.id, pitch.dlc), (1008, 8));
        let f = pitch.encode(-12.34);
        // −1234 = 0xFB2E, little endian in bytes 0–1.
        assert_eq!(f.bytes(), &[0x2E, 0xFB, 0, 0, 0, 0, 0, 0]);
        assert!((pitch.decode(&f).unwrap() + 12.34).abs() < 1e-9);
        let force = SignalCodec::find(DBC, "lab.dbc", "SHOE_L", "Force").unwrap();
        let f = force.encode(0xABC as f64);
        // Motorola, MSB at bit 7 of byte 0: 0xAB then the high nibble of byte 1.
        assert_eq!(f.bytes(), &[0xAB, 0xC0, 0, 0]);
        assert_eq!(force.decode(&f), Some(0xABC as f64));
        let temp = SignalCodec::find(DBC, "lab.dbc", "SHOE_L", "Temp").unwrap();
        let mut d = [0u8; 8];
        force.write(100.0, &mut d);
        temp.write(-20.0, &mut d);
        let f = Frame::new(1016, &d[..4]).unwrap();
        assert_eq!(force.decode(&f), Some(100.0));
        assert_eq!(temp.decode(&f), Some(-20.0));
        assert_eq!(force.decode(&Frame::new(1017, &d[..4]).unwrap()), None);
        // Saturation at the raw range.
        assert_eq!(force.decode(&force.encode(1e9)), Some(4095.0));
        let e = SignalCodec::find(DBC, "lab.dbc", "STRAP_1", "Pitch").unwrap_err();
        assert!(
            matches!(&e, SignalError::NoMessage { message, .. } if message == "STRAP_1"),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "lab.dbc: no message `STRAP_1` (its messages: STRAP_0, SHOE_L)"
        );
        let e = SignalCodec::find(DBC, "lab.dbc", "STRAP_0", "Roll").unwrap_err();
        assert!(
            matches!(&e, SignalError::NoSignal { signals, .. } if signals == "Pitch, Status"),
            "{e:?}"
        );
        assert!(
            e.to_string()
                .contains("no signal `Roll` (its signals: Pitch, Status)"),
            "{e}"
        );
        let e = SignalCodec::find("BO_ nonsense", "x.dbc", "A", "B").unwrap_err();
        assert!(matches!(e, SignalError::NotDbc { .. }), "{e:?}");
        assert!(e.to_string().starts_with("x.dbc: not a DBC file"), "{e}");
    }
}
