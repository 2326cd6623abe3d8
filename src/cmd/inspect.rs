//! `ccp inspect`: what an artifact is — its kind, version, joints, and for a session its
//! channels, message counts, time range, configuration summary and attachments. Reads RON
//! artifacts (`dmp_model`, `ccp_params`, `run_config`) and MCAP sessions (`-`: standard input).
//!
//! `--candump` writes a session's CAN traffic (`/can/frames`, recorded by `run --log-can`; with
//! one bus per group of joints each bus's `/can/<group>/frames`, each line naming its bus as the
//! interface) in can-utils' `candump -l` log format instead, one frame a line, `(sec.usec) iface ID#DATA R`,
//! which `canplayer` replays and `cantools decode` and python-can's `CanutilsLogReader` read.
//! The last field is the direction as python-can writes it: `R` received by the controller,
//! `T` sent by it. Times are Unix epoch seconds (the session's `start_utc` plus the log time)
//! when the session has a wall-clock anchor (`run --clock wall`) or `--start-utc` gives one,
//! so that the log lines up with other recordings; otherwise (a simulation) seconds from the
//! session's time origin.

use super::io::{read_input, Output};
use anyhow::{anyhow, bail, Context, Result};
use ccp::config::RunConfig;
use ccp::model::ModelFile;
use ccp::session::provenance::{parse_rfc3339_utc, START_UTC_KEY};
use ccp::session::{self, schema, CanDir, CanFrame, Decoded, Record, RecordKind, Summary};
use ccp::theta::ParamsFile;
use std::fmt::Write as _;
use std::path::PathBuf;

/// The first bytes of every MCAP file.
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Arguments of `ccp inspect`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A RON artifact or an MCAP session; `-` reads standard input.
    pub file: PathBuf,
    /// Write the session's CAN frames (`run --log-can`) as a `candump -l` log instead.
    #[arg(long)]
    pub candump: bool,
    /// With --candump: the log file [default: standard output].
    #[arg(short = 'o', long, value_name = "LOG", requires = "candump")]
    pub output: Option<PathBuf>,
    /// With --candump: the interface name written on every line (a session of one bus per
    /// group of joints names each frame's bus instead: `left`, `right`).
    #[arg(long, default_value = "can0", requires = "candump")]
    pub iface: String,
    /// With --candump: the UTC time of the session's time origin, RFC 3339
    /// (2026-12-17T11:30:04.123456Z), for a session without `start_utc` (a simulation, an
    /// older session) or to replace it.
    #[arg(long, value_name = "TIME", requires = "candump", value_parser = parse_rfc3339_utc)]
    pub start_utc: Option<i128>,
}

/// Runs the stage: the description (or the log) goes to standard output.
pub fn run(args: &Args) -> Result<()> {
    if args.candump {
        return candump(args);
    }
    let input = read_input(&args.file)?;
    let text = if input.bytes.starts_with(MCAP_MAGIC) {
        session(&input.name, &input.bytes).map_err(|e| anyhow!("{}: {e}", input.name))?
    } else {
        ron_artifact(input.text()?).with_context(|| input.name.clone())?
    };
    print!("{text}");
    Ok(())
}

fn session(name: &str, bytes: &[u8]) -> Result<String> {
    let (s, truncated) = Summary::from_readable_bytes(bytes)?;
    if let Some(e) = &truncated {
        warn_truncated(name, e);
    }
    let mut o = String::new();
    writeln!(
        o,
        "kind: session (MCAP), format_version {}, written by ccp {}",
        s.format_version, s.toolkit_version
    )?;
    if let Some(e) = truncated {
        writeln!(o, "TRUNCATED: {e}")?;
    }
    writeln!(o, "joints: {}", s.joints.join(", "))?;
    if let Some((a, b)) = s.time_range_ns {
        writeln!(
            o,
            "time: {:.3} s to {:.3} s ({:.3} s)",
            a as f64 * 1e-9,
            b as f64 * 1e-9,
            (b - a) as f64 * 1e-9
        )?;
    }
    writeln!(
        o,
        "messages: {} in {} chunks, {} bytes",
        s.messages, s.chunks, s.bytes
    )?;
    writeln!(o, "channels:")?;
    for c in &s.channels {
        writeln!(
            o,
            "  {:<24} {:>9} messages  ({})",
            c.topic, c.messages, c.schema
        )?;
    }
    if let Some(meta) = s.metadata.get("ccp") {
        writeln!(o, "run:")?;
        for k in ["bus", "buses", "controller", "protocol", "pilot", "seed"] {
            if let Some(v) = meta.get(k) {
                writeln!(o, "  {k}: {v}")?;
            }
        }
    }
    if let Some(end) = s.metadata.get("ccp_end") {
        let get = |k: &str| end.get(k).map(String::as_str).unwrap_or("?");
        writeln!(
            o,
            "end: {} ticks, interrupted {}, records dropped {}",
            get("ticks"),
            get("interrupted"),
            get("records_dropped")
        )?;
    } else {
        writeln!(o, "end: no end record (the run did not finish writing)")?;
    }
    writeln!(o, "attachments:")?;
    for a in &s.attachments {
        writeln!(o, "  {} ({}, {} bytes)", a.name, a.media_type, a.bytes)?;
    }
    Ok(o)
}

