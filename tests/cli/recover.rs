//! Sessions survive crashes: a real SIGKILL mid-run and `ccp recover`; SIGTERM keeps every
//! tick; a write error mid-run (a file size limit) stops the controller cleanly and says what
//! was lost; a stream that cannot be written fails before the run.

use crate::common::{validate, Workdir};
use ccp::session::{JointState, Summary, Trajectories};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The joint states of the knee in the complete session `name`.
fn knee_states(wd: &Workdir, name: &str) -> Vec<JointState> {
    let bytes = std::fs::read(wd.path(name)).unwrap();
    let t = Trajectories::from_bytes(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
    t.joint("knee").expect("a knee channel").to_vec()
}

/// Asserts that the `seq` numbers are 0, 1, 2, … (no tick lost inside the span).
fn assert_contiguous(states: &[JointState]) {
    for (i, s) in states.iter().enumerate() {
        assert_eq!(s.seq, i as u64, "seq gap at record {i} (t = {} ns)", s.t_ns);
    }
}

/// The number in `text` right before `suffix` (e.g. "1234 ticks").
fn number_before(text: &str, suffix: &str) -> u64 {
    let at = text
        .find(suffix)
        .unwrap_or_else(|| panic!("{suffix:?} not in:\n{text}"));
    let digits: String = text[..at]
        .trim_end()
        .chars()
        .rev()
        .take_while(char::is_ascii_digit)
        .collect();
    digits.chars().rev().collect::<String>().parse().unwrap()
}

#[test]
fn a_killed_run_is_recovered_losing_at_most_a_chunk_and_a_flush_period() {
    let wd = Workdir::new();
    let mut child = wd
        .command(&["run", "--clock", "wall", "-o", "s.mcap"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The line comes right before the first tick: from then on the loop runs in real time.
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    stderr.read_line(&mut line).unwrap();
    assert!(
        line.starts_with("session: writing s.mcap.partial"),
        "{line}"
    );
    let started = Instant::now();
    std::thread::sleep(Duration::from_millis(2500));
    child.kill().unwrap(); // SIGKILL
    let elapsed = started.elapsed();
    child.wait().unwrap();
    assert!(!wd.exists("s.mcap"), "a killed run has no finished file");
    assert!(wd.exists("s.mcap.partial"), "{:?}", wd.files());

    // The toolkit reads the broken file directly and says how much it holds.
    let r = wd.run(&["inspect", "s.mcap.partial"]).ok();
    assert!(r.stdout().contains("TRUNCATED"), "{}", r.stdout());
    let r = r.stderr_has("truncated session").stderr_has("ccp recover");

    let rec = wd
        .run(&["recover", "s.mcap.partial", "-o", "fixed.mcap"])
        .ok()
        .stderr_has("truncated session")
        .stderr_has("/joint/knee/state")
        .stderr_has("bytes of")
        .stderr_has("no `ccp_end` record");
    drop(r);
    let v = validate(&wd, "fixed.mcap");
    assert!(v["metadata"].get("ccp_end").is_none(), "{v}");
    let r = wd.run(&["inspect", "fixed.mcap"]).ok();
    assert!(!r.stdout().contains("TRUNCATED"), "{}", r.stdout());

    let states = knee_states(&wd, "fixed.mcap");
    assert_contiguous(&states);
    assert_eq!(
        v["channels"]["/joint/knee/state"].as_u64(),
        Some(states.len() as u64)
    );
    let dt_ns = states[1].t_ns - states[0].t_ns;
    // Tick k runs at k·dt after the loop starts, which is after the line: at most this many
    // ticks had run at the kill.
    let ran = elapsed.as_nanos() as u64 / dt_ns + 1;
    let lost = ran.saturating_sub(states.len() as u64);
    eprintln!(
        "killed after {:.3} s of loop: at most {ran} ticks ran, {} recovered, at most {lost} lost\n{}",
        elapsed.as_secs_f64(),
        states.len(),
        rec.stderr()
    );
    // A chunk closes every 1 s of log time and the writer flushes once per wall second.
    let bound = 2 * 1_000_000_000 / dt_ns;
    assert!(lost <= bound, "{lost} ticks lost, more than {bound}");
}

/// A file's records, each chunk's decompressed, without what depends on where the records are
/// or how the chunks were compressed (offsets, compressed sizes, the footer, the data end's
/// CRC): a session's records rebuilt into the same chunks compare equal.
fn records(file: &[u8]) -> Vec<String> {
    use mcap::records::Record;
    mcap::read::LinearReader::new(file)
        .unwrap()
        .filter_map(|r| match r.unwrap() {
            Record::Chunk { header: h, data } => {
                assert_eq!(h.compression, "zstd");
                let data = zstd::decode_all(&data[..]).unwrap();
                Some(format!(
                    "chunk {} {} {} {} {data:?}",
                    h.message_start_time,
                    h.message_end_time,
                    h.uncompressed_size,
                    h.uncompressed_crc
                ))
            }
            Record::ChunkIndex(i) => Some(format!(
                "chunk index {} {} {}",
                i.message_start_time, i.message_end_time, i.uncompressed_size
            )),
            Record::AttachmentIndex(i) => Some(format!("attachment index {}", i.name)),
            Record::MetadataIndex(i) => Some(format!("metadata index {}", i.name)),
            Record::Footer(_) | Record::SummaryOffset(_) | Record::DataEnd(_) => None,
            other => Some(format!("{other:?}")),
        })
        .collect()
}

/// `run` compresses its chunks at zstd level −3 in one call each, `recover` writes through the
/// `mcap` crate (level 1, streamed): the same records in the same chunks, other zstd frames.
#[test]
fn recovering_a_complete_session_gives_the_same_records_in_the_same_chunks() {
    let wd = Workdir::new();
    wd.run(&["run", "--cycles", "2", "-o", "s.mcap"]).ok();
    wd.run(&["recover", "s.mcap", "-o", "r.mcap"])
        .ok()
        .stderr_has("a complete session; nothing was lost")
        .stderr_has("; 0 bytes of");
    let (a, b) = (
        std::fs::read(wd.path("s.mcap")).unwrap(),
        std::fs::read(wd.path("r.mcap")).unwrap(),
    );
    let want = records(&a);
    let chunks = want.iter().filter(|r| r.starts_with("chunk ")).count();
    assert!(chunks >= 2, "{chunks} chunks");
    assert!(records(&b) == want, "the rebuilt file's records differ");
    // Standard input to standard output.
    let r = wd.run_stdin(&["recover", "-", "-o", "-"], &a).ok();
    assert!(
        r.out.stdout == b,
        "recover - -o - differs from recover s.mcap"
    );
}

#[test]
fn recover_refuses_what_is_not_mcap_or_holds_nothing() {
    let wd = Workdir::new();
    wd.write("x.mcap", "not a session at all");
    wd.run(&["recover", "x.mcap", "-o", "y.mcap"])
        .fails_with("x.mcap: not an MCAP file");
    wd.write("e.mcap", b"\x89MCAP0\r\n");
    wd.run(&["recover", "e.mcap", "-o", "y.mcap"])
        .fails_with("e.mcap: nothing to recover");
    assert!(!wd.exists("y.mcap"), "{:?}", wd.files());
    wd.run(&["run", "--cycles", "1", "-o", "s.mcap"]).ok();
    wd.run(&["recover", "s.mcap", "-o", "s.mcap"])
        .fails_with("the output is also an input");
}

#[test]
fn a_partial_file_left_by_a_killed_run_is_never_overwritten() {
    let wd = Workdir::new();
    wd.write("s.mcap.partial", "data of a killed run");
    wd.run(&["run", "--cycles", "1", "-o", "s.mcap"])
        .fails_with("s.mcap.partial exists")
        .stderr_has("ccp recover s.mcap.partial");
    assert_eq!(wd.read("s.mcap.partial"), "data of a killed run");
    assert!(!wd.exists("s.mcap"));
}

#[test]
fn sigterm_keeps_every_tick_and_finalises_the_file() {
    let wd = Workdir::new();
    let (code, err) = wd.run_then_signal(
        &["run", "--clock", "wall", "-o", "s.mcap"],
        "TERM",
        Duration::from_millis(1500),
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(!wd.exists("s.mcap.partial"), "{:?}", wd.files());
    let summary = Summary::from_path(&wd.path("s.mcap")).unwrap();
    let end = &summary.metadata["ccp_end"];
    assert_eq!(end["interrupted"], "true");
    // No record dropped: the writer's queue holds 2^14 records (session::options), over 5 s
    // of this run's 3 records a tick, so only a writer thread stalled that long could drop one.
    assert_eq!(end["records_dropped"], "0");
    let ticks: u64 = end["ticks"].parse().unwrap();
    assert_eq!(number_before(&err, " ticks"), ticks, "{err}");
    let states = knee_states(&wd, "s.mcap");
    assert_contiguous(&states);
    assert_eq!(states.len() as u64, ticks, "every tick is in the file");
    // 1.5 s after the first tick (run_then_signal waits for readiness), less up to 0.5 s of
    // stall (see ctrl_c_finalises_a_readable_session).
    assert!(ticks >= 1000, "{ticks} ticks before the signal");
}

/// `ccp run …` in `wd` under a file size limit of `blocks` (of 512 bytes in dash, 1024 in
/// bash), SIGXFSZ ignored: a write past the limit fails with EFBIG, as on a full disk,
/// without root.
fn run_with_file_limit(wd: &Workdir, blocks: u32, args: &str) -> std::process::Output {
    Command::new("sh")
        .arg("-c")
        .arg(format!(
            "trap '' XFSZ; ulimit -f {blocks}; exec \"$CCP\" {args}"
        ))
        .env("CCP", env!("CARGO_BIN_EXE_ccp"))
        .current_dir(wd.path(""))
        .output()
        .unwrap()
}

#[test]
fn a_write_error_mid_run_stops_the_controller_cleanly_and_says_what_was_lost() {
    let wd = Workdir::new();
    // 300 or 600 KiB: past the first chunks (about 180 KB a second), before the end (4.4 s);
    // in real time, so that the loop is still running when the writer fails.
    let out = run_with_file_limit(&wd, 600, "run --clock wall --cycles 4 -o s.mcap");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    for needle in [
        "s.mcap: cannot write the session",
        "File too large",
        "records lost",
        "s.mcap.partial keeps at least the",
        "ccp recover s.mcap.partial",
        "stopped with the 100 ms ramp to zero torque",
    ] {
        assert!(err.contains(needle), "{needle:?} not in:\n{err}");
    }
    assert!(!wd.exists("s.mcap"), "no file at the output path");
    let lost = number_before(&err, " records lost");
    // "keeps at least the N messages up to": what the last flush made durable.
    let kept = number_before(&err, " messages up to");
    assert!(lost > 0 && kept > 0, "{err}");
    // Recover gets back at least what the message says the partial file keeps (more when
    // the write that failed came after a chunk had been completed).
    let r = wd
        .run(&["recover", "s.mcap.partial", "-o", "fixed.mcap"])
        .ok();
    let recovered = number_before(&r.stderr(), " messages in");
    assert!(
        recovered >= kept && recovered <= kept + lost,
        "{recovered} recovered, {kept} kept, {lost} lost\n{}",
        r.stderr()
    );
    let states = knee_states(&wd, "fixed.mcap");
    assert_contiguous(&states);
    validate(&wd, "fixed.mcap");
}

#[test]
fn a_stream_that_cannot_be_written_fails_before_the_run() {
    let wd = Workdir::new();
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let out = wd
        .command(&["run", "--cycles", "1", "-o", "-"])
        .stdout(full)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("standard output: cannot write the session")
            && err.contains("No space left on device"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn recover_of_a_target_that_only_has_its_partial_file_names_the_file_to_use() {
    let wd = Workdir::new();
    wd.run(&["run", "--cycles", "2", "-o", "whole.mcap"]).ok();
    let bytes = std::fs::read(wd.path("whole.mcap")).unwrap();
    wd.write("s.mcap.partial", &bytes[..bytes.len() * 2 / 3]);
    wd.run(&["recover", "s.mcap", "-o", "fixed.mcap"])
        .fails_with(
        "s.mcap: no such file, but s.mcap.partial is there (the session of a run to s.mcap that \
         was killed, or is still writing): `ccp recover s.mcap.partial -o s.mcap`",
    );
    assert!(!wd.exists("fixed.mcap"));
    // The advice works.
    wd.run(&["recover", "s.mcap.partial", "-o", "s.mcap"])
        .ok()
        .stderr_has("truncated session");
    assert!(!knee_states(&wd, "s.mcap").is_empty());
    // Neither file: the plain error.
    wd.run(&["recover", "none.mcap", "-o", "x.mcap"])
        .fails_with("none.mcap: cannot read");
}

/// A block session (`--encoding protobuf-block`) killed mid-run: the blocks close at every
/// wall flush, so what `recover` gets back is bounded as for the default; a complete block
/// session is recovered byte for byte.
#[test]
fn a_killed_block_session_is_recovered_within_the_same_bound() {
    let wd = Workdir::new();
    let mut child = wd
        .command(&[
            "run",
            "--clock",
            "wall",
            "--encoding",
            "protobuf-block",
            "-o",
            "s.mcap",
        ])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    stderr.read_line(&mut line).unwrap();
    assert!(
        line.starts_with("session: writing s.mcap.partial"),
        "{line}"
    );
    let started = Instant::now();
    std::thread::sleep(Duration::from_millis(2500));
    child.kill().unwrap();
    let elapsed = started.elapsed();
    child.wait().unwrap();
    wd.run(&["recover", "s.mcap.partial", "-o", "fixed.mcap"])
        .ok()
        .stderr_has("/joint/knee/state");
    let v = validate(&wd, "fixed.mcap");
    assert_eq!(v["metadata"]["ccp"]["encoding"], "protobuf-block");
    let states = knee_states(&wd, "fixed.mcap");
    assert!(!states.is_empty());
    assert_contiguous(&states);
    let dt_ns = states[1].t_ns - states[0].t_ns;
    let ran = elapsed.as_nanos() as u64 / dt_ns + 1;
    let lost = ran.saturating_sub(states.len() as u64);
    let bound = 2 * 1_000_000_000 / dt_ns;
    assert!(lost <= bound, "{lost} ticks lost, more than {bound}");

    wd.run(&[
        "run",
        "--cycles",
        "2",
        "--encoding",
        "protobuf-block-f32",
        "-o",
        "c.mcap",
    ])
    .ok();
    wd.run(&["recover", "c.mcap", "-o", "r.mcap"])
        .ok()
        .stderr_has("a complete session; nothing was lost");
    // The same records in the same chunks (`recover` recompresses through the `mcap` crate:
    // other zstd frames; see the complete default session's test above).
    assert!(
        records(&std::fs::read(wd.path("c.mcap")).unwrap())
            == records(&std::fs::read(wd.path("r.mcap")).unwrap()),
        "the rebuilt block session's records differ from the complete one's"
    );
}
