//! The serial-line CAN protocol (SLCAN, after Lawicel's CANUSB): the ASCII framing that common
//! USB–CAN adapters (CANable, USBtin, CANUSB) speak over a serial port, and [`SlcanBus`], a
//! [`Bus`] over such a port.
//!
//! Every line ends with `\r`; the adapter answers a command with `\r` (done) or a bell `\x07`
//! (refused), and forwards each frame it receives from the bus as a line:
//!
//! | line | meaning | here |
//! |---|---|---|
//! | `tIIILDD…` | data frame: 3 hex digits of id, a length digit 0–8, 2 hex digits a byte (an optional 4-hex-digit timestamp may follow) | [`Line::Frame`] |
//! | `TIIIIIIIILDD…`, `RIIIIIIIIL` | extended (29-bit) data or remote frame | refused ([`LineError::Extended`]), counted |
//! | `d…`, `D…`, `b…`, `B…` | CAN FD frames | refused ([`LineError::Fd`]), counted |
//! | `rIIIL` | remote frame | [`Line::Remote`]: counted, not delivered (the node protocol has none) |
//! | `\r` alone | command done | [`Line::Ack`] |
//! | `z`, `Z` | frame queued for transmission | [`Line::Queued`] |
//! | `\x07` | command or frame refused | [`Line::Bell`] |
//! | `Fxx` | the adapter's status flags, its reply to `F` | [`Line::Status`] (`can::status`) |
//! | `s<a\|w\|p\|b>RRRTTT` | a controller state change with the error counters (the Linux `slcan` driver's extension) | [`Line::State`] |
//! | `e…` | bus errors (the Linux `slcan` driver's extension) | [`Line::ErrorReport`] |
//! | `C`, `O`, `L`, `Sn`, `V…`, `N…`, `F`, … | commands and their replies | [`Line::Control`]: counted, ignored (an adapter's side, `SlcanBus::act_as_adapter`, answers `F`) |
//!
//! Opening a channel is `C\r` (close, in case it was open), `S<n>\r` (bitrate code, [`s_code`])
//! and `O\r` (open). The two ends of a pseudo-terminal pair (the tests) are both hosts: each
//! sees the other's open sequence as control lines and frames as frames, and nobody
//! acknowledges anything.
//!
//! Bus-off: the host polls the adapter's status flags with `F\r` every
//! [`STATUS_POLL_NS`] (100 ms: [`StatusPoll`]) and reads the replies, and any state line the
//! adapter sends, as they come with the frames ([`crate::can::status`] says which bit means
//! what for which adapter). A report of bus-off makes `receive` and `send` fail with
//! [`BusError::BusOff`] from then on; warnings, error passive and bus errors are counted
//! ([`SlcanBus::events`], printed with the counts). An adapter that answers `F` with a bell or
//! not at all still shows a bus-off only as its nodes' or drives' silence.
//!
//! The codec ([`encode`], [`decode_line`], [`LineAssembler`]) is pure and never allocates;
//! [`SlcanBus`] allocates its buffers when it opens the port and never after, and neither of
//! its [`Bus`] methods blocks: the port is non-blocking, bytes that the port does not take yet
//! wait in a fixed transmit buffer, and bytes read but not yet delivered in a fixed receive
//! buffer.

use super::status::{self, ControllerState, FlagProfile, LinkEvents};
use super::{Bus, BusError, Frame, MAX_DLC};
use std::fmt;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Longest frame line [`encode`] writes: `t`, 3 id digits, a length digit, 16 data digits, `\r`.
pub const MAX_FRAME_LINE: usize = 22;
/// Longest line the assembler holds, terminator excluded: an extended frame of 8 bytes with a
/// timestamp (`T` + 8 + 1 + 16 + 4). Longer lines are overflows.
pub const MAX_LINE: usize = 30;
/// The bitrates SLCAN can set, bit/s, and their `S` codes (Lawicel's table; S7 is 800 kbit/s
/// there, while the CANable firmware reads it as 750 kbit/s: prefer another rate with those).
pub const BITRATES: [(u32, u8); 9] = [
    (10_000, 0),
    (20_000, 1),
    (50_000, 2),
    (100_000, 3),
    (125_000, 4),
    (250_000, 5),
    (500_000, 6),
    (800_000, 7),
    (1_000_000, 8),
];
/// The CAN bitrate of the node protocol (schemas/can.md), the default of `slcan:` specs.
pub const DEFAULT_BITRATE: u32 = 1_000_000;
/// Baud rate of the serial line. USB adapters (CDC-ACM) and pseudo-terminals ignore it;
/// 115200 is what python-can sets.
pub const TTY_BAUD: u32 = 115_200;

const HEX: &[u8; 16] = b"0123456789ABCDEF";
/// Command and reply letters of the Lawicel protocol and its common extensions.
const CONTROL: &[u8] = b"AaCEFILMmNOPQSsUVvWXZ";

/// The `S` code of `bitrate`, if SLCAN has one.
pub fn s_code(bitrate: u32) -> Option<u8> {
    BITRATES
        .iter()
        .find(|(b, _)| *b == bitrate)
        .map(|(_, c)| *c)
}

/// The bitrates with an `S` code, for messages: "10000, 20000, …, 1000000".
pub fn bitrate_list() -> String {
    let v: Vec<String> = BITRATES.iter().map(|(b, _)| b.to_string()).collect();
    v.join(", ")
}

/// The bytes that open a channel at `bitrate`: `C\rS<n>\rO\r`.
pub fn open_sequence(bitrate: u32) -> Option<[u8; 7]> {
    let code = s_code(bitrate)?;
    Some([b'C', b'\r', b'S', b'0' + code, b'\r', b'O', b'\r'])
}

