//! Where a field session came from: its UTC start time, the user's `--meta key=value` pairs, and
//! output names from a template (`sessions/{date}-{seq}.mcap`) that never overwrite a session.
//!
//! The clock is injected ([`UtcClock`]) and so is the file-system test of the template, so that
//! everything here is plain, deterministic code. `ccp run` records `start_utc` only with the
//! wall clock: a simulated run's times are simulated, and the same seed must give the same
//! bytes (`make reproduce`), so it has no wall-clock anchor to record and records none.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Metadata key of the UTC time of the session's time origin (`t_ns` = 0), RFC 3339.
pub const START_UTC_KEY: &str = "start_utc";

/// Longest key of a `--meta` pair, bytes.
pub const MAX_META_KEY: usize = 64;

/// A source of UTC time, ns since the Unix epoch (injected: tests pass a fixed one).
pub trait UtcClock {
    /// Now, ns since 1970-01-01T00:00:00Z.
    fn now_unix_ns(&self) -> i128;
}

/// [`UtcClock`] from the system clock.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemUtc;

impl UtcClock for SystemUtc {
    fn now_unix_ns(&self) -> i128 {
        match SystemTime::now().duration_since(UNIX_EPOCH) {
            Ok(d) => d.as_nanos() as i128,
            Err(e) => -(e.duration().as_nanos() as i128),
        }
    }
}

/// A clock that always says the same time.
#[derive(Debug, Clone, Copy)]
pub struct FixedUtc(pub i128);

impl UtcClock for FixedUtc {
    fn now_unix_ns(&self) -> i128 {
        self.0
    }
}

/// A UTC time broken into calendar fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Civil {
    year: i64,
    month: u32,
    day: u32,
    hour: u32,
    minute: u32,
    second: u32,
    nanos: u32,
}

const NS_PER_S: i128 = 1_000_000_000;
const S_PER_DAY: i64 = 86_400;

impl Civil {
    fn from_unix_ns(t: i128) -> Self {
        let (secs, nanos) = (t.div_euclid(NS_PER_S) as i64, t.rem_euclid(NS_PER_S) as u32);
        let (days, s) = (
            secs.div_euclid(S_PER_DAY),
            secs.rem_euclid(S_PER_DAY) as u32,
        );
        let (year, month, day) = civil_from_days(days);
        Self {
            year,
            month,
            day,
            hour: s / 3600,
            minute: s / 60 % 60,
            second: s % 60,
            nanos,
        }
    }

    fn to_unix_ns(self) -> i128 {
        let days = days_from_civil(self.year, self.month, self.day);
        let secs = days * S_PER_DAY + i64::from(self.hour * 3600 + self.minute * 60 + self.second);
        i128::from(secs) * NS_PER_S + i128::from(self.nanos)
    }
}

/// Days since 1970-01-01 → (year, month, day), proleptic Gregorian (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

