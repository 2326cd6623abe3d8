//! The MCAP session reader (`ccp inspect`, `learn-ccp`, `report`): `Summary`, `records`,
//! `Trajectories` and `attachment` over any bytes. Each gives a value or a `ReadError`, never a
//! panic, and they agree: a complete summary is the readable summary with no truncation, and
//! the trajectories hold each joint's states under its own index.
#![no_main]

use ccp::session::{attachment, records, RecordKind, Summary, Trajectories};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let readable = Summary::from_readable_bytes(data);
    if let Ok(s) = Summary::from_bytes(data) {
        let Ok((r, cut)) = readable else {
            panic!("a complete summary but no readable one");
        };
        assert!(cut.is_none());
        assert_eq!(r, s);
        assert_eq!(s.bytes, data.len() as u64);
    }
    for item in records(data) {
        let _ = item;
    }
    let only = records(data).only(&[RecordKind::CanFrame, RecordKind::PilotTruth]);
    for item in only {
        let _ = item;
    }
    if let Ok(t) = Trajectories::from_bytes(data) {
        assert_eq!(t.states.len(), t.joints.len());
        for (j, states) in t.states.iter().enumerate() {
            assert!(states.iter().all(|s| usize::from(s.joint) == j));
        }
    }
    let _ = attachment(data, "model.ron");
});
