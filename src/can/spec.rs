//! Bus specifications as the user writes them (`--bus`, the run configuration's `bus`):
//!
//! | spec | bus |
//! |---|---|
//! | `sim`, `sim:knee` | the simulated single-DOF knee platform |
//! | `sim:hualex` | the simulated 4-joint exoskeleton |
//! | `slcan:<device>[@bitrate]` | an SLCAN adapter on a serial port, CAN bitrate in bit/s (default 1000000; one of the rates SLCAN has an `S` code for) |
//! | `socketcan:<iface>` | a Linux SocketCAN interface |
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
    fn a_bare_interface_or_device_gets_a_suggestion() {
        assert!(message("can0").contains("did you mean socketcan:can0?"));
        assert!(message("vcan12").contains("did you mean socketcan:vcan12?"));
        assert!(message("/dev/ttyACM0").contains("did you mean slcan:/dev/ttyACM0?"));
        assert!(!message("cannot").contains("did you mean"));
        // A bitrate of 750 kbit/s has no Lawicel code (CANable firmware reads S7 as 750k).
        assert!(message("slcan:/dev/x@750000").contains("no SLCAN code"));
    }
}