/// (year, month, day) → days since 1970-01-01, the inverse of [`civil_from_days`].
fn days_from_civil(year: i64, month: u32, day: u32) -> i64 {
    let y = if month <= 2 { year - 1 } else { year };
    let era = y.div_euclid(400);
    let yoe = y.rem_euclid(400);
    let m = i64::from(month);
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + i64::from(day) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

fn days_in_month(year: i64, month: u32) -> u32 {
    let leap = (year % 4 == 0 && year % 100 != 0) || year % 400 == 0;
    match month {
        2 if leap => 29,
        2 => 28,
        4 | 6 | 9 | 11 => 30,
        _ => 31,
    }
}

/// `t` (ns since the Unix epoch) as RFC 3339 UTC with microseconds:
/// `2026-12-17T11:30:04.123456Z`.
pub fn rfc3339_utc(t_unix_ns: i128) -> String {
    let c = Civil::from_unix_ns(t_unix_ns);
    format!(
        "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}.{:06}Z",
        c.year,
        c.month,
        c.day,
        c.hour,
        c.minute,
        c.second,
        c.nanos / 1000
    )
}

/// Parses an RFC 3339 UTC time (`YYYY-MM-DDTHH:MM:SS[.fraction]Z`, up to 9 fraction digits,
/// `Z` or `+00:00`) into ns since the Unix epoch. Other offsets are refused: a session's
/// `start_utc` is always UTC.
pub fn parse_rfc3339_utc(s: &str) -> Result<i128, TimeError> {
    let bad = |problem| TimeError {
        text: s.to_string(),
        problem,
    };
    let body = s
        .strip_suffix('Z')
        .or_else(|| s.strip_suffix("+00:00"))
        .ok_or_else(|| bad(TimeProblem::NoZ))?;
    let (date, time) = body
        .split_once(['T', 't'])
        .ok_or_else(|| bad(TimeProblem::NoT))?;
    let (hms, frac) = time.split_once('.').unwrap_or((time, ""));
    let num = |part: &str, len: usize| -> Result<u32, TimeError> {
        match part.len() == len && part.bytes().all(|b| b.is_ascii_digit()) {
            true => part.parse().map_err(|_| bad(TimeProblem::NotANumber)),
            false => Err(bad(TimeProblem::Digits)),
        }
    };
    let d: Vec<&str> = date.split('-').collect();
    let t: Vec<&str> = hms.split(':').collect();
    if d.len() != 3 || t.len() != 3 {
        return Err(bad(TimeProblem::Shape));
    }
    if frac.len() > 9 || (time.contains('.') && frac.is_empty()) {
        return Err(bad(TimeProblem::Fraction));
    }
    let nanos = match frac.is_empty() {
        true => 0,
        false => num(frac, frac.len())? * 10u32.pow(9 - frac.len() as u32),
    };
    let c = Civil {
        year: i64::from(num(d[0], 4)?),
        month: num(d[1], 2)?,
        day: num(d[2], 2)?,
        hour: num(t[0], 2)?,
        minute: num(t[1], 2)?,
        second: num(t[2], 2)?,
        nanos,
    };
    let valid = (1..=12).contains(&c.month)
        && (1..=days_in_month(c.year, c.month)).contains(&c.day)
        && c.hour < 24
        && c.minute < 60
        && c.second < 60;
    match valid {
        true => Ok(c.to_unix_ns()),
        false => Err(bad(TimeProblem::OutOfRange)),
    }
}

/// A time that [`parse_rfc3339_utc`] refuses.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{text:?} is not an RFC 3339 UTC time ({problem}; expected e.g. 2026-12-17T11:30:04.123456Z)"
)]
pub struct TimeError {
    /// The text given.
    pub text: String,
    /// What is wrong with it.
    pub problem: TimeProblem,
}

/// What is wrong with a time that is not RFC 3339 UTC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TimeProblem {
    /// Neither `Z` nor `+00:00` at the end.
    #[error("no Z at the end")]
    NoZ,
    /// No `T` between date and time.
    #[error("no T between date and time")]
    NoT,
    /// A field is not a number.
    #[error("a field is not a number")]
    NotANumber,
    /// A field has the wrong number of digits.
    #[error("a field has the wrong number of digits")]
    Digits,
    /// Not `YYYY-MM-DD` and `HH:MM:SS`.
    #[error("expected YYYY-MM-DD and HH:MM:SS")]
    Shape,
    /// A decimal point without 1 to 9 digits after it.
    #[error("1 to 9 digits after the decimal point")]
    Fraction,
    /// A month, day, hour, minute or second out of range.
    #[error("a field is out of range")]
    OutOfRange,
}

/// Why a `--meta` pair or an output template was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProvenanceError {
    /// A `--meta` argument that is not `key=value` with a valid key.
    #[error("--meta {given:?}: {why} (expected KEY=VALUE, KEY [a-z][a-z0-9_]* of at most {MAX_META_KEY} bytes, e.g. subject=S03)")]
    Meta {
        /// The argument.
        given: String,
        /// What is wrong.
        why: String,
    },
    /// A key given twice, or one the session already sets.
    #[error("--meta {key}: {why}")]
    MetaKey {
        /// The key.
        key: String,
        /// Given twice, or set by ccp.
        why: String,
    },
    /// An output template with an unknown or unclosed placeholder.
    #[error("-o {template:?}: {why} (placeholders: {{date}}, {{time}}, {{seq}}; {{{{ and }}}} for braces)")]
    Template {
        /// The template.
        template: String,
        /// What is wrong.
        why: String,
    },
    /// Every `{seq}` up to the limit is taken, or a template without `{seq}` names a file
    /// that exists.
    #[error("-o {template:?}: {why}")]
    Taken {
        /// The template.
        template: String,
        /// What exists.
        why: String,
    },
}

