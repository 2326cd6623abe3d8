//! What fuzzing found (docs/fuzzing.md), kept: every input that made a fuzz target crash, hang
//! or run out of memory is in `tests/data/fuzz/<target>/`, and a test here names what it
//! guards and asserts the clean error it gives now. Every file there also goes through the
//! target's own checks (`every_crash_input_is_handled`), and the seeds of `fuzz/seeds/` are
//! checked to be the valid, real inputs they claim to be.

use ccp::can::slcan::{decode_line, encode, Line, LineError, MAX_FRAME_LINE};
use ccp::can::{decode, e2e, AliveCounter, Frame};
use ccp::session::{records, recover, Summary, Trajectories};
use std::io::Cursor;
use std::path::{Path, PathBuf};

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// The files of `dir` (relative to the repository), sorted, with their bytes. A missing or
/// empty folder fails the test: a check over no files would pass without checking anything.
fn files(dir: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let entries = std::fs::read_dir(repo(dir))
        .unwrap_or_else(|e| panic!("{dir}: {e} (a seed or crash folder is missing)"));
    let mut paths: Vec<PathBuf> = entries.map(|e| e.unwrap().path()).collect();
    paths.sort();
    let out: Vec<_> = paths
        .into_iter()
        .map(|p| {
            let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (p, bytes)
        })
        .collect();
    assert!(!out.is_empty(), "{dir}: no files");
    out
}

fn text(path: &Path, bytes: &[u8]) -> String {
    String::from_utf8(bytes.to_vec()).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `[id_lo, id_hi, len, data…]` records, the can_frame target's input format.
fn can_records(bytes: &[u8]) -> Vec<(u16, Vec<u8>)> {
    let mut out = Vec::new();
    let mut rest = bytes;
    while rest.len() >= 3 {
        let len = usize::from(rest[2] % 9).min(rest.len() - 3);
        out.push((
            u16::from_le_bytes([rest[0], rest[1]]),
            rest[3..3 + len].to_vec(),
        ));
        rest = &rest[3 + len..];
    }
    out
}

// ---- the seeds are real, valid inputs ----

#[test]
fn gait_seeds_parse_and_give_a_demonstration() {
    let seeds = files("fuzz/seeds/gait_csv");
    assert!(seeds.len() >= 6);
    for (p, bytes) in seeds {
        let g = ccp::gait::parse_csv(&bytes[..], "seed.csv", &[])
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        if !p.ends_with("schwartz2008_conditions.csv") {
            ccp::gait::cycles::demonstration(&g, Some(1.1))
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        }
    }
}

#[test]
fn ron_seeds_parse_as_their_artifact() {
    for (p, b) in files("fuzz/seeds/model_ron") {
        ccp::model::ModelFile::parse(&text(&p, &b))
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    }
    for (p, b) in files("fuzz/seeds/params_ron") {
        ccp::theta::ParamsFile::parse(&text(&p, &b))
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    }
    for (p, b) in files("fuzz/seeds/config_ron") {
        let c = ccp::config::RunConfig::parse(&text(&p, &b))
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        c.validate()
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    }
    for (p, b) in files("fuzz/seeds/protocol_ron") {
        ccp::sim::pilot::Protocol::from_ron(&text(&p, &b), 0.9)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    }
}

#[test]
fn session_seeds_are_a_session_and_its_killed_run() {
    for dir in ["fuzz/seeds/session_reader", "fuzz/seeds/session_recover"] {
        for (p, bytes) in files(dir) {
            assert!(bytes.len() <= 100_000, "{}: keep seeds small", p.display());
            let (s, cut) = Summary::from_readable_bytes(&bytes)
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert!(s.messages > 100, "{}", p.display());
            let partial = p.extension().is_some_and(|e| e == "partial");
            assert_eq!(cut.is_some(), partial, "{}", p.display());
            let (r, _) = recover(&bytes, Cursor::new(Vec::new())).unwrap();
            assert_eq!(r.cut.is_some(), partial, "{}", p.display());
        }
    }
}

#[test]
fn can_seeds_are_frames_of_the_protocol_encoder() {
    let seeds = files("fuzz/seeds/can_frame");
    assert!(seeds.len() >= 6);
    for (p, bytes) in seeds {
        let recs = can_records(&bytes);
        assert!(!recs.is_empty(), "{}", p.display());
        for (id, data) in recs {
            let frame = Frame::new(id, &data).unwrap();
            let m = decode(&frame).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let c = AliveCounter::new(e2e::counter_of(&data).unwrap()).unwrap();
            assert_eq!(m.encode(c).unwrap().frame, frame, "{}", p.display());
        }
    }
}

#[test]
fn slcan_seeds_are_adapter_lines() {
    let seeds = files("fuzz/seeds/slcan_line");
    assert!(seeds.len() >= 6);
    for (p, bytes) in seeds {
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        match (name.as_str(), decode_line(&bytes)) {
            ("extended", r) => assert!(matches!(r, Err(LineError::Extended(_))), "{r:?}"),
            ("remote", r) => assert_eq!(r, Ok(Line::Remote { id: 0x7FF, dlc: 8 })),
            // A stream of lines, each ended by `\r`.
            ("adapter_stream", _) => assert!(bytes.ends_with(b"\r")),
            (_, Ok(Line::Frame(f))) => {
                decode(&f).unwrap_or_else(|e| panic!("{name}: {e}"));
                let mut out = [0u8; MAX_FRAME_LINE];
                let n = encode(&f, &mut out);
                assert_eq!(&out[..n - 1], &bytes[..], "{name}");
            }
            (_, r) => panic!("{name}: {r:?}"),
        }
    }
}

// ---- findings, one test each ----

/// gait_csv: a period far shorter than a time series (here 1.1 s against 10⁹ s, as when
/// time_s is in ns) cut it into 9·10⁸ cycles and allocated for every one; `fit-dmp --period
/// 1e-9` on a 2 s series grew to 18 GB. Seen while writing the target (whose 0.01 s period
/// asks exactly this), confirmed with the CLI; now refused, naming the period and the series.
#[test]
fn a_period_cutting_more_cycles_than_samples_is_refused() {
    let bytes = std::fs::read(repo(
        "tests/data/fuzz/gait_csv/period-cuts-a-1e9-s-series.csv",
    ))
    .unwrap();
    let g = ccp::gait::parse_csv(&bytes[..], "g.csv", &[]).unwrap();
    let e = ccp::gait::cycles::demonstration(&g, Some(1.1))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("a period of 1.1 s cuts the 1000000000 s series into 909090909 cycles"),
        "{e}"
    );
    assert!(e.contains("more than its 3 samples"), "{e}");
    // Without a period the series is one cycle.
    assert_eq!(
        ccp::gait::cycles::demonstration(&g, None).unwrap().cycles,
        1
    );
}