/// A session cut short is read up to the cut; standard error says how much that is.
fn warn_truncated(name: &str, e: &session::ReadError) {
    super::warn(&format!(
        "{name}: {e}; the readable part is used (`ccp recover {name} -o FIXED.mcap` rebuilds a complete file)"
    ));
}

fn ron_artifact(text: &str) -> Result<String> {
    let kind = ron_kind(text);
    let mut o = String::new();
    match kind.as_deref() {
        Some(ccp::model::KIND) => {
            let m = ModelFile::parse(text)?;
            writeln!(o, "kind: dmp_model, format_version {}, written by ccp {}", m.format_version, m.toolkit_version)?;
            writeln!(o, "period: {} s ({})", m.period_s, m.source.period_from)?;
            writeln!(o, "source: {} (sha256 {}, {}, {} cycles)", m.source.file, m.source.sha256, m.source.shape, m.source.cycles)?;
            for j in &m.joints {
                writeln!(o, "  {}: {} kernels, {}, nMSE {:.3e}, max error {:.3}°", j.name, j.weights.len(), j.solver, j.fit.nmse, j.fit.max_error_deg)?;
            }
        }
        Some(ccp::theta::KIND) => {
            let p = ParamsFile::parse(text)?;
            writeln!(o, "kind: ccp_params, format_version {}", p.format_version)?;
            for (j, t) in &p.joints {
                let e = t.effective();
                writeln!(o, "  {j}: c_k {} c_d {} k_p {} k_d {}  (c_k·k_p {:.4}, c_k·k_d {:.4}, c_d·k_p {:.4}, c_d·k_d {:.4})", t.c_k, t.c_d, t.k_p, t.k_d, e[0], e[1], e[2], e[3])?;
            }
        }
        Some(ccp::config::KIND) => {
            let c = RunConfig::parse(text)?;
            writeln!(o, "kind: run_config, format_version {}", c.format_version)?;
            writeln!(o, "  bus {}, controller {}, protocol {}, pilot {}, seed {}, {} Hz, clock {}", c.bus, c.controller, c.protocol, c.pilot, c.seed, c.rate_hz, c.clock)?;
        }
        Some(ccp::sim::profile::PILOT_KIND) => {
            let p = ccp::sim::profile::PilotProfile::from_ron(text)?;
            let b = &p.body;
            let gait = match &p.gait {
                ccp::sim::profile::Gait::Shipped => "the shipped clinical curves (Schwartz 2008)".to_string(),
                ccp::sim::profile::Gait::Curves(c) => format!("own curves: {}", c.iter().map(|s| s.speed.name()).collect::<Vec<_>>().join(", ")),
            };
            writeln!(o, "kind: pilot, format_version {}, name {}", ccp::sim::profile::PILOT_FORMAT_VERSION, b.name)?;
            writeln!(o, "  body {} m, {} kg (leg {:.3} m, thigh {:.3} m, shank {:.3} m); cuffs {} N/m, {} N·s/m", b.height_m, b.mass_kg, b.leg_length_m(), b.thigh_m(), b.shank_m(), b.cuff_stiffness_n_per_m, b.cuff_damping_ns_per_m)?;
            writeln!(o, "  gait: {gait}; variability: period SD {}, amplitude SD {}", p.variability.period_sd_frac, p.variability.amplitude_sd_frac)?;
            writeln!(o, "  source: {}", p.provenance.source)?;
        }
        Some(k) => return Err(anyhow!("unknown artifact kind `{k}` (expected dmp_model, ccp_params, run_config, pilot, or an MCAP session)")),
        None => return Err(anyhow!("neither an MCAP session nor a RON artifact with a `kind` field")),
    }
    Ok(o)
}

fn ron_kind(text: &str) -> Option<String> {
    #[derive(serde::Deserialize)]
    struct Header {
        kind: Option<String>,
    }
    let h: Header = ron::Options::default()
        .with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
        .from_str(text)
        .ok()?;
    h.kind
}

