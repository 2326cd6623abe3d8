//! The CAN controller's error state as the field adapters report it: SLCAN status flags (the
//! Lawicel `F` command) and state lines, SocketCAN error frames; the link events a field bus
//! counts from them, and bus-off.
//!
//! | source | what it says | read as |
//! |---|---|---|
//! | SLCAN `Fxx\r`, the reply to `F\r` (Lawicel CANUSB manual, "F\[CR\] Read Status Flags") | bit 0 receive FIFO full, 1 transmit FIFO full, 2 error warning (EI), 3 data overrun (DOI), 5 error passive (EPI), 6 arbitration lost (ALI), 7 bus error (BEI) | [`FlagProfile::Lawicel`]: events only, no bus-off bit |
//! | the same reply from a USBtin (MCP2515 EFLG, USBtin firmware manual) | bit 2 error warning (EWARN), 3 data overrun (RX0/1OVR), 5 error passive (TXEP/RXEP), 7 bus-off (TXBO) | [`FlagProfile::Usbtin`]: bit 7 is bus-off |
//! | SLCAN state line `s<a\|w\|p\|b><rx 3 digits><tx 3 digits>\r` (the Linux `slcan` driver's extension, Linux 6.1, `slcan_bump_state`: `sb256256` is bus-off) | error active, warning, passive, bus-off, with the error counters | the state |
//! | SocketCAN error frame (`linux/can/error.h`): class bits in the id, details in the data | `CAN_ERR_BUSOFF` 0x40, `CAN_ERR_CRTL` 0x04 with data\[1\] (0x04/0x08 rx/tx warning, 0x10/0x20 rx/tx passive, 0x01/0x02 overflow, 0x40 back to active), `CAN_ERR_LOSTARB` 0x02, `CAN_ERR_PROT` 0x08, `CAN_ERR_ACK` 0x20, `CAN_ERR_BUSERROR` 0x80, `CAN_ERR_RESTARTED` 0x100 | the state and the events |
//!
//! Other adapters use the `F` bits differently (EasySync's USB2-F-7x01 returns the PIC's COMSTAT,
//! bit 5 transmit bus-off), and firmwares that answer `F` with a bell or not at all, or never
//! send a state line, report nothing: on them a bus-off still shows as every drive's (or
//! node's) timeout. Nothing here allocates.

use std::fmt;

/// The error state of a CAN controller (ISO 11898-1 fault confinement).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ControllerState {
    /// Error active: both error counters below 96 (or unknown).
    #[default]
    Active,
    /// An error counter at or above the warning limit, 96.
    Warning,
    /// An error counter at or above 128: the controller sends passive error flags.
    Passive,
    /// The transmit error counter passed 255: the controller left the bus.
    BusOff,
}

/// How to read the bits of an SLCAN `Fxx` reply (they differ between adapters).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FlagProfile {
    /// Lawicel CANUSB (SJA1000 interrupts): no bus-off bit; bit 7 is a bus error.
    #[default]
    Lawicel,
    /// USBtin (MCP2515 EFLG): bit 7 is bus-off (TXBO).
    Usbtin,
}

impl FlagProfile {
    /// Every profile's name, as `--slcan-flags` takes it.
    pub const NAMES: [&'static str; 2] = ["lawicel", "usbtin"];

    /// The profile's name.
    pub fn name(self) -> &'static str {
        match self {
            FlagProfile::Lawicel => "lawicel",
            FlagProfile::Usbtin => "usbtin",
        }
    }
}

/// A flag profile's name that is none of [`FlagProfile::NAMES`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown SLCAN flag profile `{0}` (expected lawicel or usbtin)")]
pub struct UnknownProfile(pub String);

impl std::str::FromStr for FlagProfile {
    type Err = UnknownProfile;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "lawicel" => Ok(FlagProfile::Lawicel),
            "usbtin" => Ok(FlagProfile::Usbtin),
            other => Err(UnknownProfile(other.to_string())),
        }
    }
}

/// A bus's bus-off, latched (a restart after it does not undo it), and whether the runtime
/// has been told (SLCAN and SocketCAN keep one each).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BusOffLatch {
    off: bool,
    told: bool,
}

