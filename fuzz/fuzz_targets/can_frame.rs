//! The CAN side of the node protocol: `can::decode` with its E2E check, an `E2eChecker` per
//! stream, and the SocketCAN frame conversion. The input is a sequence of frames, each
//! `[id_lo, id_hi, len, data…]`. Decoding is total; a frame that decodes passed the E2E check,
//! is on its message's id, and re-encodes (same alive counter) to the same payload and, but for
//! the reserved nibble of `EStop` and `Diagnostic`, the same frame; the checker's verdict on the
//! CRC is the stateless check's. Our frame → kernel frame → our frame is the identity, and any
//! kernel frame converts or is refused.
#![no_main]

use ccp::can::protocol::MessageKind;
use ccp::can::{decode, e2e, socketcan, AliveCounter, E2eChecker, E2eStatus, Frame, Message};
use libfuzzer_sys::fuzz_target;
use std::collections::BTreeMap;

fn check_frame(frame: &Frame, checkers: &mut BTreeMap<u16, E2eChecker>) {
    let (id, bytes) = (frame.can_id(), frame.bytes());
    let checker = checkers
        .entry(id)
        .or_insert_with(|| E2eChecker::new(id, 3).expect("3 is a valid delta"));
    let crc_ok = checker.check(bytes) != E2eStatus::WrongCrc;
    assert_eq!(crc_ok, e2e::check(bytes, id));
    if let Ok(m) = decode(frame) {
        assert!(crc_ok);
        round_trip(frame, &m);
    }
    let kernel = socketcan::to_kernel(frame);
    assert_eq!(socketcan::from_kernel(&kernel), Ok(*frame));
}

fn round_trip(frame: &Frame, m: &Message) {
    assert_eq!(m.can_id(), frame.can_id());
    let counter = e2e::counter_of(frame.bytes()).and_then(AliveCounter::new);
    let again = m
        .encode(counter.expect("a decoded frame has a valid counter"))
        .expect("a decoded message is finite");
    assert_eq!(again.saturated, 0);
    assert_eq!(decode(&again.frame).as_ref(), Ok(m));
    assert_eq!(again.frame.bytes()[2..], frame.bytes()[2..]);
    let reserved = matches!(m.kind(), MessageKind::EStop | MessageKind::Diagnostic(_));
    if !reserved || frame.bytes()[1] >> 4 == 0 {
        assert_eq!(&again.frame, frame);
    }
}

/// A kernel frame with any id word (flags included) and a classic length (the kernel never
/// delivers more than 8 bytes on a classic CAN_RAW socket, and the socketcan crate indexes by it).
fn kernel_frame(id_word: u32, data: &[u8]) {
    // SAFETY: can_frame is plain integers and bytes; all zeros is a valid value.
    let mut raw: libc::can_frame = unsafe { std::mem::zeroed() };
    raw.can_id = id_word;
    raw.can_dlc = data.len() as u8;
    raw.data[..data.len()].copy_from_slice(data);
    let k = ::socketcan::CanFrame::from(raw);
    if let Ok(f) = socketcan::from_kernel(&k) {
        assert_eq!(f.bytes(), data);
    }
}

fuzz_target!(|data: &[u8]| {
    let mut checkers = BTreeMap::new();
    let mut rest = data;
    while rest.len() >= 3 {
        let id = u16::from_le_bytes([rest[0], rest[1]]);
        let len = usize::from(rest[2] % 9).min(rest.len() - 3);
        let payload = &rest[3..3 + len];
        match Frame::new(id, payload) {
            Ok(frame) => check_frame(&frame, &mut checkers),
            Err(_) => assert!(id > 0x7FF),
        }
        let word = u32::from(id) | (u32::from(rest[2] & 0xE0) << 24);
        kernel_frame(word, payload);
        rest = &rest[3 + len..];
    }
});
