//! Linux SocketCAN as a [`Bus`]: [`SocketCanBus`] over a raw, non-blocking CAN socket of the
//! `socketcan` crate, the conversions between our [`Frame`] and the kernel's frames, and an
//! optional identifier filter ([`IdFilter`]) installed in the kernel and checked again here.
//!
//! The kernel delivers data, remote and error frames, standard or extended; the node protocol
//! has only standard data frames, so the others are counted and dropped ([`Refused`]). The
//! interface is brought up outside `ccp` (`ip link set can0 up type can bitrate 1000000`).
//!
//! Error frames are enabled (every class, `CAN_RAW_ERR_FILTER`) and decoded
//! ([`crate::can::status::linux_error_frame`]): bus-off (`CAN_ERR_BUSOFF`) makes `receive` and
//! `send` fail with [`BusError::BusOff`] from then on (a later restart, `restart-ms`, does not
//! undo it: the run has already gone to its safe state); error warning, error passive, bus
//! errors, overflows and lost arbitration are counted ([`SocketCanBus::events`]).
//!
//! A kernel without CAN support (no `can` / `can_raw` modules: `socket(AF_CAN)` fails with
//! EAFNOSUPPORT) is reported as such when opening, not as a missing interface.

use super::status::{self, LinkEvents};
use super::{Bus, BusError, Frame};
use socketcan::{
    CanDataFrame, CanFilter, CanFrame, CanSocket, EmbeddedFrame, Id, Socket, SocketOptions,
    StandardId,
};
use std::fmt;
use std::io::ErrorKind;
use thiserror::Error;

/// Longest Linux interface name (IFNAMSIZ − 1).
pub const MAX_IFACE_LEN: usize = 15;

/// Accepts the frames whose identifier matches `id` in the bits of `mask` (the kernel's
/// `can_filter`: `received & mask == id & mask`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IdFilter {
    id: u16,
    mask: u16,
}

impl IdFilter {
    /// A filter on 11-bit `id` and `mask`; `None` when either does not fit in 11 bits.
    pub fn new(id: u16, mask: u16) -> Option<Self> {
        (id <= 0x7FF && mask <= 0x7FF).then_some(Self { id, mask })
    }

    /// Whether a frame with identifier `id` passes.
    pub fn matches(&self, id: u16) -> bool {
        id & self.mask == self.id & self.mask
    }

    /// The kernel filter: standard frames only (the EFF flag is in the mask and not in the id).
    pub fn kernel(&self) -> CanFilter {
        CanFilter::new(
            u32::from(self.id),
            u32::from(self.mask) | socketcan::id::CAN_EFF_FLAG,
        )
    }
}

/// A kernel frame that the node protocol cannot carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum Refused {
    /// An extended (29-bit) data frame.
    #[error("extended (29-bit) frame 0x{0:08X}: the node protocol uses 11-bit identifiers")]
    Extended(u32),
    /// A remote frame.
    #[error("remote frame 0x{0:X}: the node protocol has none")]
    Remote(u32),
    /// An error frame of the CAN controller (its error class bits).
    #[error("error frame (class 0x{0:X})")]
    Error(u32),
}

/// Our frame as a kernel data frame.
pub fn to_kernel(frame: &Frame) -> CanFrame {
    match CanDataFrame::new(Id::Standard(id_of(frame)), frame.bytes()) {
        Some(f) => CanFrame::Data(f),
        // Unreachable: a Frame always has an 11-bit id and at most 8 bytes.
        None => CanFrame::default(),
    }
}

fn id_of(frame: &Frame) -> StandardId {
    StandardId::new(frame.can_id()).unwrap_or(StandardId::ZERO)
}

/// A kernel frame as ours, when it is a standard data frame.
pub fn from_kernel(frame: &CanFrame) -> Result<Frame, Refused> {
    use socketcan::Frame as _;
    match frame {
        CanFrame::Data(d) => match d.id() {
            Id::Standard(id) => {
                Frame::new(id.as_raw(), d.data()).map_err(|_| Refused::Error(d.raw_id()))
            }
            Id::Extended(id) => Err(Refused::Extended(id.as_raw())),
        },
        CanFrame::Remote(r) => Err(Refused::Remote(r.raw_id())),
        CanFrame::Error(e) => Err(Refused::Error(e.error_bits())),
    }
}