/// The corrupt chunk's error, at its offset, after the readable part before it.
fn corrupt_chunk(bytes: &[u8]) -> mcap::McapError {
    let e = Summary::from_readable_bytes(bytes).unwrap_err();
    let ccp::session::ReadError::Corrupt { offset, source } = e else {
        panic!("{e}");
    };
    assert_eq!(offset, 15086, "the second chunk");
    source
}

/// session_reader: one flipped bit in a zstd chunk's data decompresses to garbage whose first
/// "record length" was 3.6e18; the `mcap` chunk reader reserved that much and aborted the
/// process ("memory allocation of … bytes failed"). Now a record longer than its chunk is a
/// corrupt record, and the readable part before it is still summarised. Since the chunk's CRC
/// is checked before its records are read, the flip is found as a CRC mismatch; with the CRC
/// zeroed (MCAP: 0 means "not computed") the garbage length is what the reader meets.
#[test]
fn a_record_longer_than_its_chunk_is_corrupt_not_an_allocation() {
    let mut bytes = std::fs::read(repo(
        "tests/data/fuzz/session_reader/flipped-bit-in-zstd-chunk.mcap",
    ))
    .unwrap();
    let source = corrupt_chunk(&bytes);
    assert!(
        matches!(source, mcap::McapError::BadChunkCrc { .. }),
        "{source:?}"
    );
    // The chunk record: opcode, length (8), start and end time (16), uncompressed size (8),
    // then the u32 CRC.
    let crc = 15086 + 9 + 24;
    bytes[crc..crc + 4].fill(0);
    let source = corrupt_chunk(&bytes);
    assert!(
        matches!(source, mcap::McapError::RecordTooLarge { .. }),
        "{source:?}"
    );
    assert!(records(&bytes).any(|r| r.is_err()));
    assert!(Trajectories::from_bytes(&bytes).is_err());
    // Recovery keeps what precedes the corrupt chunk.
    let (r, _) = recover(&bytes, Cursor::new(Vec::new())).unwrap();
    assert!(r.cut.is_some());
    assert_eq!(r.used_bytes, 15086);
}

