//! The pilot protocol loader (`ccp run --protocol FILE.ron`): `sim::pilot::Protocol::from_ron`.
//! Any text gives a protocol or an error, never a panic nor more cycles than
//! `MAX_PROTOCOL_CYCLES`; every cycle of a protocol that loads has a period in (0, 10] s.
#![no_main]

use ccp::sim::pilot::{Protocol, MAX_PROTOCOL_CYCLES};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(p) = Protocol::from_ron(text, 0.9) else {
        return;
    };
    assert!(!p.cycles.is_empty() && p.cycles.len() <= MAX_PROTOCOL_CYCLES);
    assert!(p
        .cycles
        .iter()
        .all(|c| c.period_s > 0.0 && c.period_s <= 10.0));
});