/// Writes `frame` as `tIIILDD…\r` into `out`; returns the number of bytes.
pub fn encode(frame: &Frame, out: &mut [u8; MAX_FRAME_LINE]) -> usize {
    let id = frame.can_id();
    out[0] = b't';
    out[1] = HEX[usize::from(id >> 8) & 0xF];
    out[2] = HEX[usize::from(id >> 4) & 0xF];
    out[3] = HEX[usize::from(id) & 0xF];
    out[4] = b'0' + frame.len() as u8;
    let mut n = 5;
    for b in frame.bytes() {
        out[n] = HEX[usize::from(b >> 4)];
        out[n + 1] = HEX[usize::from(b & 0xF)];
        n += 2;
    }
    out[n] = b'\r';
    n + 1
}

/// One decoded line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Line {
    /// A standard data frame.
    Frame(Frame),
    /// A standard remote frame (id, requested length).
    Remote {
        /// Identifier.
        id: u16,
        /// Requested length.
        dlc: u8,
    },
    /// `\r` alone: the adapter did a command.
    Ack,
    /// `z` or `Z`: the adapter queued a frame.
    Queued,
    /// `\x07`: the adapter refused a command or a frame.
    Bell,
    /// A command or reply (its letter), e.g. the peer's `C`, `S8`, `O` on a pty pair.
    Control(u8),
    /// `Fxx`: the adapter's status flags.
    Status(u8),
    /// `sXRRRTTT`: the controller's state and its receive and transmit error counters.
    State {
        /// The state.
        state: ControllerState,
        /// Receive error counter.
        rx: u16,
        /// Transmit error counter.
        tx: u16,
    },
    /// `e…`: bus errors.
    ErrorReport,
}

/// Why a line is not a frame of the node protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum LineError {
    /// An extended (29-bit) frame.
    #[error(
        "extended (29-bit) frame 0x{0:08X} refused: the node protocol uses 11-bit identifiers"
    )]
    Extended(u32),
    /// A CAN FD frame.
    #[error("CAN FD frame refused: the node protocol uses classic CAN")]
    Fd,
    /// A character that should be a hex digit is not.
    #[error("character {0} is not a hex digit")]
    NotHex(usize),
    /// The length digit is not 0–8.
    #[error("length `{}` is not a digit 0-8", char::from(*.0))]
    Dlc(u8),
    /// The line is not as long as its length digit says.
    #[error("a frame of {dlc} bytes is {expected} characters long (or {} with a timestamp), got {got}", .expected + 4)]
    Length {
        /// The length digit.
        dlc: u8,
        /// Characters expected without a timestamp.
        expected: usize,
        /// Characters found.
        got: usize,
    },
    /// A standard id above 0x7FF.
    #[error("id 0x{0:03X} does not fit in 11 bits")]
    IdTooLarge(u16),
    /// The first character is not a line type of the protocol.
    #[error("unknown line type 0x{0:02X}")]
    Unknown(u8),
    /// More than [`MAX_LINE`] characters without a `\r`.
    #[error("line longer than {MAX_LINE} characters")]
    Overflow,
}

fn hex_digit(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'A'..=b'F' => Some(b - b'A' + 10),
        b'a'..=b'f' => Some(b - b'a' + 10),
        _ => None,
    }
}

fn hex(line: &[u8], from: usize, digits: usize) -> Result<u32, LineError> {
    let mut v = 0u32;
    for (i, b) in line[from..from + digits].iter().enumerate() {
        v = (v << 4) | u32::from(hex_digit(*b).ok_or(LineError::NotHex(from + i))?);
    }
    Ok(v)
}

/// The length digit at `at` and the line length it implies, checked against the line (an
/// optional 4-hex-digit timestamp after the data is accepted).
fn length(line: &[u8], at: usize, data: bool) -> Result<u8, LineError> {
    let c = *line.get(at).ok_or(LineError::Length {
        dlc: 0,
        expected: at + 1,
        got: line.len(),
    })?;
    let dlc = match c {
        b'0'..=b'8' => c - b'0',
        _ => return Err(LineError::Dlc(c)),
    };
    let expected = at + 1 + if data { 2 * usize::from(dlc) } else { 0 };
    if line.len() == expected + 4 {
        hex(line, expected, 4)?;
    } else if line.len() != expected {
        return Err(LineError::Length {
            dlc,
            expected,
            got: line.len(),
        });
    }
    Ok(dlc)
}

/// Decodes one line, its `\r` removed.
pub fn decode_line(line: &[u8]) -> Result<Line, LineError> {
    let Some(&kind) = line.first() else {
        return Ok(Line::Ack);
    };
    match kind {
        b't' | b'r' => {
            if line.len() < 5 {
                return Err(LineError::Length {
                    dlc: 0,
                    expected: 5,
                    got: line.len(),
                });
            }
            let id = hex(line, 1, 3)? as u16;
            if id > 0x7FF {
                return Err(LineError::IdTooLarge(id));
            }
            let dlc = length(line, 4, kind == b't')?;
            if kind == b'r' {
                return Ok(Line::Remote { id, dlc });
            }
            let mut data = [0u8; MAX_DLC];
            for (i, d) in data.iter_mut().take(usize::from(dlc)).enumerate() {
                *d = hex(line, 5 + 2 * i, 2)? as u8;
            }
            Ok(Line::Frame(Frame::from_protocol(
                id,
                usize::from(dlc),
                data,
            )))
        }
        b'T' | b'R' if line.len() >= 9 => Err(LineError::Extended(hex(line, 1, 8)?)),
        b'T' | b'R' => Err(LineError::Length {
            dlc: 0,
            expected: 10,
            got: line.len(),
        }),
        b'd' | b'D' | b'b' | b'B' => Err(LineError::Fd),
        b'z' | b'Z' if line.len() == 1 => Ok(Line::Queued),
        b'F' if line.len() == 3 => Ok(Line::Status(hex(line, 1, 2)? as u8)),
        b's' if line.len() == 8 && line[2..].iter().all(u8::is_ascii_digit) => {
            match status::slcan_state(line[1]) {
                Some(state) => {
                    let dec = |a: usize| {
                        line[a..a + 3]
                            .iter()
                            .fold(0u16, |v, &d| v * 10 + u16::from(d - b'0'))
                    };
                    Ok(Line::State {
                        state,
                        rx: dec(2),
                        tx: dec(5),
                    })
                }
                None => Ok(Line::Control(b's')),
            }
        }
        b'e' if line.len() >= 2 => Ok(Line::ErrorReport),
        c if CONTROL.contains(&c) => Ok(Line::Control(c)),
        c => Err(LineError::Unknown(c)),
    }
}

