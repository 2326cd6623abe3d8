//! The SLCAN (Lawicel) codec: `slcan::decode_line` on any line and a `LineAssembler` on any
//! byte stream are total. A line that decodes to a frame re-encodes to a line that decodes to
//! the same frame, and every frame's encoded line decodes back to it.
#![no_main]

use ccp::can::slcan::{decode_line, encode, Line, LineAssembler, MAX_FRAME_LINE};
use libfuzzer_sys::fuzz_target;

fn round_trip(line: Line) {
    if let Line::Frame(f) = line {
        let mut out = [0u8; MAX_FRAME_LINE];
        let n = encode(&f, &mut out);
        assert_eq!(out[n - 1], b'\r');
        assert_eq!(decode_line(&out[..n - 1]), Ok(Line::Frame(f)));
    }
}

fuzz_target!(|data: &[u8]| {
    if let Ok(line) = decode_line(data) {
        round_trip(line);
    }
    let mut asm = LineAssembler::new();
    let mut lines = 0u64;
    for &b in data {
        if let Some(r) = asm.push(b) {
            lines += 1;
            if let Ok(line) = r {
                round_trip(line);
            }
        }
    }
    let c = asm.counts();
    assert_eq!(c.lines, lines);
    assert!(c.malformed + c.refused + c.overflows <= c.lines);
});
