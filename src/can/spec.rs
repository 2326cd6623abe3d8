//! Bus specifications as the user writes them (`--bus`, the run configuration's `bus`):
//!
//! | spec | bus |
//! |---|---|
//! | `sim`, `sim:knee` | the simulated single-DOF knee platform |
//! | `sim:hualex` | the simulated 4-joint exoskeleton |
//! | `slcan:<device>[@bitrate]` | an SLCAN adapter on a serial port, CAN bitrate in bit/s (default 1000000; one of the rates SLCAN has an `S` code for) |
//! | `socketcan:<iface>` | a Linux SocketCAN interface |
//! | `left=<field bus>,right=<field bus>` | one field bus per group of joints (`left`, `right`: the exoskeleton's legs) |
//! | `NAME(JOINT,…)=<field bus>,…` | one field bus per group, its joints named (`left_hip`) or by index (`0`) |
//!
//! A grouped spec is recognised by a `=` before the first `:`. Each group's bus is a field bus
//! (SLCAN or SocketCAN), no device is named twice, and group names are unique; which joints
//! exist is the platform's business (`runtime::plan::bus_groups` checks that every joint is
//! on exactly one bus).
//!
//! Parsing only validates; opening is [`super::field::FieldBus::open`]. An error names the spec,
//! the part that is wrong and what was expected.

use super::slcan::{bitrate_list, s_code, DEFAULT_BITRATE};
use super::socketcan::MAX_IFACE_LEN;
use std::fmt;
use std::path::PathBuf;
use thiserror::Error;

/// Every form of spec, for messages.
pub const FORMS: &str = "sim, sim:knee, sim:hualex, slcan:<device>[@bitrate] or socketcan:<iface>";

/// The grouped forms, for messages.
pub const GROUP_FORMS: &str = "left=<bus>,right=<bus> or NAME(JOINT,…)=<bus>,…, each <bus> slcan:<device>[@bitrate] or socketcan:<iface>";

/// Group names that need no joint list: the exoskeleton's legs.
pub const LEG_GROUPS: &str = "left, right";

/// One group of a grouped spec: a name, its joints (`None`: the leg the name names) and its
/// field bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BusGroup {
    /// The group's name (`left`).
    pub name: String,
    /// The joints as written, names or indices (`None`: the leg `name`).
    pub joints: Option<Vec<String>>,
    /// The group's field bus (never `Sim` nor `Groups`).
    pub bus: BusSpec,
}

/// A simulated plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimPlant {
    /// The single-DOF knee platform.
    Knee,
    /// The 4-joint exoskeleton.
    Hualex,
}

/// A parsed bus spec.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusSpec {
    /// A simulated plant behind a simulated bus.
    Sim(SimPlant),
    /// An SLCAN adapter.
    Slcan {
        /// The serial device.
        device: PathBuf,
        /// CAN bitrate, bit/s.
        bitrate: u32,
    },
    /// A SocketCAN interface.
    SocketCan {
        /// The interface name.
        iface: String,
    },
    /// One field bus per group of joints (at least one group).
    Groups(Vec<BusGroup>),
}

/// A spec that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("bus `{spec}`: {problem} (expected {expected})")]
pub struct SpecError {
    /// The spec as given.
    pub spec: String,
    /// What is wrong with which part.
    pub problem: String,
    /// What would have been right.
    pub expected: String,
}

impl BusSpec {
    /// Parses a spec.
    pub fn parse(spec: &str) -> Result<Self, SpecError> {
        let err = |problem: String, expected: String| SpecError {
            spec: spec.to_string(),
            problem,
            expected,
        };
        if spec
            .split(':')
            .next()
            .is_some_and(|head| head.contains('='))
        {
            return parse_groups(spec);
        }
        let (kind, rest) = match spec.split_once(':') {
            Some((k, r)) => (k, Some(r)),
            None => (spec, None),
        };
        match (kind, rest) {
            ("sim", None | Some("knee")) => Ok(BusSpec::Sim(SimPlant::Knee)),
            ("sim", Some("hualex")) => Ok(BusSpec::Sim(SimPlant::Hualex)),
            ("sim", Some(other)) => Err(err(
                format!("unknown simulated plant `{other}`"),
                "sim:knee or sim:hualex".into(),
            )),
            ("slcan", Some(rest)) => parse_slcan(rest).map_err(|(p, e)| err(p, e)),
            ("socketcan", Some(iface)) => parse_iface(iface).map_err(|(p, e)| err(p, e)),
            _ => Err(err(unknown(spec), FORMS.into())),
        }
    }