/// Counts of the lines an assembler has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LineCounts {
    /// Lines completed (frames, acknowledgments, bells, control, errors).
    pub lines: u64,
    /// Lines that did not decode (not counting extended, FD and overflowing lines).
    pub malformed: u64,
    /// Extended and CAN FD frames, refused.
    pub refused: u64,
    /// Lines longer than [`MAX_LINE`], dropped.
    pub overflows: u64,
}

/// Splits a byte stream into lines with a buffer of fixed size, decodes them and counts the
/// ones that fail. Never allocates.
#[derive(Debug, Clone)]
pub struct LineAssembler {
    buf: [u8; MAX_LINE],
    len: usize,
    overflowed: bool,
    counts: LineCounts,
}

impl Default for LineAssembler {
    fn default() -> Self {
        Self::new()
    }
}

impl LineAssembler {
    /// An empty assembler.
    pub fn new() -> Self {
        Self {
            buf: [0; MAX_LINE],
            len: 0,
            overflowed: false,
            counts: LineCounts::default(),
        }
    }

    /// The counts so far.
    pub fn counts(&self) -> LineCounts {
        self.counts
    }

    /// Takes one byte; at the end of a line returns what it decoded to. A line cut off by a
    /// bell is counted malformed (the bell itself is returned).
    pub fn push(&mut self, byte: u8) -> Option<Result<Line, LineError>> {
        match byte {
            b'\r' => Some(self.finish()),
            0x07 => {
                if self.len > 0 || self.overflowed {
                    self.counts.malformed += 1;
                }
                self.len = 0;
                self.overflowed = false;
                self.counts.lines += 1;
                Some(Ok(Line::Bell))
            }
            // Some adapters end lines with "\r\n".
            b'\n' => None,
            _ if self.len == MAX_LINE => {
                self.overflowed = true;
                None
            }
            _ => {
                self.buf[self.len] = byte;
                self.len += 1;
                None
            }
        }
    }

    fn finish(&mut self) -> Result<Line, LineError> {
        self.counts.lines += 1;
        let result = if self.overflowed {
            Err(LineError::Overflow)
        } else {
            decode_line(&self.buf[..self.len])
        };
        match result {
            Err(LineError::Overflow) => self.counts.overflows += 1,
            Err(LineError::Extended(_) | LineError::Fd) => self.counts.refused += 1,
            Err(_) => self.counts.malformed += 1,
            Ok(_) => {}
        }
        self.len = 0;
        self.overflowed = false;
        result
    }
}

/// Counts of an [`SlcanBus`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SlcanCounts {
    /// Data frames delivered to the caller.
    pub rx_frames: u64,
    /// Frames queued for the port.
    pub tx_frames: u64,
    /// The line counts (malformed, refused, overflowing lines).
    pub lines: LineCounts,
    /// Remote frames (not delivered).
    pub remote: u64,
    /// `\r` acknowledgments.
    pub acks: u64,
    /// `z`/`Z` transmit acknowledgments.
    pub queued: u64,
    /// Bells: the adapter refused something.
    pub bells: u64,
    /// Command and reply lines (the peer's open sequence on a pty pair).
    pub control: u64,
    /// Frames refused because the transmit buffer was full.
    pub tx_full: u64,
    /// Read and write errors of the port.
    pub io_errors: u64,
    /// The adapter's status reports (`F` replies, state and error lines).
    pub status: LinkEvents,
    /// `F` polls sent (host) or answered (adapter side).
    pub polls: u64,
}

impl fmt::Display for SlcanCounts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} frames in, {} out; {} malformed, {} refused (extended/FD), {} remote, {} overflowing lines; {} acks, {} queued, {} bells, {} control lines; {} tx full, {} I/O errors; {} status polls, {}",
            self.rx_frames,
            self.tx_frames,
            self.lines.malformed,
            self.lines.refused,
            self.remote,
            self.lines.overflows,
            self.acks,
            self.queued,
            self.bells,
            self.control,
            self.tx_full,
            self.io_errors,
            self.polls,
            self.status
        )
    }
}

/// How often the host asks an SLCAN adapter for its status flags (`F\r`), ns.
pub const STATUS_POLL_NS: u64 = 100_000_000;

/// The host's status polling of an SLCAN adapter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusPoll {
    /// Send `F\r` this often, ns (None: never; state lines are still read).
    pub period_ns: Option<u64>,
    /// How to read the reply's bits.
    pub profile: FlagProfile,
}

/// A status poll period that is not a finite number of milliseconds ≥ 0.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error("status poll period {0} ms: expected a finite number of milliseconds, 0 (never) or more")]
pub struct PollPeriodError(pub f64);

impl StatusPoll {
    /// Polls every `period_ms` milliseconds (0: never; state lines are still read) and reads
    /// the replies with `profile` (`run --slcan-poll-ms`, `--slcan-flags`).
    pub fn new(period_ms: f64, profile: FlagProfile) -> Result<Self, PollPeriodError> {
        if !period_ms.is_finite() || period_ms < 0.0 {
            return Err(PollPeriodError(period_ms));
        }
        let ns = (period_ms * 1e6).round() as u64;
        Ok(Self {
            period_ns: (ns > 0).then_some(ns),
            profile,
        })
    }
}

