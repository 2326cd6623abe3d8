//! What the loop knows about the bus besides its frames: a simulation's ground truth and
//! protocol; on a field bus, nothing but the bus's own counts. The controller itself never
//! asks: only the logger and the summary do.

use crate::can::field::FieldBus;
use crate::can::split::{SplitBus, MAX_BUSES};
use crate::can::Bus;
use crate::control::tap::{Tap, Tapped};
use crate::drive::{DriveBus, DriveFault};
use crate::sim::bus::{Plant, SimBus, Truth};
use crate::sim::drives::DriveEmulator;
use crate::sim::pilot::CycleSpec;

/// A bus, and what it can tell about the world behind it.
pub trait World: Bus {
    /// Ground truth at the last tick (a simulation), else `None`.
    fn ground_truth(&self) -> Option<Truth>;
    /// The protocol's cycles (the summary marks pattern changes); empty on a field bus.
    fn cycle_specs(&self) -> &[CycleSpec];
    /// The bus's counts, for the summary.
    fn link(&self) -> Option<String>;
    /// Whether a real pilot is behind the bus (a field bus): a latched safe state is held and
    /// then ends the run.
    fn is_field(&self) -> bool {
        self.ground_truth().is_none()
    }
    /// Called before each controller tick: a drive layer reads its drives here and returns a
    /// drive's fault the first time it sees it (joint, fault), for the supervisor. Buses of
    /// the node protocol do nothing.
    fn prepare(&mut self, _now_ns: u64) -> Option<(usize, DriveFault)> {
        None
    }
    /// The end of a run, after the zero command: a drive layer stops its drives (exit motor
    /// mode, disable voltage). Buses of the node protocol do nothing.
    fn shutdown(&mut self, _now_ns: u64) {}
    /// For `--log-can`: asks the bus to record the frames on its own wire (a drive layer's
    /// drive frames) instead of the controller's node frames; true when it will.
    fn log_wire(&mut self) -> bool {
        false
    }
    /// Hands every wire frame recorded since the last call to `f` (see [`World::log_wire`]).
    fn drain_wire(&mut self, _f: &mut dyn FnMut(&Tapped)) {}
}

impl<W: World> World for DriveBus<W> {
    fn ground_truth(&self) -> Option<Truth> {
        self.inner().ground_truth()
    }
    fn cycle_specs(&self) -> &[CycleSpec] {
        self.inner().cycle_specs()
    }
    fn link(&self) -> Option<String> {
        let c = self.counts();
        let drives = format!(
            "drives ({}): {} replies, {} bad, {} unclaimed frames, {} tx errors, {} rx errors, {} logged frames dropped",
            self.kind().name(),
            c.replies,
            c.bad,
            c.unclaimed,
            c.tx_errors,
            c.rx_errors,
            c.wire_dropped
        );
        Some(match self.inner().link() {
            Some(l) => format!("{drives}; {l}"),
            None => drives,
        })
    }
    fn is_field(&self) -> bool {
        self.inner().is_field()
    }
    fn prepare(&mut self, now_ns: u64) -> Option<(usize, DriveFault)> {
        DriveBus::prepare(self, now_ns)
    }
    fn shutdown(&mut self, now_ns: u64) {
        DriveBus::shutdown(self, now_ns)
    }
    fn log_wire(&mut self) -> bool {
        DriveBus::log_wire(self);
        true
    }
    fn drain_wire(&mut self, f: &mut dyn FnMut(&Tapped)) {
        DriveBus::drain_wire(self, f)
    }
}

/// A bus of our nodes that records its own wire (`--log-can` on one bus per group of joints:
/// each group's frames on its own channel, [`SplitWorld::drain_wire`]); copies nothing until
/// [`World::log_wire`].
impl<W: World> World for Tap<W> {
    fn ground_truth(&self) -> Option<Truth> {
        self.inner().ground_truth()
    }
    fn cycle_specs(&self) -> &[CycleSpec] {
        self.inner().cycle_specs()
    }
    fn link(&self) -> Option<String> {
        self.inner().link()
    }
    fn is_field(&self) -> bool {
        self.inner().is_field()
    }
    fn prepare(&mut self, now_ns: u64) -> Option<(usize, DriveFault)> {
        self.inner_mut().prepare(now_ns)
    }
    fn shutdown(&mut self, now_ns: u64) {
        self.inner_mut().shutdown(now_ns)
    }
    fn log_wire(&mut self) -> bool {
        self.enable();
        true
    }
    fn drain_wire(&mut self, f: &mut dyn FnMut(&Tapped)) {
        self.drain(|t| f(t))
    }
}

impl<P: Plant> World for SimBus<P> {
    fn ground_truth(&self) -> Option<Truth> {
        Some(*self.truth())
    }
    fn cycle_specs(&self) -> &[CycleSpec] {
        &self.pilot().protocol().cycles
    }
    fn link(&self) -> Option<String> {
        self.fault_report()
    }
}

impl World for FieldBus {
    fn ground_truth(&self) -> Option<Truth> {
        None
    }
    fn cycle_specs(&self) -> &[CycleSpec] {
        &[]
    }
    fn link(&self) -> Option<String> {
        Some(self.report())
    }
    /// Our node protocol on a field bus: the adapter's bus-off, reported once, is a fault of
    /// the bus (as a drive layer's `DriveFault::BusOff`), latched in the tick that reads it
    /// instead of the nodes' watchdog a `state_timeout_s` later.
    fn prepare(&mut self, _now_ns: u64) -> Option<(usize, DriveFault)> {
        self.take_bus_off().then_some((0, DriveFault::BusOff))
    }
}