    /// True for a real bus (SLCAN, SocketCAN), false for a simulated one.
    pub fn is_field(&self) -> bool {
        !matches!(self, BusSpec::Sim(_))
    }

    /// The groups of a grouped spec (empty for one bus).
    pub fn groups(&self) -> &[BusGroup] {
        match self {
            BusSpec::Groups(g) => g,
            _ => &[],
        }
    }

    /// The device or interface a field bus opens, for the same-device check.
    fn device(&self) -> Option<String> {
        match self {
            BusSpec::Slcan { device, .. } => Some(device.display().to_string()),
            BusSpec::SocketCan { iface } => Some(format!("socketcan:{iface}")),
            _ => None,
        }
    }
}

/// Splits at the commas outside parentheses.
fn top_level(spec: &str) -> Vec<&str> {
    let (mut out, mut depth, mut from) = (Vec::new(), 0i32, 0);
    for (i, c) in spec.char_indices() {
        match c {
            '(' => depth += 1,
            ')' => depth -= 1,
            ',' if depth == 0 => {
                out.push(&spec[from..i]);
                from = i + 1;
            }
            _ => {}
        }
    }
    out.push(&spec[from..]);
    out
}

fn parse_groups(spec: &str) -> Result<BusSpec, SpecError> {
    let err = |problem: String| SpecError {
        spec: spec.to_string(),
        problem,
        expected: GROUP_FORMS.into(),
    };
    let mut groups: Vec<BusGroup> = Vec::new();
    for part in top_level(spec) {
        let Some((head, bus)) = part.split_once('=') else {
            return Err(err(format!("group `{part}` has no `=<bus>`")));
        };
        let (name, joints) = match head.split_once('(') {
            Some((name, rest)) => {
                let Some(list) = rest.strip_suffix(')') else {
                    return Err(err(format!(
                        "group `{head}`: the joint list does not end with `)`"
                    )));
                };
                let joints: Vec<String> = list.split(',').map(|j| j.trim().to_string()).collect();
                if joints.iter().any(String::is_empty) {
                    return Err(err(format!("group `{head}`: an empty joint name")));
                }
                (name.trim(), Some(joints))
            }
            None => (head.trim(), None),
        };
        let identifier = |s: &str| {
            !s.is_empty()
                && s.bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        };
        if !identifier(name) {
            return Err(err(format!(
                "group name `{name}` is not a name (letters, digits, _ and -)"
            )));
        }
        if joints.is_none() && !LEG_GROUPS.split(", ").any(|l| l == name) {
            return Err(err(format!(
                "unknown group `{name}` (without a joint list a group is a leg: {LEG_GROUPS}; name its joints as `{name}(JOINT,…)=<bus>`)"
            )));
        }
        if groups.iter().any(|g| g.name == name) {
            return Err(err(format!("group `{name}` is given twice")));
        }
        let inner = BusSpec::parse(bus).map_err(|e| SpecError {
            spec: spec.to_string(),
            problem: format!("group `{name}`: {}", e.problem),
            expected: e.expected,
        })?;
        if !inner.is_field() || matches!(inner, BusSpec::Groups(_)) {
            return Err(err(format!(
                "group `{name}`: `{bus}` is not a field bus (each group's bus is slcan:<device>[@bitrate] or socketcan:<iface>)"
            )));
        }
        if let Some(other) = groups.iter().find(|g| g.bus.device() == inner.device()) {
            return Err(err(format!(
                "groups `{}` and `{name}` both name {} (each group needs its own adapter)",
                other.name,
                inner.device().unwrap_or_default()
            )));
        }
        groups.push(BusGroup {
            name: name.to_string(),
            joints,
            bus: inner,
        });
    }
    Ok(BusSpec::Groups(groups))
}

/// "unknown bus", with a guess at what was meant.
fn unknown(spec: &str) -> String {
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    let iface = ["can", "vcan", "slcan"]
        .iter()
        .any(|p| spec.strip_prefix(p).is_some_and(digits));
    if iface {
        format!("unknown kind of bus; did you mean socketcan:{spec}?")
    } else if spec.starts_with("/dev/") {
        format!("unknown kind of bus; did you mean slcan:{spec}?")
    } else {
        "unknown kind of bus".into()
    }
}

type PartError = (String, String);