impl BusOffLatch {
    /// Latches when `r` names the bus-off state.
    pub fn note(&mut self, r: &Report) {
        self.off |= r.state == Some(ControllerState::BusOff);
    }

    /// Whether the bus is off.
    pub fn is_off(&self) -> bool {
        self.off
    }

    /// True once, the first time it is asked after the bus went off.
    pub fn take(&mut self) -> bool {
        let first = self.off && !self.told;
        self.told |= first;
        first
    }
}

/// What one status report says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Report {
    /// The state it names, if it names one.
    pub state: Option<ControllerState>,
    /// An error counter is at the warning limit.
    pub warning: bool,
    /// The controller is error passive.
    pub passive: bool,
    /// Bus errors (protocol violations, a missing acknowledgment, a bus error flag).
    pub bus_error: bool,
    /// A receive or transmit queue overflowed.
    pub overrun: bool,
    /// Arbitration was lost.
    pub arbitration_lost: bool,
    /// The controller restarted after bus-off.
    pub restarted: bool,
}

/// SLCAN `Fxx` flag bits (Lawicel numbering).
pub mod flag {
    /// Receive FIFO full.
    pub const RX_FIFO_FULL: u8 = 0x01;
    /// Transmit FIFO full.
    pub const TX_FIFO_FULL: u8 = 0x02;
    /// Error warning.
    pub const ERROR_WARNING: u8 = 0x04;
    /// Data overrun.
    pub const DATA_OVERRUN: u8 = 0x08;
    /// Error passive.
    pub const ERROR_PASSIVE: u8 = 0x20;
    /// Arbitration lost (Lawicel).
    pub const ARBITRATION_LOST: u8 = 0x40;
    /// Bus error (Lawicel) or bus-off (USBtin).
    pub const BIT7: u8 = 0x80;
}

/// Decodes an SLCAN status flag byte.
pub fn slcan_flags(flags: u8, profile: FlagProfile) -> Report {
    let bit = |b: u8| flags & b != 0;
    let bus_off = profile == FlagProfile::Usbtin && bit(flag::BIT7);
    let passive = bit(flag::ERROR_PASSIVE);
    let warning = bit(flag::ERROR_WARNING);
    Report {
        state: Some(if bus_off {
            ControllerState::BusOff
        } else if passive {
            ControllerState::Passive
        } else if warning {
            ControllerState::Warning
        } else {
            ControllerState::Active
        }),
        warning,
        passive,
        bus_error: profile == FlagProfile::Lawicel && bit(flag::BIT7),
        overrun: bit(flag::DATA_OVERRUN) || bit(flag::RX_FIFO_FULL) || bit(flag::TX_FIFO_FULL),
        arbitration_lost: profile == FlagProfile::Lawicel && bit(flag::ARBITRATION_LOST),
        restarted: false,
    }
}

/// Decodes an SLCAN state line's state letter (`a`, `w`, `p`, `b`).
pub fn slcan_state(letter: u8) -> Option<ControllerState> {
    match letter {
        b'a' => Some(ControllerState::Active),
        b'w' => Some(ControllerState::Warning),
        b'p' => Some(ControllerState::Passive),
        b'b' => Some(ControllerState::BusOff),
        _ => None,
    }
}

