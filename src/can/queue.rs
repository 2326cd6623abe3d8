//! A fixed-capacity FIFO of timestamped frames, and the simplest bus built on it.
//!
//! [`FrameQueue`] is what simulated buses keep their in-flight frames in: its storage is
//! allocated once, at construction, so pushing and popping in the control step never
//! allocates; a push into a full queue is refused and counted (a real CAN controller's
//! mailbox overflows the same way, and the controller wants to know how often).
//!
//! Each entry carries the time at which it becomes visible to the receiver. A CAN bus
//! serialises frames, so arrival times are pushed in non-decreasing order and the queue only
//! ever needs to look at its head. A simulated link that delays some senders' frames (the
//! fault injection of `sim::faults`) uses [`FrameQueue::insert`] instead, which keeps the
//! entries sorted by arrival time, so the head is still the first to arrive.

use super::{Bus, BusError, Frame};
use thiserror::Error;

/// Why a queue or bus could not be built.
#[derive(Debug, Clone, Copy, Error, PartialEq, Eq)]
pub enum QueueError {
    /// A queue must hold at least one frame.
    #[error("a frame queue needs a capacity of at least 1 frame")]
    ZeroCapacity,
}

/// A ring buffer of `(arrival_ns, frame)` with a capacity fixed at construction.
#[derive(Debug, Clone)]
pub struct FrameQueue {
    slots: Box<[(u64, Frame)]>,
    head: usize,
    len: usize,
    overflows: u64,
}

impl FrameQueue {
    /// An empty queue holding at most `capacity` frames.
    pub fn new(capacity: usize) -> Result<Self, QueueError> {
        if capacity == 0 {
            return Err(QueueError::ZeroCapacity);
        }
        Ok(Self {
            slots: vec![(0, Frame::default()); capacity].into_boxed_slice(),
            head: 0,
            len: 0,
            overflows: 0,
        })
    }

    /// Appends a frame that becomes visible at `arrival_ns`. Returns false, and counts an
    /// overflow, when the queue is full (the frame is dropped).
    pub fn push(&mut self, arrival_ns: u64, frame: Frame) -> bool {
        if self.len == self.slots.len() {
            self.overflows += 1;
            return false;
        }
        let tail = (self.head + self.len) % self.slots.len();
        self.slots[tail] = (arrival_ns, frame);
        self.len += 1;
        true
    }

    /// Inserts a frame that becomes visible at `arrival_ns` after every entry that arrives no
    /// later (entries stay sorted by arrival, equal times in insertion order). Returns false,
    /// and counts an overflow, when the queue is full. Costs a shift of the entries that
    /// arrive later; appending in arrival order costs what [`FrameQueue::push`] does.
    pub fn insert(&mut self, arrival_ns: u64, frame: Frame) -> bool {
        if self.len == self.slots.len() {
            self.overflows += 1;
            return false;
        }
        let cap = self.slots.len();
        let mut at = self.len;
        while at > 0 && self.slots[(self.head + at - 1) % cap].0 > arrival_ns {
            self.slots[(self.head + at) % cap] = self.slots[(self.head + at - 1) % cap];
            at -= 1;
        }
        self.slots[(self.head + at) % cap] = (arrival_ns, frame);
        self.len += 1;
        true
    }

    /// Removes and returns the oldest entry, whatever its arrival time.
    pub fn pop(&mut self) -> Option<(u64, Frame)> {
        let entry = self.peek()?;
        self.head = (self.head + 1) % self.slots.len();
        self.len -= 1;
        Some(entry)
    }

    /// Removes and returns the oldest frame if it has arrived by `now_ns`.
    pub fn pop_ready(&mut self, now_ns: u64) -> Option<Frame> {
        match self.peek() {
            Some((at, _)) if at <= now_ns => self.pop().map(|(_, f)| f),
            _ => None,
        }
    }

    /// The oldest entry, left in the queue.
    pub fn peek(&self) -> Option<(u64, Frame)> {
        (self.len > 0).then(|| self.slots[self.head])
    }

    /// Entries in the queue.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when the queue holds nothing.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Most entries the queue can hold.
    pub fn capacity(&self) -> usize {
        self.slots.len()
    }

    /// Pushes refused because the queue was full, since construction.
    pub fn overflows(&self) -> u64 {
        self.overflows
    }

    /// Drops every entry (the overflow count is kept).
    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }
}

/// A bus that hands every sent frame back to its own receiver after a fixed latency.
///
/// The smallest useful [`Bus`]: for testing code written against the trait, and as an example
/// of building a simulated bus on [`FrameQueue`]. A full queue makes `send` fail with
/// [`BusError::TxFull`]; after [`LoopbackBus::close`] both methods fail with
/// [`BusError::Closed`].
#[derive(Debug, Clone)]
pub struct LoopbackBus {
    queue: FrameQueue,
    latency_ns: u64,
    closed: bool,
}