fn parse_slcan(rest: &str) -> Result<BusSpec, PartError> {
    let expected = || {
        format!(
            "slcan:<device>[@bitrate], e.g. slcan:/dev/ttyACM0@1000000, with a bitrate of {}",
            bitrate_list()
        )
    };
    let (device, bitrate) = match rest.rsplit_once('@') {
        Some((d, b)) => (d, Some(b)),
        None => (rest, None),
    };
    if device.is_empty() {
        return Err(("no serial device".into(), expected()));
    }
    let bitrate = match bitrate {
        None => DEFAULT_BITRATE,
        Some(b) => {
            let v: u32 = b.parse().map_err(|_| {
                (
                    format!("bitrate `{b}` is not a whole number of bit/s"),
                    expected(),
                )
            })?;
            if s_code(v).is_none() {
                return Err((
                    format!("bitrate {v} bit/s has no SLCAN code"),
                    format!("one of {}", bitrate_list()),
                ));
            }
            v
        }
    };
    Ok(BusSpec::Slcan {
        device: PathBuf::from(device),
        bitrate,
    })
}

fn parse_iface(iface: &str) -> Result<BusSpec, PartError> {
    let expected = || "socketcan:<iface>, e.g. socketcan:can0".to_string();
    if iface.is_empty() {
        return Err(("no interface name".into(), expected()));
    }
    if iface.len() > MAX_IFACE_LEN {
        return Err((
            format!("interface name `{iface}` is longer than {MAX_IFACE_LEN} characters"),
            expected(),
        ));
    }
    if iface.contains(['/', ' ', '\t', ':']) || iface == "." || iface == ".." {
        return Err((
            format!("`{iface}` is not a network interface name"),
            expected(),
        ));
    }
    Ok(BusSpec::SocketCan {
        iface: iface.to_string(),
    })
}