impl Default for StatusPoll {
    fn default() -> Self {
        Self {
            period_ns: Some(STATUS_POLL_NS),
            profile: FlagProfile::Lawicel,
        }
    }
}

/// The status an adapter's side reports once its bus is off (`SlcanBus::act_as_adapter`):
/// error warning, error passive and bit 7 (a Lawicel bus error, a USBtin bus-off).
pub const BUS_OFF_FLAGS: u8 =
    status::flag::ERROR_WARNING | status::flag::ERROR_PASSIVE | status::flag::BIT7;

/// The state line an adapter's side sends when its bus goes off (Linux slcan's form).
pub const BUS_OFF_LINE: &[u8] = b"sb256256\r";

/// Why a serial port could not be opened as an SLCAN bus.
#[derive(Debug, Error)]
pub enum SlcanOpenError {
    /// The device does not exist.
    #[error("{}: no such device (expected a serial port such as /dev/ttyACM0)", .0.display())]
    NotFound(PathBuf),
    /// The path is not a terminal device.
    #[error("{}: not a serial port (not a tty)", .0.display())]
    NotATty(PathBuf),
    /// No `S` code for the bitrate.
    #[error("{}: SLCAN has no bitrate code for {bitrate} bit/s (expected one of {list})", path.display(), list = bitrate_list())]
    Bitrate {
        /// The device.
        path: PathBuf,
        /// The bitrate asked for, bit/s.
        bitrate: u32,
    },
    /// Opening or configuring the port failed.
    #[error("{}: cannot open the serial port: {source}", path.display())]
    Port {
        /// The device.
        path: PathBuf,
        /// What the serial port layer said.
        source: std::io::Error,
    },
}

/// A fixed-capacity byte buffer: append at the end, consume from the start.
#[derive(Debug)]
struct Bytes {
    buf: Box<[u8]>,
    start: usize,
    end: usize,
}

impl Bytes {
    fn new(capacity: usize) -> Self {
        Self {
            buf: vec![0; capacity].into_boxed_slice(),
            start: 0,
            end: 0,
        }
    }

    fn pending(&self) -> &[u8] {
        &self.buf[self.start..self.end]
    }

    fn consume(&mut self, n: usize) {
        self.start = (self.start + n).min(self.end);
        if self.start == self.end {
            self.start = 0;
            self.end = 0;
        }
    }

    /// The free space at the end, after moving the pending bytes to the front.
    fn spare(&mut self) -> &mut [u8] {
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        &mut self.buf[self.end..]
    }

    fn commit(&mut self, n: usize) {
        self.end = (self.end + n).min(self.buf.len());
    }

    fn append(&mut self, bytes: &[u8]) -> bool {
        let spare = self.spare();
        if spare.len() < bytes.len() {
            return false;
        }
        spare[..bytes.len()].copy_from_slice(bytes);
        self.commit(bytes.len());
        true
    }
}

/// Bytes read from the port at most per read call, and bytes waiting for delivery.
const RX_BUFFER: usize = 1024;
/// Bytes waiting for the port: 4096 is 186 of the longest frame lines, 73 ticks of the
/// 4-joint exoskeleton's commands.
const TX_BUFFER: usize = 4096;

/// An SLCAN adapter (or the other end of a pseudo-terminal pair) on a serial port, as a [`Bus`].
///
/// `receive` reads whatever bytes the port has and delivers the data frames in them (the
/// caller's `now_ns` is their time: the protocol's own timestamps are ignored); `send` queues
/// the frame's line and writes as much as the port takes. Neither blocks or allocates. A port
/// that hangs up (the adapter unplugged, the pty pair closed) makes both fail with
/// [`BusError::Closed`] from then on.
#[derive(Debug)]
pub struct SlcanBus {
    port: std::fs::File,
    device: PathBuf,
    assembler: LineAssembler,
    rx: Bytes,
    tx: Bytes,
    counts: SlcanCounts,
    last_error: Option<i32>,
    closed: bool,
    poll: StatusPoll,
    next_poll_ns: Option<u64>,
    /// The adapter's side (sim-nodes): its status flags, and whether it answers `F`.
    adapter: Option<u8>,
    bus_off: status::BusOffLatch,
}

impl SlcanBus {
    /// Opens `device`, discards what it had buffered, and opens the channel at `bitrate`.
    pub fn open(device: &Path, bitrate: u32) -> Result<Self, SlcanOpenError> {
        let sequence = open_sequence(bitrate).ok_or_else(|| SlcanOpenError::Bitrate {
            path: device.to_path_buf(),
            bitrate,
        })?;
        let port = port::open(device)?;
        let mut bus = Self {
            port,
            device: device.to_path_buf(),
            assembler: LineAssembler::new(),
            rx: Bytes::new(RX_BUFFER),
            tx: Bytes::new(TX_BUFFER),
            counts: SlcanCounts::default(),
            last_error: None,
            closed: false,
            poll: StatusPoll::default(),
            next_poll_ns: None,
            adapter: None,
            bus_off: status::BusOffLatch::default(),
        };
        bus.tx.append(&sequence);
        bus.flush().map_err(|_| SlcanOpenError::Port {
            path: device.to_path_buf(),
            source: bus
                .last_error()
                .unwrap_or_else(|| std::io::ErrorKind::Other.into()),
        })?;
        Ok(bus)
    }

    /// True once, the first time it is asked after the adapter reported bus-off (the runtime's
    /// `World::prepare` for our node protocol, which has no drive layer to latch it).
    pub fn take_bus_off(&mut self) -> bool {
        self.bus_off.take()
    }