impl LoopbackBus {
    /// A loopback bus holding at most `capacity` frames in flight, each delivered
    /// `latency_ns` after it was sent.
    pub fn new(capacity: usize, latency_ns: u64) -> Result<Self, QueueError> {
        Ok(Self {
            queue: FrameQueue::new(capacity)?,
            latency_ns,
            closed: false,
        })
    }

    /// Closes the bus: frames in flight are lost and every later call fails.
    pub fn close(&mut self) {
        self.closed = true;
        self.queue.clear();
    }

    /// The frames in flight.
    pub fn queue(&self) -> &FrameQueue {
        &self.queue
    }
}

impl Bus for LoopbackBus {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        if self.closed {
            return Err(BusError::Closed);
        }
        let mut n = 0;
        while n < out.len() {
            match self.queue.pop_ready(now_ns) {
                Some(frame) => out[n] = frame,
                None => break,
            }
            n += 1;
        }
        Ok(n)
    }

    fn send(&mut self, now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        if self.closed {
            return Err(BusError::Closed);
        }
        let arrival = now_ns.saturating_add(self.latency_ns);
        if self.queue.push(arrival, *frame) {
            Ok(())
        } else {
            Err(BusError::TxFull)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u16) -> Frame {
        Frame::new(id, &[id as u8]).unwrap()
    }

    #[test]
    fn zero_capacity_is_refused() {
        assert_eq!(FrameQueue::new(0).unwrap_err(), QueueError::ZeroCapacity);
        assert!(LoopbackBus::new(0, 0).is_err());
    }

    #[test]
    fn queue_is_fifo_and_counts_overflows() {
        let mut q = FrameQueue::new(3).unwrap();
        assert!(q.push(0, frame(1)) && q.push(0, frame(2)) && q.push(0, frame(3)));
        assert!(!q.push(0, frame(4)));
        assert!(!q.push(0, frame(5)));
        assert_eq!((q.len(), q.capacity(), q.overflows()), (3, 3, 2));
        assert_eq!(q.pop().map(|(_, f)| f.can_id()), Some(1));
        // The ring wraps: the freed slot takes the next frame.
        assert!(q.push(0, frame(6)));
        let ids: Vec<u16> = std::iter::from_fn(|| q.pop())
            .map(|(_, f)| f.can_id())
            .collect();
        assert_eq!(ids, [2, 3, 6]);
        assert!(q.is_empty() && q.pop().is_none());
    }

    #[test]
    fn pop_ready_waits_for_the_arrival_time() {
        let mut q = FrameQueue::new(4).unwrap();
        q.push(100, frame(1));
        q.push(250, frame(2));
        assert!(q.pop_ready(99).is_none());
        assert_eq!(q.pop_ready(100).map(|f| f.can_id()), Some(1));
        assert!(q.pop_ready(249).is_none());
        assert_eq!(q.peek().map(|(t, _)| t), Some(250));
        assert_eq!(q.pop_ready(1000).map(|f| f.can_id()), Some(2));
    }

    #[test]
    fn insert_keeps_arrival_order_across_the_wrap_and_counts_overflows() {
        let mut q = FrameQueue::new(4).unwrap();
        // Move the head so that the ring wraps.
        q.push(0, frame(9));
        q.push(0, frame(9));
        q.pop();
        q.pop();
        assert!(q.insert(300, frame(1)) && q.insert(100, frame(2)));
        assert!(q.insert(300, frame(3)) && q.insert(200, frame(4)));
        assert!(!q.insert(50, frame(5)));
        assert_eq!(q.overflows(), 1);
        let order: Vec<(u64, u16)> = std::iter::from_fn(|| q.pop())
            .map(|(t, f)| (t, f.can_id()))
            .collect();
        // Sorted by arrival; the two frames of 300 ns in the order they were inserted.
        assert_eq!(order, [(100, 2), (200, 4), (300, 1), (300, 3)]);
    }

    #[test]
    fn loopback_delivers_after_latency_and_respects_out_len() {
        let mut bus = LoopbackBus::new(8, 500).unwrap();
        for id in 1..=3 {
            bus.send(1000, &frame(id)).unwrap();
        }
        let mut out = [frame(0); 2];
        assert_eq!(bus.receive(1499, &mut out), Ok(0));
        assert_eq!(bus.receive(1500, &mut out), Ok(2));
        assert_eq!([out[0].can_id(), out[1].can_id()], [1, 2]);
        assert_eq!(bus.receive(1500, &mut out), Ok(1));
        assert_eq!(out[0].can_id(), 3);
        assert_eq!(bus.receive(1500, &mut []), Ok(0));
    }

    #[test]
    fn loopback_reports_full_and_closed() {
        let mut bus = LoopbackBus::new(1, 0).unwrap();
        bus.send(0, &frame(1)).unwrap();
        assert_eq!(bus.send(0, &frame(2)), Err(BusError::TxFull));
        assert_eq!(bus.queue().overflows(), 1);
        bus.close();
        assert_eq!(bus.send(0, &frame(3)), Err(BusError::Closed));
        assert_eq!(bus.receive(0, &mut [frame(0)]), Err(BusError::Closed));
    }
}
