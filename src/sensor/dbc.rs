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
    pub fn find(dbc: &str, file: &str, message: &str, signal: &str) -> Result<Self, String> {
        let parsed = Dbc::try_from(dbc).map_err(|e| format!("{file}: not a DBC file: {e}"))?;
        let Some(m) = parsed.messages.iter().find(|m| m.name == message) else {
            let names: Vec<&str> = parsed.messages.iter().map(|m| m.name.as_str()).collect();
            return Err(format!(
                "{file}: no message `{message}` (its messages: {})",
                names.join(", ")
            ));
        };
        let id = match m.id {
            MessageId::Standard(id) if id <= 0x7FF => id,
            MessageId::Standard(id) => {
                return Err(format!(
                    "{file}: message `{message}` has id 0x{id:X}, beyond the 11-bit range"
                ))
            }
            MessageId::Extended(id) => {
                return Err(format!(
                    "{file}: message `{message}` has the extended id 0x{id:X}: only 11-bit ids are read"
                ))
            }
        };
        if m.size > MAX_DLC as u64 {
            return Err(format!(
                "{file}: message `{message}` is {} bytes long, a classic CAN frame at most 8",
                m.size
            ));
        }
        let Some(s) = m.signals.iter().find(|s| s.name == signal) else {
            let names: Vec<&str> = m.signals.iter().map(|s| s.name.as_str()).collect();
            return Err(format!(
                "{file}: message `{message}` has no signal `{signal}` (its signals: {})",
                names.join(", ")
            ));
        };
        let at = format!("{file}: signal `{message}.{signal}`");
        if s.multiplexer_indicator != MultiplexIndicator::Plain {
            return Err(format!("{at} is multiplexed: only plain signals are read"));
        }
        let floating = parsed.signal_extended_value_type_list.iter().any(|v| {
            v.message_id == m.id
                && v.signal_name == s.name
                && v.signal_extended_value_type != SignalExtendedValueType::SignedOrUnsignedInteger
        });
        if floating {
            return Err(format!(
                "{at} is a float (SIG_VALTYPE_): only integer signals are read"
            ));
        }
        if s.size == 0 || s.size > 64 || !s.factor.is_finite() || s.factor == 0.0 {
            return Err(format!(
                "{at}: size {} bits and factor {} (expected 1 to 64 bits and a finite, non-zero factor)",
                s.size, s.factor
            ));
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
            return Err(format!(
                "{at}: start bit {} and {} bits do not fit in the message's {} bytes",
                s.start_bit, s.size, codec.dlc
            ));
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
        assert_eq!(
            e,
            "lab.dbc: no message `STRAP_1` (its messages: STRAP_0, SHOE_L)"
        );
        let e = SignalCodec::find(DBC, "lab.dbc", "STRAP_0", "Roll").unwrap_err();
        assert!(
            e.contains("no signal `Roll` (its signals: Pitch, Status)"),
            "{e}"
        );
        let e = SignalCodec::find("BO_ nonsense", "x.dbc", "A", "B").unwrap_err();
        assert!(e.starts_with("x.dbc: not a DBC file"), "{e}");
    }
}