    /// The port's descriptor (readable when bytes arrived).
    pub fn raw_fd(&self) -> std::os::fd::RawFd {
        std::os::fd::AsRawFd::as_raw_fd(&self.port)
    }

    /// Sets the status polling (the default: `F\r` every [`STATUS_POLL_NS`], Lawicel bits).
    pub fn set_status_poll(&mut self, poll: StatusPoll) {
        self.poll = poll;
    }

    /// Plays the adapter's side of the port (`sim-nodes`): answers the host's `F\r` with its
    /// status flags (0 until [`Bus::report_bus_off`]) and polls nothing itself.
    pub fn act_as_adapter(&mut self) {
        self.adapter = Some(0);
        self.poll.period_ns = None;
    }

    /// The adapter's status reports so far.
    pub fn events(&self) -> LinkEvents {
        self.counts.status
    }

    /// The device path.
    pub fn device(&self) -> &Path {
        &self.device
    }

    /// Counts so far.
    pub fn counts(&self) -> SlcanCounts {
        SlcanCounts {
            lines: self.assembler.counts(),
            ..self.counts
        }
    }

    /// The last read or write error of the port, if any.
    pub fn last_error(&self) -> Option<std::io::Error> {
        self.last_error.map(std::io::Error::from_raw_os_error)
    }

    /// Bytes queued but not yet taken by the port.
    pub fn tx_pending(&self) -> usize {
        self.tx.pending().len()
    }

    /// Writes queued bytes until the port stops taking them.
    fn flush(&mut self) -> Result<(), BusError> {
        while !self.tx.pending().is_empty() {
            match self.port.write(self.tx.pending()) {
                Ok(0) => return Err(self.hang_up(None)),
                Ok(n) => self.tx.consume(n),
                Err(e) => match e.kind() {
                    std::io::ErrorKind::WouldBlock => break,
                    std::io::ErrorKind::Interrupted => continue,
                    _ => return Err(self.io_error(&e)),
                },
            }
        }
        Ok(())
    }

    fn io_error(&mut self, e: &std::io::Error) -> BusError {
        self.counts.io_errors += 1;
        self.last_error = e.raw_os_error();
        match e.raw_os_error() {
            // The other end is gone: an unplugged adapter, a closed pty master.
            Some(code) if port::is_hang_up(code) => self.hang_up(Some(code)),
            // Never allocates: an empty String has no heap buffer.
            _ => BusError::Io(String::new()),
        }
    }

    fn hang_up(&mut self, code: Option<i32>) -> BusError {
        self.closed = true;
        self.last_error = code.or(self.last_error);
        BusError::Closed
    }

    /// Decodes buffered bytes into `out[*n..]`; stops when `out` is full.
    fn parse(&mut self, now_ns: u64, out: &mut [Frame], n: &mut usize) {
        let mut used = 0;
        for &b in self.rx.pending() {
            if *n == out.len() {
                break;
            }
            used += 1;
            // A status flag reply, a state line or an error line says what the controller
            // reports; every other line is counted.
            let report = match self.assembler.push(b) {
                Some(Ok(Line::Frame(f))) => {
                    out[*n] = f;
                    *n += 1;
                    self.counts.rx_frames += 1;
                    None
                }
                Some(Ok(Line::Remote { .. })) => {
                    self.counts.remote += 1;
                    None
                }
                Some(Ok(Line::Ack)) => {
                    self.counts.acks += 1;
                    None
                }
                Some(Ok(Line::Queued)) => {
                    self.counts.queued += 1;
                    None
                }
                Some(Ok(Line::Bell)) => {
                    self.counts.bells += 1;
                    None
                }
                Some(Ok(Line::Control(c))) => {
                    self.counts.control += 1;
                    if let (Some(flags), b'F') = (self.adapter, c) {
                        let hex = |v: u8| HEX[usize::from(v & 0xF)];
                        let reply = [b'F', hex(flags >> 4), hex(flags), b'\r'];
                        if self.tx.append(&reply) {
                            self.counts.polls += 1;
                        }
                    }
                    None
                }
                Some(Ok(Line::Status(flags))) => {
                    Some(status::slcan_flags(flags, self.poll.profile))
                }
                Some(Ok(Line::State { state, .. })) => Some(status::Report {
                    state: Some(state),
                    warning: state == ControllerState::Warning,
                    passive: state == ControllerState::Passive,
                    ..status::Report::default()
                }),
                Some(Ok(Line::ErrorReport)) => Some(status::Report {
                    bus_error: true,
                    ..status::Report::default()
                }),
                Some(Err(_)) | None => None,
            };
            // The host's side counts it, and a bus-off latches; the adapter's side (sim-nodes)
            // reads no reports.
            if let (Some(r), None) = (report, self.adapter) {
                self.counts.status.note(now_ns, &r);
                self.bus_off.note(&r);
            }
        }
        self.rx.consume(used);
    }
}