/// Counts of a [`SocketCanBus`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SocketCanCounts {
    /// Data frames delivered.
    pub rx_frames: u64,
    /// Frames written to the socket.
    pub tx_frames: u64,
    /// Frames the filter dropped.
    pub filtered: u64,
    /// Extended and remote frames, dropped.
    pub refused: u64,
    /// Error frames of the controller.
    pub error_frames: u64,
    /// Frames the socket did not take (its queue was full).
    pub tx_full: u64,
    /// Read and write errors.
    pub io_errors: u64,
    /// What the error frames said.
    pub status: LinkEvents,
}

impl fmt::Display for SocketCanCounts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} frames in, {} out; {} filtered, {} refused (extended/remote), {} error frames; {} tx full, {} I/O errors; {}",
            self.rx_frames,
            self.tx_frames,
            self.filtered,
            self.refused,
            self.error_frames,
            self.tx_full,
            self.io_errors,
            self.status
        )
    }
}

/// Why a SocketCAN interface could not be opened.
#[derive(Debug, Error)]
pub enum SocketCanOpenError {
    /// The kernel has no CAN support.
    #[error("socketcan:{iface}: this kernel has no SocketCAN support (socket(AF_CAN) fails: {source}); load the can and can_raw modules, or use an slcan: adapter")]
    NoKernelSupport {
        /// The interface asked for.
        iface: String,
        /// The socket error.
        source: std::io::Error,
    },
    /// No interface of that name.
    #[error("socketcan:{iface}: no such network interface (create and bring it up first, e.g. `ip link set {iface} up type can bitrate 1000000`)")]
    NoSuchInterface {
        /// The interface asked for.
        iface: String,
    },
    /// Opening, binding or configuring the socket failed.
    #[error("socketcan:{iface}: {what}: {source}")]
    Io {
        /// The interface.
        iface: String,
        /// The step that failed.
        what: &'static str,
        /// The error.
        source: std::io::Error,
    },
}

/// Whether `e` says the kernel has no CAN address family.
pub fn is_no_kernel_support(e: &std::io::Error) -> bool {
    e.raw_os_error() == Some(nix::errno::Errno::EAFNOSUPPORT as i32)
}

/// A raw CAN socket on one interface, as a [`Bus`]. Never blocks; allocates only when opened.
#[derive(Debug)]
pub struct SocketCanBus {
    socket: CanSocket,
    iface: String,
    filter: Option<IdFilter>,
    counts: SocketCanCounts,
    last_error: Option<i32>,
    bus_off: status::BusOffLatch,
}

impl SocketCanBus {
    /// The socket's descriptor (readable when frames arrived).
    pub fn raw_fd(&self) -> std::os::fd::RawFd {
        std::os::fd::AsRawFd::as_raw_fd(&self.socket)
    }

    /// Opens interface `iface`, non-blocking, with an optional identifier filter.
    pub fn open(iface: &str, filter: Option<IdFilter>) -> Result<Self, SocketCanOpenError> {
        let io = |what, source| SocketCanOpenError::Io {
            iface: iface.to_string(),
            what,
            source,
        };
        let socket = match CanSocket::open(iface) {
            Ok(s) => s,
            Err(e) => return Err(open_error(iface, e)),
        };
        socket
            .set_nonblocking(true)
            .map_err(|e| io("making the socket non-blocking", e))?;
        if let Some(f) = filter {
            socket
                .set_filters(&[f.kernel()])
                .map_err(|e| io("installing the id filter", e))?;
        }
        socket
            .set_error_filter_accept_all()
            .map_err(|e| io("enabling error frames", e))?;
        Ok(Self {
            socket,
            iface: iface.to_string(),
            filter,
            counts: SocketCanCounts::default(),
            last_error: None,
            bus_off: status::BusOffLatch::default(),
        })
    }

    /// The interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// Counts so far.
    pub fn counts(&self) -> SocketCanCounts {
        self.counts
    }

    /// The last read or write error, if any.
    pub fn last_error(&self) -> Option<std::io::Error> {
        self.last_error.map(std::io::Error::from_raw_os_error)
    }

    fn io_error(&mut self, e: &std::io::Error) -> BusError {
        self.counts.io_errors += 1;
        self.last_error = e.raw_os_error();
        match e.raw_os_error() {
            // The interface went away or down.
            Some(c) if c == nix::errno::Errno::ENODEV as i32 => BusError::Closed,
            // Never allocates: an empty String has no heap buffer.
            _ => BusError::Io(String::new()),
        }
    }