/// A `--meta KEY=VALUE` argument: the key `[a-z][a-z0-9_]*` (at most [`MAX_META_KEY`]
/// bytes), the value any text without control characters (it may be empty).
pub fn parse_meta(arg: &str) -> Result<(String, String), ProvenanceError> {
    let bad = |why: &str| ProvenanceError::Meta {
        given: arg.to_string(),
        why: why.to_string(),
    };
    let (key, value) = arg.split_once('=').ok_or_else(|| bad("no `=`"))?;
    if !super::header::is_joint_name(key) {
        return Err(bad("the key is not [a-z][a-z0-9_]*"));
    }
    if key.len() > MAX_META_KEY {
        return Err(bad("the key is too long"));
    }
    if value.chars().any(char::is_control) {
        return Err(bad("the value holds a control character"));
    }
    Ok((key.to_string(), value.to_string()))
}

/// Adds the `--meta` pairs to a session's `ccp` metadata, after ccp's own keys (so a user key
/// cannot replace `seed` or `bus`): a key given twice, one of
/// [`RESERVED_KEYS`](super::RESERVED_KEYS), [`START_UTC_KEY`] or one already in `metadata`
/// is an error naming it.
pub fn add_meta(
    metadata: &mut BTreeMap<String, String>,
    pairs: &[(String, String)],
) -> Result<(), ProvenanceError> {
    let taken = |key: &str| ProvenanceError::MetaKey {
        key: key.to_string(),
        why: "is set by ccp itself; choose another key".to_string(),
    };
    let mut given = BTreeMap::new();
    for (k, v) in pairs {
        if given.insert(k.as_str(), v.as_str()).is_some() {
            return Err(ProvenanceError::MetaKey {
                key: k.clone(),
                why: "given twice".to_string(),
            });
        }
        if super::RESERVED_KEYS.contains(&k.as_str())
            || k == START_UTC_KEY
            || metadata.contains_key(k)
        {
            return Err(taken(k));
        }
    }
    for (k, v) in given {
        metadata.insert(k.to_string(), v.to_string());
    }
    Ok(())
}

/// Most sessions one template gives per expansion of its other placeholders.
pub const MAX_SEQ: u32 = 9999;

/// Is `path` an output template (does it hold a `{`)?
pub fn is_template(path: &Path) -> bool {
    path.to_string_lossy().contains(['{', '}'])
}

/// The file name an output template gives at `now`: `{date}` is the UTC date `YYYY-MM-DD`,
/// `{time}` the UTC time `HHMMSS`, `{seq}` the smallest number from 001 (three digits at
/// least) such that neither the file nor its `.partial` `exists`. A template without `{seq}`
/// that names an existing file is refused: a template never overwrites a session. A path
/// without braces is returned as it is (a plain `-o s.mcap` replaces `s.mcap`, as before).
pub fn resolve_output(
    template: &Path,
    now_unix_ns: i128,
    exists: impl Fn(&Path) -> bool,
) -> Result<PathBuf, ProvenanceError> {
    if !is_template(template) {
        return Ok(template.to_path_buf());
    }
    let text = template.to_string_lossy().into_owned();
    let pieces = parse_template(&text)?;
    let c = Civil::from_unix_ns(now_unix_ns);
    let date = format!("{:04}-{:02}-{:02}", c.year, c.month, c.day);
    let time = format!("{:02}{:02}{:02}", c.hour, c.minute, c.second);
    let taken = |p: &Path| exists(p) || exists(&super::partial_path(p));
    let expand = |seq: u32| -> PathBuf {
        let mut s = String::new();
        for piece in &pieces {
            match piece {
                Piece::Text(t) => s.push_str(t),
                Piece::Date => s.push_str(&date),
                Piece::Time => s.push_str(&time),
                Piece::Seq => s.push_str(&format!("{seq:03}")),
            }
        }
        PathBuf::from(s)
    };
    if !pieces.contains(&Piece::Seq) {
        let path = expand(0);
        return match taken(&path) {
            false => Ok(path),
            true => Err(ProvenanceError::Taken {
                template: text,
                why: format!(
                    "{} (or its .partial) exists; add {{seq}} to the template",
                    path.display()
                ),
            }),
        };
    }
    (1..=MAX_SEQ)
        .map(expand)
        .find(|p| !taken(p))
        .ok_or_else(|| ProvenanceError::Taken {
            template: text,
            why: format!("every {{seq}} from 001 to {MAX_SEQ} is taken"),
        })
}

