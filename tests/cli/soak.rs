//! Soak: a long simulated walk of the 4-joint exoskeleton (pilot B, free, fast and slow walking
//! in turn) with full session logging keeps its memory flat and loses no record. The suite runs
//! a scaled version (`CCP_SOAK_MINUTES`, default 2 simulated minutes); `make soak` runs an hour.
//! Flat means: the long run's peak resident set is within [`FLAT_MIB`] of a run a quarter as
//! long (at an hour, a leak of 8 bytes a tick would add 27 MiB).

use crate::common::Workdir;

/// Allowed growth of the peak resident set from the short to the long run, MiB.
const FLAT_MIB: f64 = 16.0;

/// Runs `minutes` of walking; returns the peak resident set (MiB) and the ticks per joint.
fn walk(wd: &Workdir, minutes: f64, out: &str) -> (f64, u64) {
    // Free, fast and slow cycles last about 1.1, 0.95 and 1.3 s for pilot B.
    let n = ((minutes * 60.0 / 3.35).ceil() as u64).max(1);
    let protocol = format!("walk:free*{n},fast*{n},slow*{n}");
    let run = wd
        .run(&[
            "run",
            "--bus",
            "sim:hualex",
            "--pilot",
            "B",
            "--protocol",
            &protocol,
            "-o",
            out,
        ])
        .ok();
    let err = run.stderr();
    assert!(
        err.contains("session: 0 records dropped"),
        "records dropped:\n{err}"
    );
    let mib: f64 = err
        .lines()
        .find_map(|l| l.strip_prefix("memory: peak resident set "))
        .and_then(|l| l.strip_suffix(" MiB"))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no memory line:\n{err}"));
    let ticks: u64 = err
        .lines()
        .find_map(|l| l.strip_prefix("left_hip: "))
        .and_then(|l| l.split(" ticks").next())
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no tick count:\n{err}"));
    (mib, ticks)
}

#[test]
fn a_long_walk_keeps_memory_flat_and_loses_nothing() {
    let minutes: f64 = std::env::var("CCP_SOAK_MINUTES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2.0);
    let wd = Workdir::new();
    let (short_mib, _) = walk(&wd, minutes / 4.0, "short.mcap");
    let (long_mib, ticks) = walk(&wd, minutes, "long.mcap");
    assert!(
        ticks as f64 >= minutes * 60.0 * 1000.0 * 0.95,
        "{ticks} ticks for {minutes} min"
    );
    // Every tick of every joint is in the session.
    let summary = ccp::session::Summary::from_path(&wd.path("long.mcap")).unwrap();
    for joint in ["left_hip", "left_knee", "right_hip", "right_knee"] {
        let topic = format!("/joint/{joint}/state");
        let c = summary.channel(&topic).expect("joint channel");
        assert_eq!(c.messages, ticks, "{topic}");
    }
    assert!(
        long_mib <= short_mib + FLAT_MIB,
        "peak resident set {short_mib:.1} MiB after {:.1} min, {long_mib:.1} MiB after {minutes} min",
        minutes / 4.0
    );
    eprintln!(
        "soak: {minutes} simulated minutes, {ticks} ticks per joint, peak resident set \
         {short_mib:.1} MiB → {long_mib:.1} MiB"
    );
}