/// `--candump`: the session's `/can/frames` as a `candump -l` log.
fn candump(args: &Args) -> Result<()> {
    if args.iface.is_empty() || args.iface.contains(char::is_whitespace) || args.iface.contains('#')
    {
        bail!(
            "--iface: `{}` is not an interface name (expected e.g. can0)",
            args.iface
        );
    }
    let out = Output::create(args.output.as_deref(), &[&args.file])?;
    let input = read_input(&args.file)?;
    if !input.bytes.starts_with(MCAP_MAGIC) {
        bail!(
            "{}: not an MCAP session (--candump reads the CAN frames of a session)",
            input.name
        );
    }
    let log = candump_log(&input.name, &input.bytes, &args.iface, args.start_utc)
        .map_err(|e| anyhow!("{}: {e}", input.name))?;
    out.commit(log.as_bytes())
}

fn candump_log(name: &str, bytes: &[u8], iface: &str, start_utc: Option<i128>) -> Result<String> {
    let (summary, truncated) = Summary::from_readable_bytes(bytes)?;
    let recorded = summary
        .metadata
        .get(session::METADATA_NAME)
        .and_then(|m| m.get(START_UTC_KEY));
    let start_unix_ns = match (start_utc, recorded) {
        (Some(t), _) => Some(t),
        (None, Some(s)) => {
            Some(parse_rfc3339_utc(s).map_err(|e| anyhow!("metadata `{START_UTC_KEY}`: {e}"))?)
        }
        (None, None) => None,
    };
    if let Some(e) = &truncated {
        warn_truncated(name, e);
    }
    // One bus per group of joints: each frame's line names its bus (channels in bus order).
    let buses: Vec<&str> = summary
        .channels
        .iter()
        .filter_map(|c| schema::bus_of_topic(&c.topic))
        .collect();
    if summary.channel(schema::CAN_FRAME_TOPIC).is_none() && buses.is_empty() {
        bail!(
            "no {} channel: record the session with `ccp run --log-can`",
            schema::CAN_FRAME_TOPIC
        );
    }
    let mut log = String::new();
    for item in session::records(bytes).only(&[RecordKind::CanFrame]) {
        match item {
            Ok(Decoded::Record(Record::CanFrame(f))) => {
                let iface = buses.get(usize::from(f.bus)).copied().unwrap_or(iface);
                candump_line(&mut log, &f, iface, start_unix_ns)
            }
            Ok(_) => {}
            // Reported above: the frames before the cut are the log.
            Err(session::ReadError::Truncated { .. }) => break,
            Err(e) => return Err(e.into()),
        }
    }
    Ok(log)
}

/// One frame as can-utils writes it, with python-can's direction field:
/// `(0000000001.250000) can0 180#1A2B… R`; 3 hex digits of a standard id, 8 of an extended
/// one. `start_unix_ns`: the session's origin on the Unix epoch, if known.
fn candump_line(log: &mut String, f: &CanFrame, iface: &str, start_unix_ns: Option<i128>) {
    let t = start_unix_ns.unwrap_or(0) + i128::from(f.t_ns);
    let (sec, usec) = (
        t.div_euclid(1_000_000_000),
        t.rem_euclid(1_000_000_000) / 1_000,
    );
    let _ = write!(log, "({sec:010}.{usec:06}) {iface} ");
    let _ = if f.extended {
        write!(log, "{:08X}#", f.id)
    } else {
        write!(log, "{:03X}#", f.id)
    };
    for b in f.payload() {
        let _ = write!(log, "{b:02X}");
    }
    log.push_str(match f.dir {
        CanDir::Rx => " R\n",
        CanDir::Tx => " T\n",
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_written_as_candump_log_lines() {
        let mut log = String::new();
        let mut f = CanFrame {
            t_ns: 1_250_000_999,
            dir: session::CanDir::Rx,
            id: 0x180,
            extended: false,
            dlc: 3,
            data: [0x1A, 0x2B, 0x0C, 9, 9, 9, 9, 9],
            bus: 0,
        };
        candump_line(&mut log, &f, "can0", None);
        f.t_ns = 12_345_678_901_000_000;
        f.id = 0x1234_5678;
        f.extended = true;
        f.dlc = 0;
        f.dir = session::CanDir::Tx;
        candump_line(&mut log, &f, "vcan1", None);
        // On the epoch: 2026-12-17T11:30:04.123456Z plus 1.250000999 s.
        f.t_ns = 1_250_000_999;
        candump_line(&mut log, &f, "can0", Some(1_797_507_004_123_456_000));
        assert_eq!(
            log,
            "(0000000001.250000) can0 180#1A2B0C R\n(0012345678.901000) vcan1 12345678# T\n\
             (1797507005.373456) can0 12345678# T\n"
        );
    }
}