/// [`resolve_output`] now, against the file system: the session file `ccp run -o` names.
pub fn session_output(arg: &Path) -> Result<PathBuf, ProvenanceError> {
    resolve_output(arg, SystemUtc.now_unix_ns(), Path::exists)
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Piece {
    Text(String),
    Date,
    Time,
    Seq,
}

fn parse_template(text: &str) -> Result<Vec<Piece>, ProvenanceError> {
    let bad = |why: String| ProvenanceError::Template {
        template: text.to_string(),
        why,
    };
    let mut pieces = Vec::new();
    let mut literal = String::new();
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if let Some(r) = rest.strip_prefix("{{").or_else(|| rest.strip_prefix("}}")) {
            literal.push(c);
            rest = r;
        } else if c == '}' {
            return Err(bad("a `}` without its `{`".into()));
        } else if c == '{' {
            let end = rest
                .find('}')
                .ok_or_else(|| bad("a `{` without its `}`".into()))?;
            pieces.push(Piece::Text(std::mem::take(&mut literal)));
            pieces.push(match &rest[1..end] {
                "date" => Piece::Date,
                "time" => Piece::Time,
                "seq" => Piece::Seq,
                other => return Err(bad(format!("unknown placeholder {{{other}}}"))),
            });
            rest = &rest[end + 1..];
        } else {
            literal.push(c);
            rest = &rest[c.len_utf8()..];
        }
    }
    pieces.push(Piece::Text(literal));
    Ok(pieces)
}

/// Fills a session's provenance into its `ccp` metadata: `start_utc` when the run has a
/// wall-clock anchor (`start`, ns since the Unix epoch; `None` for a simulated run), then the
/// user's `--meta` pairs ([`add_meta`]).
pub fn stamp(
    metadata: &mut BTreeMap<String, String>,
    start: Option<&dyn UtcClock>,
    meta: &[(String, String)],
) -> Result<(), ProvenanceError> {
    if let Some(clock) = start {
        metadata.insert(START_UTC_KEY.to_string(), rfc3339_utc(clock.now_unix_ns()));
    }
    add_meta(metadata, meta)
}