/// session_reader and session_recover: a `ccp` metadata record whose first string claims
/// 572 MB (541 MB) in a record of a few hundred bytes. `mcap` reserved the declared length
/// before reading the string (libFuzzer: out-of-memory, malloc(572662306)); now every string of
/// a record is checked against the record first, and the file is corrupt at that record.
#[test]
fn a_string_longer_than_its_record_is_corrupt_not_an_allocation() {
    for (file, len) in [
        (
            "session_reader/metadata-string-length-572-mb.mcap",
            572_662_306,
        ),
        (
            "session_recover/metadata-string-length-541-mb.mcap",
            541_347_872,
        ),
    ] {
        let bytes = std::fs::read(repo(&format!("tests/data/fuzz/{file}"))).unwrap();
        let e = Summary::from_readable_bytes(&bytes).unwrap_err();
        let ccp::session::ReadError::Corrupt { offset: 53, source } = &e else {
            panic!("{file}: {e}");
        };
        assert!(
            matches!(source, mcap::McapError::RecordTooLarge { opcode: 0x0C, len: l } if *l == len),
            "{file}: {source:?}"
        );
        let e = recover(&bytes, Cursor::new(Vec::new())).unwrap_err();
        assert!(
            e.to_string().contains("corrupt MCAP record at byte 53"),
            "{e}"
        );
    }
}

// ---- every crash input, through its target's checks ----

/// The checks of the fuzz target `target` on `bytes` (the targets in fuzz/fuzz_targets assert
/// more; these are the "never panic" part plus the cheap invariants).
fn run_target(target: &str, bytes: &[u8]) {
    let text = std::str::from_utf8(bytes).ok();
    match target {
        "gait_csv" => {
            if let Ok(g) = ccp::gait::parse_csv(bytes, "fuzz.csv", &[]) {
                for period in [None, Some(1.1), Some(0.01)] {
                    let _ = ccp::gait::cycles::demonstration(&g, period);
                }
            }
        }
        "model_ron" => {
            if let Some(Ok(m)) = text.map(ccp::model::ModelFile::parse) {
                let ron = m.to_ron();
                assert_eq!(ccp::model::ModelFile::parse(&ron).unwrap().to_ron(), ron);
            }
        }
        "params_ron" => {
            if let Some(Ok(p)) = text.map(ccp::theta::ParamsFile::parse) {
                let ron = p.to_ron();
                assert_eq!(ccp::theta::ParamsFile::parse(&ron).unwrap().to_ron(), ron);
            }
        }
        "config_ron" => {
            if let Some(Ok(c)) = text.map(ccp::config::RunConfig::parse) {
                let _ = c.validate();
                let ron = c.to_commented_ron();
                let back = ccp::config::RunConfig::parse(&ron).unwrap();
                assert_eq!(back.to_commented_ron(), ron);
            }
        }
        "protocol_ron" => {
            if let Some(t) = text {
                let _ = ccp::sim::pilot::Protocol::from_ron(t, 0.9);
            }
        }
        "session_reader" => {
            let _ = Summary::from_readable_bytes(bytes);
            for item in records(bytes) {
                let _ = item;
            }
            let _ = Trajectories::from_bytes(bytes);
        }
        "session_recover" => {
            if let Ok((_, out)) = recover(bytes, Cursor::new(Vec::new())) {
                let out = out.into_inner();
                let (again, out2) = recover(&out, Cursor::new(Vec::new())).unwrap();
                assert!(again.cut.is_none());
                assert!(out2.into_inner() == out);
            }
        }
        "can_frame" => {
            for (id, data) in can_records(bytes) {
                if let Ok(f) = Frame::new(id, &data) {
                    let _ = decode(&f);
                }
            }
        }
        "slcan_line" => {
            let _ = decode_line(bytes);
        }
        other => panic!("tests/data/fuzz/{other}: no such fuzz target"),
    }
}

#[test]
fn every_crash_input_is_handled() {
    let dirs = std::fs::read_dir(repo("tests/data/fuzz")).expect("tests/data/fuzz");
    let mut checked = 0;
    for dir in dirs {
        let dir = dir.unwrap().path();
        let target = dir.file_name().unwrap().to_string_lossy().into_owned();
        for (p, bytes) in files(&format!("tests/data/fuzz/{target}")) {
            let r = std::panic::catch_unwind(|| run_target(&target, &bytes));
            assert!(r.is_ok(), "{}: the {target} checks panicked", p.display());
            checked += 1;
        }
    }
    assert!(checked > 0, "tests/data/fuzz holds no crash inputs");
}

/// Every fuzz target of `fuzz/fuzz_targets/` has its seed folder, and the folder is not empty
/// (`files` fails on a missing one): a target without seeds would be fuzzed from nothing and
/// its seed checks here would pass vacuously.
#[test]
fn every_fuzz_target_has_seeds() {
    let targets = std::fs::read_dir(repo("fuzz/fuzz_targets")).expect("fuzz/fuzz_targets");
    let mut n = 0;
    for t in targets {
        let path = t.unwrap().path();
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        files(&format!("fuzz/seeds/{name}"));
        n += 1;
    }
    assert_eq!(n, 9, "fuzz targets");
}
