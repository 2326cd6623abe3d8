//! A bus adapter that copies every frame received and sent into a fixed-capacity buffer, for
//! `run --log-can`. The controller sees the wrapped bus unchanged; the logger drains the copies
//! after each tick. Frames that do not fit are counted, never silently lost.

use crate::can::{Bus, BusError, Frame};

/// Most frames kept between two drains.
pub const TAP_CAPACITY: usize = 256;

/// A copied frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Tapped {
    /// Time, ns.
    pub t_ns: u64,
    /// Sent by the controller (else received).
    pub tx: bool,
    /// The frame.
    pub frame: Frame,
    /// The bus it was on, by index, with one bus per group of joints (0 with one bus).
    pub bus: u8,
}

/// Wraps a bus and copies its traffic; [`Tap::timed`] also measures the time spent inside it.
pub struct Tap<B: Bus> {
    inner: B,
    enabled: bool,
    buf: Vec<Tapped>,
    dropped: u64,
    timed: bool,
    bus_ns: u64,
}

impl<B: Bus> Tap<B> {
    /// A tap around `inner`; with `enabled` false it copies nothing.
    pub fn new(inner: B, enabled: bool) -> Self {
        Self {
            inner,
            enabled,
            buf: Vec::with_capacity(TAP_CAPACITY),
            dropped: 0,
            timed: false,
            bus_ns: 0,
        }
    }

    /// Also measures the monotonic time spent inside the wrapped bus's `receive` and `send`
    /// (two clock reads per call), for the wall-clock loop's timing.
    pub fn timed(mut self, timed: bool) -> Self {
        self.timed = timed;
        self
    }

    /// Starts copying (a tap made with `enabled` false).
    pub fn enable(&mut self) {
        self.enabled = true;
    }

    /// The time spent inside the wrapped bus since the last call, ns (0 unless timed).
    pub fn take_bus_ns(&mut self) -> u64 {
        std::mem::take(&mut self.bus_ns)
    }

    fn clock(&self) -> u64 {
        if self.timed {
            crate::rt::now_ns()
        } else {
            0
        }
    }

    /// The wrapped bus.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    /// Mutable access to the wrapped bus (the runtime's drive hooks).
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }

    /// Frames that did not fit in the buffer.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Hands every copied frame to `f` and empties the buffer (keeps its capacity).
    pub fn drain(&mut self, mut f: impl FnMut(&Tapped)) {
        self.buf.iter().for_each(&mut f);
        self.buf.clear();
    }

    fn keep(&mut self, t: Tapped) {
        if !self.enabled {
            return;
        }
        if self.buf.len() < self.buf.capacity() {
            self.buf.push(t);
        } else {
            self.dropped += 1;
        }
    }
}

impl<B: Bus> Bus for Tap<B> {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        let t0 = self.clock();
        let n = self.inner.receive(now_ns, out);
        self.bus_ns += self.clock() - t0;
        let n = n?;
        for f in &out[..n] {
            self.keep(Tapped {
                t_ns: now_ns,
                tx: false,
                frame: *f,
                bus: 0,
            });
        }
        Ok(n)
    }

    fn send(&mut self, now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        self.keep(Tapped {
            t_ns: now_ns,
            tx: true,
            frame: *frame,
            bus: 0,
        });
        let t0 = self.clock();
        let sent = self.inner.send(now_ns, frame);
        self.bus_ns += self.clock() - t0;
        sent
    }

    fn reference(&mut self, now_ns: u64, joint: usize, reference: &crate::can::DriveReference) {
        self.inner.reference(now_ns, joint, reference);
    }
}