/// [`stamp`] for `ccp run`: `start_utc` from the system clock with the wall clock (`wall`),
/// none in a simulation, then the `--meta` pairs.
pub fn stamp_run(
    metadata: &mut BTreeMap<String, String>,
    wall: bool,
    meta: &[(String, String)],
) -> Result<(), ProvenanceError> {
    stamp(metadata, wall.then_some(&SystemUtc as &dyn UtcClock), meta)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    /// 2026-12-17T11:30:04.123456789Z.
    const T: i128 = 1_797_507_004_123_456_789;

    #[test]
    fn utc_times_format_and_parse_back() {
        assert_eq!(rfc3339_utc(0), "1970-01-01T00:00:00.000000Z");
        assert_eq!(rfc3339_utc(T), "2026-12-17T11:30:04.123456Z");
        assert_eq!(
            rfc3339_utc(951_782_400 * NS_PER_S),
            "2000-02-29T00:00:00.000000Z"
        );
        assert_eq!(rfc3339_utc(-NS_PER_S), "1969-12-31T23:59:59.000000Z");
        assert_eq!(parse_rfc3339_utc("2026-12-17T11:30:04.123456789Z"), Ok(T));
        assert_eq!(
            parse_rfc3339_utc("2026-12-17T11:30:04.123456Z"),
            Ok(T - 789)
        );
        assert_eq!(
            parse_rfc3339_utc("2026-12-17T11:30:04+00:00"),
            Ok(T - 123_456_789)
        );
        // Every day for 400 years (a whole Gregorian cycle) round-trips.
        for day in (-200 * 366)..(200 * 366) {
            let t = i128::from(day) * 86_400 * NS_PER_S + 3_723_000_001_000;
            assert_eq!(parse_rfc3339_utc(&rfc3339_utc(t)), Ok(t), "day {day}");
        }
    }

    #[test]
    fn malformed_utc_times_are_refused() {
        for s in [
            "2026-12-17 11:30:04Z",
            "2026-12-17T11:30:04",
            "2026-12-17T11:30:04+01:00",
            "2026-13-01T00:00:00Z",
            "2026-02-29T00:00:00Z",
            "2026-12-17T24:00:00Z",
            "2026-12-17T11:30:04.Z",
            "2026-12-17T11:30:04.1234567890Z",
            "26-12-17T11:30:04Z",
            "",
        ] {
            assert!(parse_rfc3339_utc(s).is_err(), "{s:?} was accepted");
        }
        assert!(parse_rfc3339_utc("2024-02-29T00:00:00Z").is_ok());
    }

    #[test]
    fn meta_pairs_are_parsed_and_checked() {
        assert_eq!(
            parse_meta("subject=S03"),
            Ok(("subject".into(), "S03".into()))
        );
        assert_eq!(
            parse_meta("note=a=b c"),
            Ok(("note".into(), "a=b c".into()))
        );
        assert_eq!(parse_meta("trial="), Ok(("trial".into(), String::new())));
        for bad in [
            "subject",
            "=S03",
            "Subject=S03",
            "sub ject=1",
            "a=line\nbreak",
        ] {
            assert!(parse_meta(bad).is_err(), "{bad:?} was accepted");
        }
        let e = parse_meta("Subject=S03").unwrap_err().to_string();
        assert!(
            e.contains("\"Subject=S03\"") && e.contains("KEY=VALUE"),
            "{e}"
        );
    }

    #[test]
    fn meta_keys_cannot_replace_ccps_own() {
        let mut m = BTreeMap::from([("seed".to_string(), "1".to_string())]);
        let pair = |k: &str, v: &str| (k.to_string(), v.to_string());
        add_meta(&mut m, &[pair("subject", "S03"), pair("trial", "2")]).unwrap();
        assert_eq!(m["subject"], "S03");
        for key in ["seed", "joints", "toolkit_version", START_UTC_KEY] {
            let e = add_meta(&mut m.clone(), &[pair(key, "x")]).unwrap_err();
            assert!(matches!(e, ProvenanceError::MetaKey { .. }), "{key}: {e}");
        }
        let e = add_meta(&mut m, &[pair("operator", "a"), pair("operator", "b")]).unwrap_err();
        assert!(e.to_string().contains("given twice"), "{e}");
        assert!(
            !m.contains_key("operator"),
            "nothing is added when a pair is refused"
        );
    }

    #[test]
    fn a_simulated_run_gets_no_start_time_and_a_wall_run_gets_the_clocks() {
        let mut sim = BTreeMap::new();
        stamp(&mut sim, None, &[]).unwrap();
        assert!(sim.is_empty());
        let mut wall = BTreeMap::new();
        stamp(
            &mut wall,
            Some(&FixedUtc(T)),
            &[("subject".into(), "S03".into())],
        )
        .unwrap();
        assert_eq!(wall[START_UTC_KEY], "2026-12-17T11:30:04.123456Z");
        assert_eq!(wall["subject"], "S03");
    }

    #[test]
    fn templates_count_up_and_never_name_an_existing_session() {
        let on_disk: BTreeSet<PathBuf> = [
            "s/2026-12-17-001.mcap",
            "s/2026-12-17-002.mcap.partial",
            "s/2026-12-17-004.mcap",
        ]
        .into_iter()
        .map(PathBuf::from)
        .collect();
        let exists = |p: &Path| on_disk.contains(p);
        let t = Path::new("s/{date}-{seq}.mcap");
        assert_eq!(
            resolve_output(t, T, exists),
            Ok(PathBuf::from("s/2026-12-17-003.mcap"))
        );
        let t = Path::new("s/{date}T{time}.mcap");
        assert_eq!(
            resolve_output(t, T, exists),
            Ok(PathBuf::from("s/2026-12-17T113004.mcap"))
        );
        let t = Path::new("s/{date}-001.mcap");
        let e = resolve_output(t, T, exists).unwrap_err().to_string();
        assert!(e.contains("exists; add {seq}"), "{e}");
        let t = Path::new("s/{{x}}-{seq}.mcap");
        assert_eq!(
            resolve_output(t, T, exists),
            Ok(PathBuf::from("s/{x}-001.mcap"))
        );
        let plain = Path::new("s/2026-12-17-001.mcap");
        assert_eq!(resolve_output(plain, T, exists), Ok(plain.to_path_buf()));
    }

    #[test]
    fn a_full_template_and_bad_placeholders_are_errors() {
        let e = resolve_output(Path::new("{seq}.mcap"), T, |_| true).unwrap_err();
        assert!(
            e.to_string()
                .contains("every {seq} from 001 to 9999 is taken"),
            "{e}"
        );
        for (t, why) in [
            ("{run}.mcap", "unknown placeholder {run}"),
            ("{seq.mcap", "without its `}`"),
            ("seq}.mcap", "without its `{`"),
        ] {
            let e = resolve_output(Path::new(t), T, |_| false)
                .unwrap_err()
                .to_string();
            assert!(e.contains(why), "{t}: {e}");
        }
    }
}