    /// What the controller's error frames said so far.
    pub fn events(&self) -> LinkEvents {
        self.counts.status
    }

    /// True once, the first time it is asked after the adapter reported bus-off (the runtime's
    /// `World::prepare` for our node protocol, which has no drive layer to latch it).
    pub fn take_bus_off(&mut self) -> bool {
        self.bus_off.take()
    }

    /// Reads one error frame (its class bits and data) at `now_ns`: counted, and a bus-off
    /// latches.
    pub fn on_error_frame(&mut self, now_ns: u64, bits: u32, data: &[u8]) {
        let r = status::linux_error_frame(bits, data);
        self.counts.status.note(now_ns, &r);
        self.bus_off.note(&r);
    }

    /// Sorts one received kernel frame: delivered, filtered or refused.
    fn accept(&mut self, now_ns: u64, frame: &CanFrame) -> Option<Frame> {
        if let CanFrame::Error(e) = frame {
            self.counts.error_frames += 1;
            self.on_error_frame(now_ns, e.error_bits(), e.data());
            return None;
        }
        match from_kernel(frame) {
            Ok(f) if self.filter.is_some_and(|flt| !flt.matches(f.can_id())) => {
                self.counts.filtered += 1;
                None
            }
            Ok(f) => {
                self.counts.rx_frames += 1;
                Some(f)
            }
            Err(Refused::Error(_)) => {
                self.counts.error_frames += 1;
                None
            }
            Err(_) => {
                self.counts.refused += 1;
                None
            }
        }
    }
}

/// Tells a kernel without CAN from a missing interface: the name lookup comes first and fails
/// alike in both cases, so a socket bound to every interface (index 0) decides.
fn open_error(iface: &str, e: std::io::Error) -> SocketCanOpenError {
    if is_no_kernel_support(&e) {
        return SocketCanOpenError::NoKernelSupport {
            iface: iface.to_string(),
            source: e,
        };
    }
    if e.raw_os_error() == Some(nix::errno::Errno::ENODEV as i32) {
        return match CanSocket::open_iface(0) {
            Err(probe) if is_no_kernel_support(&probe) => SocketCanOpenError::NoKernelSupport {
                iface: iface.to_string(),
                source: probe,
            },
            _ => SocketCanOpenError::NoSuchInterface {
                iface: iface.to_string(),
            },
        };
    }
    SocketCanOpenError::Io {
        iface: iface.to_string(),
        what: "opening the CAN socket",
        source: e,
    }
}