impl<W: World> World for DriveEmulator<W> {
    fn ground_truth(&self) -> Option<Truth> {
        self.nodes().ground_truth()
    }
    fn cycle_specs(&self) -> &[CycleSpec] {
        self.nodes().cycle_specs()
    }
    fn link(&self) -> Option<String> {
        self.nodes().link()
    }
    fn is_field(&self) -> bool {
        self.nodes().is_field()
    }
}

/// Several buses, one per group of joints: the inner worlds' drive faults reach the
/// supervisor (one per tick; a second bus's fault in the same tick follows at the next), every
/// bus is shut down, and the link line names each bus.
pub struct SplitWorld<W: World> {
    split: SplitBus<W>,
    /// Faults seen in a tick after the one returned, for the next ticks.
    later: [Option<(usize, DriveFault)>; MAX_BUSES],
}

impl<W: World> SplitWorld<W> {
    /// The world of `split`.
    pub fn new(split: SplitBus<W>) -> Self {
        Self {
            split,
            later: [None; MAX_BUSES],
        }
    }

    /// The buses.
    pub fn split(&self) -> &SplitBus<W> {
        &self.split
    }

    /// Mutable access to the buses.
    pub fn split_mut(&mut self) -> &mut SplitBus<W> {
        &mut self.split
    }
}

impl<W: World> Bus for SplitWorld<W> {
    fn receive(
        &mut self,
        now_ns: u64,
        out: &mut [crate::can::Frame],
    ) -> Result<usize, crate::can::BusError> {
        self.split.receive(now_ns, out)
    }
    fn send(&mut self, now_ns: u64, frame: &crate::can::Frame) -> Result<(), crate::can::BusError> {
        self.split.send(now_ns, frame)
    }
    fn reference(&mut self, now_ns: u64, joint: usize, reference: &crate::can::DriveReference) {
        self.split.reference(now_ns, joint, reference);
    }
}

impl<W: World> World for SplitWorld<W> {
    fn ground_truth(&self) -> Option<Truth> {
        self.split
            .buses()
            .next()
            .and_then(|(_, b)| b.ground_truth())
    }
    fn cycle_specs(&self) -> &[CycleSpec] {
        self.split
            .buses()
            .next()
            .map_or(&[], |(_, b)| b.cycle_specs())
    }
    fn link(&self) -> Option<String> {
        let parts: Vec<String> = self
            .split
            .buses()
            .enumerate()
            .map(|(k, (name, b))| {
                let c = self.split.counts(k);
                let own = format!(
                    "bus {name}: {} frames in, {} out, {} rx errors, {} tx errors",
                    c.rx_frames, c.tx_frames, c.rx_errors, c.tx_errors
                );
                match b.link() {
                    Some(l) => format!("{own}; {l}"),
                    None => own,
                }
            })
            .collect();
        Some(parts.join(" | "))
    }
    fn is_field(&self) -> bool {
        self.split.buses().next().is_none_or(|(_, b)| b.is_field())
    }
    fn prepare(&mut self, now_ns: u64) -> Option<(usize, DriveFault)> {
        // One machine behind the buses (simulated drives over `sim::split`'s ports) steps when
        // the first bus reads it: every bus's commands go to it first (`Bus::stage`).
        self.split.stage(now_ns);
        let mut first = self.later.iter_mut().find_map(Option::take);
        for (k, b) in self.split.buses_mut().enumerate() {
            if let Some(f) = b.prepare(now_ns) {
                match first {
                    None => first = Some(f),
                    Some(_) => self.later[k] = self.later[k].or(Some(f)),
                }
            }
        }
        first
    }
    fn shutdown(&mut self, now_ns: u64) {
        for b in self.split.buses_mut() {
            b.shutdown(now_ns);
        }
    }
    fn log_wire(&mut self) -> bool {
        let mut any = false;
        for b in self.split.buses_mut() {
            any |= b.log_wire();
        }
        any
    }
    /// Each bus's frames, marked with its index (a grouped session's `/can/<group>/frames`).
    fn drain_wire(&mut self, f: &mut dyn FnMut(&Tapped)) {
        for (k, b) in self.split.buses_mut().enumerate() {
            let bus = k as u8;
            b.drain_wire(&mut |t| f(&Tapped { bus, ..*t }));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::slcan::SlcanBus;
    use std::io::Write;

    /// Our node protocol on an SLCAN adapter: the adapter's bus-off state line reaches the
    /// runtime through `World::prepare` once, in the tick that reads it, as a drive layer's
    /// `DriveFault::BusOff` would.
    #[test]
    fn an_adapters_bus_off_is_a_fault_of_the_node_protocols_field_bus_once() {
        let (mut adapter, path) = crate::can::slcan::tests::pty();
        let bus = SlcanBus::open(&path, crate::can::slcan::DEFAULT_BITRATE).unwrap();
        let mut field = FieldBus::Slcan(Box::new(bus));
        let mut out = [crate::can::Frame::default(); 4];
        assert_eq!(field.receive(0, &mut out), Ok(0));
        assert_eq!(World::prepare(&mut field, 0), None);
        adapter.write_all(b"sb256256\r").unwrap();
        std::thread::sleep(std::time::Duration::from_millis(50));
        assert_eq!(
            field.receive(1_000_000, &mut out),
            Err(crate::can::BusError::BusOff)
        );
        assert_eq!(
            World::prepare(&mut field, 1_000_000),
            Some((0, DriveFault::BusOff))
        );
        assert_eq!(World::prepare(&mut field, 2_000_000), None);
    }
}
