//! The independent session validator (`tests/python/validate_session.py`) checks values, not
//! only the schemas (whose physical fields are all `number|null`): sessions with bad values,
//! written by Foxglove's `mcap` (`tests/python/corrupt_session.py`), must be refused.

use crate::common::{python, repo, validate, Workdir};
use std::process::Command;

/// Runs the validator on `name` and returns its status and standard error.
fn validate_fails(wd: &Workdir, name: &str) -> String {
    let out = Command::new(python())
        .arg(repo().join("tests/python/validate_session.py"))
        .arg(wd.path(name))
        .arg(repo().join("schemas/session"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{name} validated\n{err}");
    err
}

#[test]
fn the_validator_refuses_nulls_out_of_range_values_gaps_and_cycles_going_back() {
    let wd = Workdir::new();
    // JSON messages: corrupt_session.py rewrites their text.
    wd.run(&[
        "run",
        "--encoding",
        "json",
        "--controller",
        "ccp",
        "--cycles",
        "6",
        "-o",
        "s.mcap",
    ])
    .ok();
    validate(&wd, "s.mcap");
    for (mode, needle) in [
        (
            "nulls",
            "(seq 0): phase is null (not finite), expected a number in [0.0, 1.0]",
        ),
        (
            "range",
            "(seq 500): theta_e_rad is 10.0, expected a number in [-3.1416, 3.1416]",
        ),
        (
            "gap",
            "1 gaps in the joint states' seq, but the end record counts no dropped record",
        ),
        ("cycle", "seq 5000: cycle 0 after"),
    ] {
        let bad = format!("{mode}.mcap");
        let out = Command::new(python())
            .arg(repo().join("tests/python/corrupt_session.py"))
            .args([wd.path("s.mcap"), wd.path(&bad)])
            .arg(mode)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let err = validate_fails(&wd, &bad);
        assert!(err.contains(needle), "{mode}: {err}");
    }
}