impl Bus for SlcanBus {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        if self.closed {
            return Err(BusError::Closed);
        }
        if self.bus_off.is_off() {
            return Err(BusError::BusOff);
        }
        if let Some(period) = self.poll.period_ns {
            if self.next_poll_ns.is_none_or(|t| now_ns >= t) && self.tx.append(b"F\r") {
                self.counts.polls += 1;
                self.next_poll_ns = Some(now_ns + period);
            }
        }
        self.flush()?;
        let mut n = 0;
        loop {
            self.parse(now_ns, out, &mut n);
            if self.bus_off.is_off() {
                return Err(BusError::BusOff);
            }
            if n == out.len() {
                return Ok(n);
            }
            let read = self.port.read(self.rx.spare());
            match read {
                Ok(0) => {
                    let e = self.hang_up(None);
                    return if n > 0 { Ok(n) } else { Err(e) };
                }
                Ok(k) => self.rx.commit(k),
                Err(e) => match e.kind() {
                    std::io::ErrorKind::WouldBlock => return Ok(n),
                    std::io::ErrorKind::Interrupted => continue,
                    _ => {
                        let err = self.io_error(&e);
                        return if n > 0 { Ok(n) } else { Err(err) };
                    }
                },
            }
        }
    }

    fn send(&mut self, _now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        if self.closed {
            return Err(BusError::Closed);
        }
        if self.bus_off.is_off() {
            return Err(BusError::BusOff);
        }
        let mut line = [0u8; MAX_FRAME_LINE];
        let len = encode(frame, &mut line);
        if !self.tx.append(&line[..len]) {
            self.flush()?;
            if !self.tx.append(&line[..len]) {
                self.counts.tx_full += 1;
                return Err(BusError::TxFull);
            }
        }
        self.counts.tx_frames += 1;
        self.flush()
    }

    fn report_bus_off(&mut self, _now_ns: u64) {
        if let Some(flags) = self.adapter {
            if flags != BUS_OFF_FLAGS {
                self.adapter = Some(BUS_OFF_FLAGS);
                self.tx.append(BUS_OFF_LINE);
                let _ = self.flush();
            }
        }
    }
}

/// Opening the serial port: the only place that touches the operating system's descriptors.
mod port {
    use super::SlcanOpenError;
    use nix::errno::Errno;
    use nix::fcntl::{fcntl, FcntlArg, OFlag};
    use serialport::{ClearBuffer, SerialPort};
    use std::fs::File;
    use std::io::IsTerminal;
    use std::os::fd::{FromRawFd, IntoRawFd};
    use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
    use std::path::Path;

    /// Opens `device` as a raw, exclusive, non-blocking serial port with its input discarded.
    pub(super) fn open(device: &Path) -> Result<File, SlcanOpenError> {
        check_tty(device)?;
        let io = |source: std::io::Error| SlcanOpenError::Port {
            path: device.to_path_buf(),
            source,
        };
        let port = serialport::new(device.to_string_lossy(), super::TTY_BAUD)
            .timeout(std::time::Duration::ZERO)
            .open_native()
            .map_err(|e| io(e.into()))?;
        port.clear(ClearBuffer::All).map_err(|e| io(e.into()))?;
        // SAFETY: `into_raw_fd` hands over the descriptor without closing it, so the `File`
        // becomes its only owner.
        let file = unsafe { File::from_raw_fd(port.into_raw_fd()) };
        let flags = fcntl(&file, FcntlArg::F_GETFL).map_err(|e| io(e.into()))?;
        let flags = OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK;
        fcntl(&file, FcntlArg::F_SETFL(flags)).map_err(|e| io(e.into()))?;
        Ok(file)
    }

    /// Refuses what is not a terminal before the serial layer gives a vaguer message. Opening
    /// with O_NOCTTY | O_NONBLOCK has no side effect on a tty.
    fn check_tty(device: &Path) -> Result<(), SlcanOpenError> {
        let meta = std::fs::metadata(device)
            .map_err(|_| SlcanOpenError::NotFound(device.to_path_buf()))?;
        if !meta.file_type().is_char_device() {
            return Err(SlcanOpenError::NotATty(device.to_path_buf()));
        }
        let probe = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags((OFlag::O_NOCTTY | OFlag::O_NONBLOCK).bits())
            .open(device)
            .map_err(|source| SlcanOpenError::Port {
                path: device.to_path_buf(),
                source,
            })?;
        if !probe.is_terminal() {
            return Err(SlcanOpenError::NotATty(device.to_path_buf()));
        }
        Ok(())
    }

