//! The field buses behind one type: [`FieldBus`] opens the bus a [`BusSpec`] names (SLCAN or
//! SocketCAN) and is itself a [`Bus`], so `run` and `sim-nodes` are written once for both.

use super::slcan::{SlcanBus, SlcanOpenError};
use super::socketcan::{SocketCanBus, SocketCanOpenError};
use super::spec::BusSpec;
use super::{Bus, BusError, Frame};
use thiserror::Error;

/// An open field bus.
#[derive(Debug)]
pub enum FieldBus {
    /// An SLCAN adapter (boxed: its buffers' bookkeeping and counts make it the larger).
    Slcan(Box<SlcanBus>),
    /// A SocketCAN interface.
    SocketCan(SocketCanBus),
}

/// Why a field bus could not be opened.
#[derive(Debug, Error)]
pub enum OpenError {
    /// The spec names a simulated bus.
    #[error("`{0}` is a simulated bus, not a field bus (expected slcan:<device>[@bitrate] or socketcan:<iface>)")]
    Simulated(String),
    /// The spec names one bus per group of joints: each group's bus is opened on its own.
    #[error("`{0}` names one bus per group of joints; open each group's bus (`run` does)")]
    Grouped(String),
    /// The SLCAN port.
    #[error("slcan:{0}")]
    Slcan(#[from] SlcanOpenError),
    /// The SocketCAN interface.
    #[error(transparent)]
    SocketCan(#[from] SocketCanOpenError),
}

impl FieldBus {
    /// Opens the bus of `spec`.
    pub fn open(spec: &BusSpec) -> Result<Self, OpenError> {
        match spec {
            BusSpec::Sim(_) => Err(OpenError::Simulated(spec.to_string())),
            BusSpec::Groups(_) => Err(OpenError::Grouped(spec.to_string())),
            BusSpec::Slcan { device, bitrate } => {
                Ok(FieldBus::Slcan(Box::new(SlcanBus::open(device, *bitrate)?)))
            }
            BusSpec::SocketCan { iface } => {
                Ok(FieldBus::SocketCan(SocketCanBus::open(iface, None)?))
            }
        }
    }

    /// Plays the adapter's side of the bus (`sim-nodes`): an SLCAN port answers the host's
    /// status polls and reports bus-off ([`SlcanBus::act_as_adapter`]); SocketCAN has no such
    /// side (the kernel reports the controller's state).
    pub fn act_as_adapter(&mut self) {
        if let FieldBus::Slcan(b) = self {
            b.act_as_adapter();
        }
    }

    /// Sets an SLCAN adapter's status polling ([`SlcanBus::set_status_poll`]); SocketCAN reports
    /// the controller's state in error frames and polls nothing.
    pub fn set_status_poll(&mut self, poll: super::slcan::StatusPoll) {
        if let FieldBus::Slcan(b) = self {
            b.set_status_poll(poll);
        }
    }

    /// The descriptor that becomes readable when bytes or frames arrive (the SLCAN port, the
    /// CAN socket): `sim-nodes`' bridge waits on it between ticks
    /// (`runtime::bridge::Bridge::answering`).
    pub fn raw_fd(&self) -> std::os::fd::RawFd {
        match self {
            FieldBus::Slcan(b) => b.raw_fd(),
            FieldBus::SocketCan(b) => b.raw_fd(),
        }
    }

    /// True once, after the adapter reported bus-off ([`SlcanBus::take_bus_off`],
    /// [`SocketCanBus::take_bus_off`]).
    pub fn take_bus_off(&mut self) -> bool {
        match self {
            FieldBus::Slcan(b) => b.take_bus_off(),
            FieldBus::SocketCan(b) => b.take_bus_off(),
        }
    }

    /// The bus's counts as one line, for end-of-run summaries.
    pub fn report(&self) -> String {
        let (name, counts, last) = match self {
            FieldBus::Slcan(b) => (
                format!("slcan:{}", b.device().display()),
                b.counts().to_string(),
                b.last_error(),
            ),
            FieldBus::SocketCan(b) => (
                format!("socketcan:{}", b.iface()),
                b.counts().to_string(),
                b.last_error(),
            ),
        };
        match last {
            Some(e) => format!("{name}: {counts}; last error: {e}"),
            None => format!("{name}: {counts}"),
        }
    }

    /// Lines that did not decode (SLCAN; SocketCAN delivers whole frames).
    pub fn malformed(&self) -> u64 {
        match self {
            FieldBus::Slcan(b) => {
                let c = b.counts().lines;
                c.malformed + c.overflows
            }
            FieldBus::SocketCan(_) => 0,
        }
    }
}

impl Bus for FieldBus {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        match self {
            FieldBus::Slcan(b) => b.receive(now_ns, out),
            FieldBus::SocketCan(b) => b.receive(now_ns, out),
        }
    }

    fn send(&mut self, now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        match self {
            FieldBus::Slcan(b) => b.send(now_ns, frame),
            FieldBus::SocketCan(b) => b.send(now_ns, frame),
        }
    }

    fn report_bus_off(&mut self, now_ns: u64) {
        match self {
            FieldBus::Slcan(b) => b.report_bus_off(now_ns),
            FieldBus::SocketCan(b) => b.report_bus_off(now_ns),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_simulated_spec_is_not_opened() {
        let e = FieldBus::open(&BusSpec::parse("sim:knee").unwrap()).unwrap_err();
        assert!(
            e.to_string().starts_with("`sim:knee` is a simulated bus"),
            "{e}"
        );
    }

    #[test]
    fn open_errors_name_the_bus() {
        let e = FieldBus::open(&BusSpec::parse("slcan:/dev/null").unwrap()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "slcan:/dev/null: not a serial port (not a tty)"
        );
        let e = FieldBus::open(&BusSpec::parse("socketcan:ccpnosuch0").unwrap()).unwrap_err();
        assert!(e.to_string().starts_with("socketcan:ccpnosuch0: "), "{e}");
    }
}