impl Bus for SocketCanBus {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        if self.bus_off.is_off() {
            return Err(BusError::BusOff);
        }
        let mut n = 0;
        while n < out.len() {
            match self.socket.read_frame() {
                Ok(f) => {
                    if let Some(f) = self.accept(now_ns, &f) {
                        out[n] = f;
                        n += 1;
                    }
                    if self.bus_off.is_off() {
                        return Err(BusError::BusOff);
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => {
                    let err = self.io_error(&e);
                    return if n > 0 { Ok(n) } else { Err(err) };
                }
            }
        }
        Ok(n)
    }

    fn send(&mut self, _now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        if self.bus_off.is_off() {
            return Err(BusError::BusOff);
        }
        match self.socket.write_frame(&to_kernel(frame)) {
            Ok(()) => {
                self.counts.tx_frames += 1;
                Ok(())
            }
            // ENOBUFS: the interface's transmit queue is full.
            Err(e)
                if e.kind() == ErrorKind::WouldBlock
                    || e.raw_os_error() == Some(nix::errno::Errno::ENOBUFS as i32) =>
            {
                self.counts.tx_full += 1;
                Err(BusError::TxFull)
            }
            Err(e) => Err(self.io_error(&e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::status::ControllerState;
    use socketcan::{CanErrorFrame, CanRemoteFrame, ExtendedId, Frame as _};

    fn frame(id: u16, data: &[u8]) -> Frame {
        Frame::new(id, data).unwrap()
    }

    #[test]
    fn frames_convert_both_ways() {
        for (id, data) in [
            (0x180u16, &[1u8, 2, 3, 4, 5, 6, 7, 8][..]),
            (0x000, &[]),
            (0x7FF, &[0xAA]),
        ] {
            let f = frame(id, data);
            let k = to_kernel(&f);
            assert_eq!(k.raw_id(), u32::from(id));
            assert!(!k.is_extended() && k.is_data_frame());
            assert_eq!(k.data(), data);
            assert_eq!(from_kernel(&k), Ok(f));
        }
    }

    #[test]
    fn extended_remote_and_error_frames_are_refused() {
        let ext = CanDataFrame::new(ExtendedId::new(0x1234_5678).unwrap(), &[1]).unwrap();
        assert_eq!(
            from_kernel(&CanFrame::Data(ext)),
            Err(Refused::Extended(0x1234_5678))
        );
        let remote = CanRemoteFrame::new_remote(StandardId::new(0x180).unwrap(), 2).unwrap();
        assert_eq!(
            from_kernel(&CanFrame::Remote(remote)),
            Err(Refused::Remote(0x180))
        );
        let err = CanErrorFrame::new_error(0x004, &[0; 8]).unwrap();
        assert!(matches!(
            from_kernel(&CanFrame::Error(err)),
            Err(Refused::Error(_))
        ));
        assert!(Refused::Extended(0x1234_5678)
            .to_string()
            .contains("11-bit"));
    }

    #[test]
    fn error_frames_the_kernel_would_send_decode_to_the_controllers_state() {
        use crate::can::status::linux::*;
        // As a driver sends them (can_bus_off, can_change_state): the class bits in the id, the
        // controller's detail in data[1], the counters in data[6..8].
        let state = |bits: u32, data: &[u8]| {
            let e = CanErrorFrame::new_error(bits, data).unwrap();
            status::linux_error_frame(e.error_bits(), e.data())
        };
        assert_eq!(
            state(CAN_ERR_BUSOFF, &[]).state,
            Some(ControllerState::BusOff)
        );
        let r = state(
            CAN_ERR_CRTL | CAN_ERR_CNT,
            &[0, CAN_ERR_CRTL_RX_PASSIVE, 0, 0, 0, 0, 12, 130],
        );
        assert_eq!(r.state, Some(ControllerState::Passive));
        assert!(r.passive);
        let r = state(
            CAN_ERR_CRTL | CAN_ERR_CNT,
            &[0, CAN_ERR_CRTL_TX_WARNING, 0, 0, 0, 0, 97, 0],
        );
        assert_eq!(r.state, Some(ControllerState::Warning));
        let r = state(CAN_ERR_PROT | CAN_ERR_BUSERROR, &[0, 0, 0x08, 0x0A]);
        assert!(r.bus_error && r.state.is_none());
        // socketcan's own decoding agrees on bus-off.
        let e = CanErrorFrame::new_error(CAN_ERR_BUSOFF, &[]).unwrap();
        assert!(e
            .into_error()
            .causes()
            .any(|c| matches!(c, socketcan::errors::ErrorCause::BusOff)));
    }

    #[test]
    fn the_filter_matches_like_the_kernel() {
        // The node states 0x180–0x183: id 0x180, mask 0x7FC.
        let f = IdFilter::new(0x180, 0x7FC).unwrap();
        let pass: Vec<u16> = (0..=0x7FF).filter(|id| f.matches(*id)).collect();
        assert_eq!(pass, [0x180, 0x181, 0x182, 0x183]);
        let all = IdFilter::new(0, 0).unwrap();
        assert!((0..=0x7FF).all(|id| all.matches(id)));
        assert!(IdFilter::new(0x800, 0x7FF).is_none());
        assert!(IdFilter::new(0x100, 0x800).is_none());
        assert_eq!(
            f.kernel(),
            CanFilter::new(0x180, 0x7FC | socketcan::id::CAN_EFF_FLAG)
        );
    }

    #[test]
    fn opening_reports_a_kernel_without_can_or_a_missing_interface() {
        match SocketCanBus::open("ccpnosuch0", None) {
            Ok(_) => panic!("an interface named ccpnosuch0 exists"),
            Err(e @ SocketCanOpenError::NoKernelSupport { .. }) => {
                assert!(e.to_string().contains("no SocketCAN support"), "{e}");
                eprintln!("skipping the socket part: {e}");
            }
            Err(e @ SocketCanOpenError::NoSuchInterface { .. }) => {
                assert!(e.to_string().contains("no such network interface"), "{e}");
            }
            Err(e) => panic!("unexpected error: {e}"),
        }
    }
}