    /// Errors that mean the other end of the line is gone.
    pub(super) fn is_hang_up(code: i32) -> bool {
        [
            Errno::EIO,
            Errno::EPIPE,
            Errno::ENXIO,
            Errno::ENODEV,
            Errno::EBADF,
        ]
        .iter()
        .any(|e| *e as i32 == code)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn frame(id: u16, data: &[u8]) -> Frame {
        Frame::new(id, data).unwrap()
    }

    fn encoded(f: &Frame) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME_LINE];
        let n = encode(f, &mut buf);
        buf[..n].to_vec()
    }

    fn lines(bytes: &[u8]) -> (Vec<Result<Line, LineError>>, LineCounts) {
        let mut a = LineAssembler::new();
        let out = bytes.iter().filter_map(|b| a.push(*b)).collect();
        (out, a.counts())
    }

    #[test]
    fn frames_encode_as_lawicel_lines() {
        assert_eq!(
            encoded(&frame(0x180, &[0x12, 0xAB, 0, 0xFF])),
            b"t180412AB00FF\r"
        );
        assert_eq!(encoded(&frame(0x7FF, &[])), b"t7FF0\r");
        let long = encoded(&frame(0x001, &[1; 8]));
        assert_eq!(long, b"t00180101010101010101\r");
        assert_eq!(long.len(), MAX_FRAME_LINE);
    }

    #[test]
    fn every_frame_round_trips() {
        for id in [0u16, 1, 0x100, 0x180, 0x2A5, 0x7FF] {
            for len in 0..=8 {
                let data: Vec<u8> = (0..len)
                    .map(|i| (id as u8).wrapping_mul(31).wrapping_add(i * 17))
                    .collect();
                let f = frame(id, &data);
                let line = encoded(&f);
                assert_eq!(line.last(), Some(&b'\r'));
                assert_eq!(decode_line(&line[..line.len() - 1]), Ok(Line::Frame(f)));
            }
        }
    }

    #[test]
    fn lower_case_hex_and_a_timestamp_are_accepted() {
        let f = frame(0x1ab, &[0xcd]);
        assert_eq!(decode_line(b"t1ab1cd"), Ok(Line::Frame(f)));
        assert_eq!(decode_line(b"t1AB1CD12eF"), Ok(Line::Frame(f)));
        assert_eq!(decode_line(b"t1AB1CD12eG"), Err(LineError::NotHex(10)));
    }

    #[test]
    fn bad_frame_lines_say_what_is_wrong() {
        assert_eq!(
            decode_line(b"t1801"),
            Err(LineError::Length {
                dlc: 1,
                expected: 7,
                got: 5
            })
        );
        assert_eq!(
            decode_line(b"t18"),
            Err(LineError::Length {
                dlc: 0,
                expected: 5,
                got: 3
            })
        );
        assert_eq!(decode_line(b"t1809"), Err(LineError::Dlc(b'9')));
        assert_eq!(decode_line(b"t18G0"), Err(LineError::NotHex(3)));
        assert_eq!(decode_line(b"t8000"), Err(LineError::IdTooLarge(0x800)));
        assert_eq!(decode_line(b"t1801X1"), Err(LineError::NotHex(5)));
        assert_eq!(decode_line(b"#"), Err(LineError::Unknown(b'#')));
        let msg = LineError::Length {
            dlc: 1,
            expected: 7,
            got: 5,
        }
        .to_string();
        assert_eq!(
            msg,
            "a frame of 1 bytes is 7 characters long (or 11 with a timestamp), got 5"
        );
    }

    #[test]
    fn extended_and_fd_frames_are_refused_with_their_id() {
        let e = decode_line(b"T123456782AABB").unwrap_err();
        assert_eq!(e, LineError::Extended(0x1234_5678));
        assert!(
            e.to_string().contains("0x12345678") && e.to_string().contains("11-bit"),
            "{e}"
        );
        assert_eq!(
            decode_line(b"R123456780"),
            Err(LineError::Extended(0x1234_5678))
        );
        assert_eq!(
            decode_line(b"T12"),
            Err(LineError::Length {
                dlc: 0,
                expected: 10,
                got: 3
            })
        );
        assert_eq!(decode_line(b"d1231AA"), Err(LineError::Fd));
    }

    #[test]
    fn remote_acks_bells_and_commands_are_recognised() {
        assert_eq!(
            decode_line(b"r1803"),
            Ok(Line::Remote { id: 0x180, dlc: 3 })
        );
        assert_eq!(decode_line(b""), Ok(Line::Ack));
        assert_eq!(decode_line(b"z"), Ok(Line::Queued));
        assert_eq!(decode_line(b"Z"), Ok(Line::Queued));
        for cmd in [
            &b"C"[..],
            b"O",
            b"S8",
            b"V1013",
            b"N1234",
            b"F",
            b"s0314",
            b"Z1",
            b"L",
        ] {
            assert_eq!(decode_line(cmd), Ok(Line::Control(cmd[0])), "{cmd:?}");
        }
        let (out, counts) = lines(b"\x07");
        assert_eq!(out, [Ok(Line::Bell)]);
        assert_eq!(counts.malformed, 0);
    }

    #[test]
    fn status_flags_state_lines_and_error_lines_are_read() {
        assert_eq!(decode_line(b"F00"), Ok(Line::Status(0)));
        assert_eq!(decode_line(b"FA4"), Ok(Line::Status(0xA4)));
        assert_eq!(decode_line(b"Fx4"), Err(LineError::NotHex(1)));
        assert_eq!(
            decode_line(b"sb256256"),
            Ok(Line::State {
                state: ControllerState::BusOff,
                rx: 256,
                tx: 256
            })
        );
        assert_eq!(
            decode_line(b"sp057133"),
            Ok(Line::State {
                state: ControllerState::Passive,
                rx: 57,
                tx: 133
            })
        );
        // Lawicel's `s` (custom bit timing) and a state letter we do not know stay commands.
        assert_eq!(decode_line(b"sx000000"), Ok(Line::Control(b's')));
        assert_eq!(decode_line(b"e1a"), Ok(Line::ErrorReport));
        // The adapter's bus-off announcement is what its side sends.
        assert_eq!(
            decode_line(&BUS_OFF_LINE[..BUS_OFF_LINE.len() - 1]),
            Ok(Line::State {
                state: ControllerState::BusOff,
                rx: 256,
                tx: 256
            })
        );
        assert_eq!(
            status::slcan_flags(BUS_OFF_FLAGS, FlagProfile::Usbtin).state,
            Some(ControllerState::BusOff)
        );
    }

    /// A pseudo-terminal pair: the adapter's end (master) and the path of the host's (slave).
    pub(crate) fn pty() -> (std::fs::File, PathBuf) {
        use std::os::fd::FromRawFd;
        let (mut master, mut slave) = (0, 0);
        // SAFETY: openpty writes two descriptors into the two integers; the others may be null.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
        let path = std::fs::read_link(format!("/proc/self/fd/{slave}")).unwrap();
        // The slave's descriptor stays open (for the test's life), so that the master never
        // reads as hung up while the bus opens its own.
        // SAFETY: the descriptor is fresh and ours; the File owns it from here on.
        (unsafe { std::fs::File::from_raw_fd(master) }, path)
    }

    /// A USBtin's `F` reply with bit 7 (TXBO) is bus-off with `--slcan-flags usbtin`: the bus
    /// fails with `BusError::BusOff` from then on; the same reply read as Lawicel's is a bus
    /// error, counted, and the bus goes on. The poll itself goes out at the configured period.
    #[test]
    fn a_usbtin_status_reply_with_bit_7_is_bus_off_and_a_lawicel_one_a_bus_error() {
        for (profile, off) in [(FlagProfile::Usbtin, true), (FlagProfile::Lawicel, false)] {
            let (mut adapter, path) = pty();
            let mut bus = SlcanBus::open(&path, DEFAULT_BITRATE).unwrap();
            bus.set_status_poll(StatusPoll::new(10.0, profile).unwrap());
            let mut out = [Frame::default(); 8];
            // The host asks for the flags at its first read and again 10 ms later, not before.
            for t_ms in [0, 5, 10] {
                assert_eq!(bus.receive(t_ms * 1_000_000, &mut out), Ok(0));
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
            let mut wire = [0u8; 256];
            let n = adapter.read(&mut wire).unwrap();
            let text = String::from_utf8_lossy(&wire[..n]).into_owned();
            assert_eq!(text.matches("F\r").count(), 2, "{text:?}");
            adapter.write_all(b"FA4\r").unwrap();
            std::thread::sleep(std::time::Duration::from_millis(50));
            let got = bus.receive(20_000_000, &mut out);
            match off {
                true => {
                    assert_eq!(got, Err(BusError::BusOff), "{profile:?}");
                    assert_eq!(bus.receive(21_000_000, &mut out), Err(BusError::BusOff));
                    // Reported once to the runtime (`World::prepare` of our node protocol).
                    assert!(bus.take_bus_off());
                    assert!(!bus.take_bus_off());
                }
                false => {
                    assert_eq!(got, Ok(0), "{profile:?}");
                    assert!(!bus.take_bus_off());
                }
            }
        }
        assert!(StatusPoll::new(-1.0, FlagProfile::Lawicel).is_err());
        assert!(StatusPoll::new(f64::NAN, FlagProfile::Lawicel).is_err());
        assert_eq!(
            StatusPoll::new(0.0, FlagProfile::Usbtin).unwrap().period_ns,
            None
        );
        assert_eq!("usbtin".parse::<FlagProfile>(), Ok(FlagProfile::Usbtin));
        assert!("canable".parse::<FlagProfile>().is_err());
    }

    #[test]
    fn the_open_sequence_maps_bitrates_to_s_codes() {
        assert_eq!(open_sequence(1_000_000), Some(*b"C\rS8\rO\r"));
        assert_eq!(open_sequence(10_000), Some(*b"C\rS0\rO\r"));
        assert_eq!(open_sequence(500_000), Some(*b"C\rS6\rO\r"));
        assert_eq!(s_code(800_000), Some(7));
        assert_eq!(s_code(750_000), None);
        assert_eq!(s_code(83_300), None);
        assert_eq!(s_code(0), None);
        assert!(bitrate_list().starts_with("10000, 20000") && bitrate_list().ends_with("1000000"));
    }

    #[test]
    fn the_assembler_splits_a_stream_and_counts_what_fails() {
        let stream = b"C\rS8\rO\r\rt1801AA\rt1802AA\rT123456780\rz\r\nt7FF0\r";
        let (out, counts) = lines(stream);
        assert_eq!(
            out,
            [
                Ok(Line::Control(b'C')),
                Ok(Line::Control(b'S')),
                Ok(Line::Control(b'O')),
                Ok(Line::Ack),
                Ok(Line::Frame(frame(0x180, &[0xAA]))),
                Err(LineError::Length {
                    dlc: 2,
                    expected: 9,
                    got: 7
                }),
                Err(LineError::Extended(0x1234_5678)),
                Ok(Line::Queued),
                Ok(Line::Frame(frame(0x7FF, &[]))),
            ]
        );
        assert_eq!(
            counts,
            LineCounts {
                lines: 9,
                malformed: 1,
                refused: 1,
                overflows: 0
            }
        );
    }

    #[test]
    fn an_overlong_line_is_one_overflow_and_the_next_line_is_fine() {
        let mut stream = vec![b't'; 100];
        stream.extend_from_slice(b"\rt1000\r");
        let (out, counts) = lines(&stream);
        assert_eq!(
            out,
            [Err(LineError::Overflow), Ok(Line::Frame(frame(0x100, &[])))]
        );
        assert_eq!(counts.overflows, 1);
        assert_eq!(counts.malformed, 0);
    }

    #[test]
    fn a_bell_cuts_a_partial_line_and_counts_it() {
        let (out, counts) = lines(b"t18\x07t1000\r");
        assert_eq!(out, [Ok(Line::Bell), Ok(Line::Frame(frame(0x100, &[])))]);
        assert_eq!(counts.malformed, 1);
    }

    #[test]
    fn bytes_buffer_keeps_order_across_compaction() {
        let mut b = Bytes::new(8);
        assert!(b.append(b"abcdef"));
        b.consume(4);
        assert!(b.append(b"ghijkl"));
        assert_eq!(b.pending(), b"efghijkl");
        assert!(!b.append(b"m"));
        b.consume(8);
        assert!(b.pending().is_empty());
    }

    #[test]
    fn opening_a_missing_device_or_a_non_tty_names_it() {
        let e = SlcanBus::open(Path::new("/nonexistent/ttyACM9"), DEFAULT_BITRATE).unwrap_err();
        assert!(matches!(e, SlcanOpenError::NotFound(_)), "{e}");
        assert!(
            e.to_string()
                .contains("/nonexistent/ttyACM9: no such device"),
            "{e}"
        );
        let e = SlcanBus::open(Path::new("/dev/null"), DEFAULT_BITRATE).unwrap_err();
        assert_eq!(e.to_string(), "/dev/null: not a serial port (not a tty)");
        let dir = std::env::temp_dir();
        let e = SlcanBus::open(&dir, DEFAULT_BITRATE).unwrap_err();
        assert!(matches!(e, SlcanOpenError::NotATty(_)), "{e}");
        let e = SlcanBus::open(Path::new("/dev/null"), 12_345).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("/dev/null: SLCAN has no bitrate code for 12345 bit/s"),
            "{e}"
        );
    }
}