/// `linux/can/error.h`: the error classes of an error frame's id.
pub mod linux {
    /// TX timeout (by netdevice driver).
    pub const CAN_ERR_TX_TIMEOUT: u32 = 0x001;
    /// Lost arbitration (data\[0\]: the bit).
    pub const CAN_ERR_LOSTARB: u32 = 0x002;
    /// Controller problems (data\[1\]).
    pub const CAN_ERR_CRTL: u32 = 0x004;
    /// Protocol violations (data\[2\], data\[3\]).
    pub const CAN_ERR_PROT: u32 = 0x008;
    /// Transceiver status (data\[4\]).
    pub const CAN_ERR_TRX: u32 = 0x010;
    /// No acknowledgment on transmission.
    pub const CAN_ERR_ACK: u32 = 0x020;
    /// Bus-off.
    pub const CAN_ERR_BUSOFF: u32 = 0x040;
    /// Bus error (may flood).
    pub const CAN_ERR_BUSERROR: u32 = 0x080;
    /// The controller restarted.
    pub const CAN_ERR_RESTARTED: u32 = 0x100;
    /// data\[6\], data\[7\] hold the TX and RX error counters.
    pub const CAN_ERR_CNT: u32 = 0x200;
    /// data\[1\]: RX buffer overflow.
    pub const CAN_ERR_CRTL_RX_OVERFLOW: u8 = 0x01;
    /// data\[1\]: TX buffer overflow.
    pub const CAN_ERR_CRTL_TX_OVERFLOW: u8 = 0x02;
    /// data\[1\]: reached the warning level for RX errors.
    pub const CAN_ERR_CRTL_RX_WARNING: u8 = 0x04;
    /// data\[1\]: reached the warning level for TX errors.
    pub const CAN_ERR_CRTL_TX_WARNING: u8 = 0x08;
    /// data\[1\]: reached the error passive status for RX.
    pub const CAN_ERR_CRTL_RX_PASSIVE: u8 = 0x10;
    /// data\[1\]: reached the error passive status for TX.
    pub const CAN_ERR_CRTL_TX_PASSIVE: u8 = 0x20;
    /// data\[1\]: recovered to error active state.
    pub const CAN_ERR_CRTL_ACTIVE: u8 = 0x40;
}

/// Decodes a SocketCAN error frame: its class bits (the id without the error flag) and data.
pub fn linux_error_frame(bits: u32, data: &[u8]) -> Report {
    use linux::*;
    let d = |i: usize| data.get(i).copied().unwrap_or(0);
    let crtl = if bits & CAN_ERR_CRTL != 0 { d(1) } else { 0 };
    let warning = crtl & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING) != 0;
    let passive = crtl & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE) != 0;
    let state = if bits & CAN_ERR_BUSOFF != 0 {
        Some(ControllerState::BusOff)
    } else if passive {
        Some(ControllerState::Passive)
    } else if warning {
        Some(ControllerState::Warning)
    } else if crtl & CAN_ERR_CRTL_ACTIVE != 0 || bits & CAN_ERR_RESTARTED != 0 {
        Some(ControllerState::Active)
    } else {
        None
    };
    Report {
        state,
        warning,
        passive,
        bus_error: bits & (CAN_ERR_PROT | CAN_ERR_ACK | CAN_ERR_BUSERROR | CAN_ERR_TRX) != 0,
        overrun: crtl & (CAN_ERR_CRTL_RX_OVERFLOW | CAN_ERR_CRTL_TX_OVERFLOW) != 0
            || bits & CAN_ERR_TX_TIMEOUT != 0,
        arbitration_lost: bits & CAN_ERR_LOSTARB != 0,
        restarted: bits & CAN_ERR_RESTARTED != 0,
    }
}

/// The link events a field bus counted from its adapter's reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkEvents {
    /// Reports read (SLCAN `F` replies and state lines, SocketCAN error frames).
    pub reports: u64,
    /// Reports of an error warning.
    pub warnings: u64,
    /// Reports of error passive.
    pub passive: u64,
    /// Reports of bus errors.
    pub bus_errors: u64,
    /// Reports of an overrun.
    pub overruns: u64,
    /// Reports of lost arbitration.
    pub arbitration_lost: u64,
    /// Restarts after bus-off.
    pub restarts: u64,
    /// The latest state reported.
    pub state: ControllerState,
    /// When bus-off was first reported (the bus's `now_ns`).
    pub bus_off_at_ns: Option<u64>,
}

impl LinkEvents {
    /// Counts a report read at `now_ns`; true when it is the first to say bus-off.
    pub fn note(&mut self, now_ns: u64, r: &Report) -> bool {
        self.reports += 1;
        self.warnings += u64::from(r.warning);
        self.passive += u64::from(r.passive);
        self.bus_errors += u64::from(r.bus_error);
        self.overruns += u64::from(r.overrun);
        self.arbitration_lost += u64::from(r.arbitration_lost);
        self.restarts += u64::from(r.restarted);
        if let Some(s) = r.state {
            self.state = s;
        }
        if r.state == Some(ControllerState::BusOff) && self.bus_off_at_ns.is_none() {
            self.bus_off_at_ns = Some(now_ns);
            return true;
        }
        false
    }
}