impl fmt::Display for BusSpec {
    /// The canonical form (the default bitrate written out).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusSpec::Sim(SimPlant::Knee) => write!(f, "sim:knee"),
            BusSpec::Sim(SimPlant::Hualex) => write!(f, "sim:hualex"),
            BusSpec::Slcan { device, bitrate } => {
                write!(f, "slcan:{}@{bitrate}", device.display())
            }
            BusSpec::SocketCan { iface } => write!(f, "socketcan:{iface}"),
            BusSpec::Groups(groups) => {
                for (i, g) in groups.iter().enumerate() {
                    let sep = if i == 0 { "" } else { "," };
                    match &g.joints {
                        Some(j) => write!(f, "{sep}{}({})={}", g.name, j.join(","), g.bus)?,
                        None => write!(f, "{sep}{}={}", g.name, g.bus)?,
                    }
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slcan(device: &str, bitrate: u32) -> BusSpec {
        BusSpec::Slcan {
            device: device.into(),
            bitrate,
        }
    }

    #[test]
    fn every_form_parses() {
        assert_eq!(BusSpec::parse("sim"), Ok(BusSpec::Sim(SimPlant::Knee)));
        assert_eq!(BusSpec::parse("sim:knee"), Ok(BusSpec::Sim(SimPlant::Knee)));
        assert_eq!(
            BusSpec::parse("sim:hualex"),
            Ok(BusSpec::Sim(SimPlant::Hualex))
        );
        assert_eq!(
            BusSpec::parse("slcan:/dev/ttyACM0"),
            Ok(slcan("/dev/ttyACM0", 1_000_000))
        );
        assert_eq!(
            BusSpec::parse("slcan:/dev/pts/3@500000"),
            Ok(slcan("/dev/pts/3", 500_000))
        );
        // Only the last '@' separates the bitrate.
        assert_eq!(
            BusSpec::parse("slcan:/dev/a@b@125000"),
            Ok(slcan("/dev/a@b", 125_000))
        );
        assert_eq!(
            BusSpec::parse("socketcan:can0"),
            Ok(BusSpec::SocketCan {
                iface: "can0".into()
            })
        );
        assert!(BusSpec::parse("socketcan:vcan0").unwrap().is_field());
        assert!(!BusSpec::parse("sim").unwrap().is_field());
    }

    #[test]
    fn the_canonical_form_parses_to_the_same_spec() {
        for s in [
            "sim:knee",
            "sim:hualex",
            "slcan:/dev/ttyUSB0@250000",
            "socketcan:can1",
        ] {
            let spec = BusSpec::parse(s).unwrap();
            assert_eq!(spec.to_string(), s);
            assert_eq!(BusSpec::parse(&spec.to_string()), Ok(spec));
        }
        assert_eq!(
            BusSpec::parse("slcan:/dev/x").unwrap().to_string(),
            "slcan:/dev/x@1000000"
        );
    }

    fn message(spec: &str) -> String {
        BusSpec::parse(spec).unwrap_err().to_string()
    }

    #[test]
    fn errors_name_the_spec_the_part_and_what_was_expected() {
        assert_eq!(
            message("sim:ankle"),
            "bus `sim:ankle`: unknown simulated plant `ankle` (expected sim:knee or sim:hualex)"
        );
        let m = message("slcan:/dev/ttyACM0@12345");
        assert!(m.starts_with("bus `slcan:/dev/ttyACM0@12345`: bitrate 12345 bit/s has no SLCAN code (expected one of 10000,"), "{m}");
        let m = message("slcan:/dev/ttyACM0@1M");
        assert!(
            m.contains("bitrate `1M` is not a whole number of bit/s"),
            "{m}"
        );
        assert!(m.contains("expected slcan:<device>[@bitrate]"), "{m}");
        assert!(message("slcan:").contains("no serial device"));
        assert!(message("slcan:@500000").contains("no serial device"));
        assert!(message("socketcan:").contains("no interface name (expected socketcan:<iface>"));
        assert!(message("socketcan:a_very_long_interface").contains("longer than 15 characters"));
        assert!(message("socketcan:a/b").contains("`a/b` is not a network interface name"));
        assert_eq!(
            message("tcp:1234"),
            format!("bus `tcp:1234`: unknown kind of bus (expected {FORMS})")
        );
    }

    #[test]
    fn grouped_specs_parse_and_print_back() {
        let spec = BusSpec::parse("left=slcan:/dev/a,right=socketcan:can1").unwrap();
        assert!(spec.is_field());
        let g = spec.groups();
        assert_eq!(g.len(), 2);
        assert_eq!((g[0].name.as_str(), &g[0].joints), ("left", &None));
        assert_eq!(g[0].bus, slcan("/dev/a", 1_000_000));
        assert_eq!(
            spec.to_string(),
            "left=slcan:/dev/a@1000000,right=socketcan:can1"
        );
        let spec = BusSpec::parse(
            "front(left_hip,2)=slcan:/dev/a@500000,back(1, right_knee)=slcan:/dev/b",
        )
        .unwrap();
        let g = spec.groups();
        assert_eq!(
            g[0].joints,
            Some(vec!["left_hip".to_string(), "2".to_string()])
        );
        assert_eq!(
            g[1].joints,
            Some(vec!["1".to_string(), "right_knee".to_string()])
        );
        assert_eq!(BusSpec::parse(&spec.to_string()), Ok(spec));
        assert!(BusSpec::parse("slcan:/dev/ttyACM0")
            .unwrap()
            .groups()
            .is_empty());
    }

    #[test]
    fn bad_groups_name_what_is_wrong() {
        let m = message("left=slcan:/dev/a,right=slcan:/dev/a@500000");
        assert!(
            m.contains(
                "groups `left` and `right` both name /dev/a (each group needs its own adapter)"
            ),
            "{m}"
        );
        assert!(m.ends_with(&format!("(expected {GROUP_FORMS})")), "{m}");
        let m = message("arm=slcan:/dev/a");
        assert!(m.contains("unknown group `arm`"), "{m}");
        let m = message("left=slcan:/dev/a,left=slcan:/dev/b");
        assert!(m.contains("group `left` is given twice"), "{m}");
        let m = message("left=sim:hualex");
        assert!(m.contains("`sim:hualex` is not a field bus"), "{m}");
        let m = message("left=tcp:1");
        assert!(m.contains("group `left`: unknown kind of bus"), "{m}");
        let m = message("a(0,1=slcan:/dev/a");
        assert!(m.contains("does not end with `)`"), "{m}");
        let m = message("a(0,)=slcan:/dev/a");
        assert!(m.contains("an empty joint name"), "{m}");
        let m = message("left=slcan:/dev/a,right");
        assert!(m.contains("group `right` has no `=<bus>`"), "{m}");
    }

    #[test]
    fn a_bare_interface_or_device_gets_a_suggestion() {
        assert!(message("can0").contains("did you mean socketcan:can0?"));
        assert!(message("vcan12").contains("did you mean socketcan:vcan12?"));
        assert!(message("/dev/ttyACM0").contains("did you mean slcan:/dev/ttyACM0?"));
        assert!(!message("cannot").contains("did you mean"));
        // A bitrate of 750 kbit/s has no Lawicel code (CANable firmware reads S7 as 750k).
        assert!(message("slcan:/dev/x@750000").contains("no SLCAN code"));
    }
}