impl fmt::Display for LinkEvents {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} status reports ({} error warning, {} error passive, {} bus errors, {} overruns, {} arbitration lost, {} restarts), state {:?}",
            self.reports,
            self.warnings,
            self.passive,
            self.bus_errors,
            self.overruns,
            self.arbitration_lost,
            self.restarts,
            self.state
        )?;
        if let Some(t) = self.bus_off_at_ns {
            write!(f, ", bus-off at {:.3} s", t as f64 * 1e-9)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slcan_flags_read_per_profile() {
        let r = slcan_flags(0x00, FlagProfile::Lawicel);
        assert_eq!(r.state, Some(ControllerState::Active));
        assert!(!r.bus_error && !r.passive && !r.warning);
        // Lawicel: bit 7 is a bus error, not bus-off; bit 5 error passive.
        let r = slcan_flags(0xA4, FlagProfile::Lawicel);
        assert_eq!(r.state, Some(ControllerState::Passive));
        assert!(r.bus_error && r.passive && r.warning);
        // USBtin: bit 7 is bus-off.
        let r = slcan_flags(0xA4, FlagProfile::Usbtin);
        assert_eq!(r.state, Some(ControllerState::BusOff));
        assert!(!r.bus_error);
        assert_eq!(
            slcan_flags(0x04, FlagProfile::Usbtin).state,
            Some(ControllerState::Warning)
        );
        assert!(slcan_flags(0x40, FlagProfile::Lawicel).arbitration_lost);
        assert!(!slcan_flags(0x40, FlagProfile::Usbtin).arbitration_lost);
        assert!(slcan_flags(0x08, FlagProfile::Lawicel).overrun);
        assert_eq!(slcan_state(b'b'), Some(ControllerState::BusOff));
        assert_eq!(slcan_state(b'x'), None);
    }

    #[test]
    fn linux_error_frames_give_the_state_and_the_events() {
        use linux::*;
        let r = linux_error_frame(CAN_ERR_BUSOFF, &[0; 8]);
        assert_eq!(r.state, Some(ControllerState::BusOff));
        let r = linux_error_frame(
            CAN_ERR_CRTL | CAN_ERR_CNT,
            &[0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 130, 0],
        );
        assert_eq!(r.state, Some(ControllerState::Passive));
        assert!(r.passive && !r.warning);
        let r = linux_error_frame(
            CAN_ERR_CRTL,
            &[0, CAN_ERR_CRTL_RX_WARNING, 0, 0, 0, 0, 0, 0],
        );
        assert_eq!(r.state, Some(ControllerState::Warning));
        let r = linux_error_frame(CAN_ERR_PROT | CAN_ERR_ACK, &[0; 8]);
        assert_eq!(r.state, None);
        assert!(r.bus_error);
        let r = linux_error_frame(CAN_ERR_RESTARTED, &[0; 8]);
        assert_eq!(r.state, Some(ControllerState::Active));
        assert!(r.restarted);
        // Controller bits without the CRTL class are not read.
        let r = linux_error_frame(
            CAN_ERR_LOSTARB,
            &[3, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0],
        );
        assert!(r.arbitration_lost && !r.passive);
    }

    #[test]
    fn events_count_and_keep_the_first_bus_off() {
        let mut e = LinkEvents::default();
        assert!(!e.note(1, &slcan_flags(0x24, FlagProfile::Lawicel)));
        assert!(e.note(5, &slcan_flags(0x80, FlagProfile::Usbtin)));
        assert!(!e.note(9, &slcan_flags(0x80, FlagProfile::Usbtin)));
        assert_eq!((e.reports, e.warnings, e.passive), (3, 1, 1));
        assert_eq!(e.bus_off_at_ns, Some(5));
        assert_eq!(e.state, ControllerState::BusOff);
        assert!(
            e.to_string().ends_with("state BusOff, bus-off at 0.000 s"),
            "{e}"
        );
    }
}
