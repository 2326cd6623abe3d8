//! Realtime support for `run --clock wall` (Linux): absolute periodic deadlines on
//! `CLOCK_MONOTONIC`, memory locking and `SCHED_FIFO` (`--rt`), CPU affinity, and the loop's
//! timing statistics.
//!
//! The loop sleeps with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` until deadline
//! k = start + k·period: absolute and accumulating, so a late tick does not shift the ones
//! after it (a relative sleep would drift by every tick's compute time and wake-up latency).
//! Per tick it records the wake-up latency (woken − deadline), the compute time (tick, learning
//! and logging) and overruns (finishing after the next deadline) into fixed histograms
//! allocated before the loop; [`Histogram::record`] does not allocate.

use std::time::Duration;

/// Monotonic time, ns.
pub fn now_ns() -> u64 {
    match nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC) {
        Ok(ts) => ts.tv_sec() as u64 * 1_000_000_000 + ts.tv_nsec() as u64,
        Err(_) => 0,
    }
}

/// Sleeps until monotonic time `t_ns` (returns at once if it has passed); resumes after
/// signals.
pub fn sleep_until(t_ns: u64) {
    let ts = nix::sys::time::TimeSpec::from_duration(Duration::from_nanos(t_ns));
    loop {
        match nix::time::clock_nanosleep(
            nix::time::ClockId::CLOCK_MONOTONIC,
            nix::time::ClockNanosleepFlags::TIMER_ABSTIME,
            &ts,
        ) {
            Err(nix::errno::Errno::EINTR) => continue,
            _ => return,
        }
    }
}

/// Sleeps until `spin_ns` before `t_ns`, then polls the clock until `t_ns`: the timer's
/// wake-up latency (tens of µs on a virtual machine) is spent before the deadline instead of
/// after it, at the price of a busy core for `spin_ns` per period (`run --rt`).
pub fn wait_until(t_ns: u64, spin_ns: u64) {
    if spin_ns > 0 {
        sleep_until(t_ns.saturating_sub(spin_ns));
        while now_ns() < t_ns {
            std::hint::spin_loop();
        }
    } else {
        sleep_until(t_ns);
    }
}

/// Waits until one of `fds` is readable (or has hung up) or monotonic time `t_ns` has come,
/// whichever is first (`ppoll`: ns resolution; returns at once when `t_ns` has passed; a
/// signal or an error returns early, and the caller looks at the clock again). At most
/// [`MAX_WAIT_FDS`] descriptors are watched.
pub fn wait_readable(fds: &[std::os::fd::RawFd], t_ns: u64) {
    let now = now_ns();
    if t_ns <= now {
        return;
    }
    let left = t_ns - now;
    let mut polls = [libc::pollfd {
        fd: -1,
        events: 0,
        revents: 0,
    }; MAX_WAIT_FDS];
    let n = fds.len().min(MAX_WAIT_FDS);
    for (p, &fd) in polls.iter_mut().zip(&fds[..n]) {
        p.fd = fd;
        p.events = libc::POLLIN;
    }
    let ts = libc::timespec {
        tv_sec: (left / 1_000_000_000) as libc::time_t,
        tv_nsec: (left % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `polls[..n]` are initialised pollfd entries that live across the call, `ts` a
    // valid timespec, and a null signal mask leaves the thread's mask as it is.
    unsafe {
        libc::ppoll(polls.as_mut_ptr(), n as libc::nfds_t, &ts, std::ptr::null());
    }
}

/// Most descriptors [`wait_readable`] watches.
pub const MAX_WAIT_FDS: usize = 8;

/// What `--rt` obtained; each refusal is a warning for the operator.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtSetup {
    /// Warnings (permission refused, fallbacks taken).
    pub warnings: Vec<String>,
    /// SCHED_FIFO was granted.
    pub fifo: bool,
    /// Memory is locked.
    pub locked: bool,
}

/// Asks for realtime scheduling: `mlockall` (no page faults in the loop) and `SCHED_FIFO` at
/// `priority`; when refused (no CAP_SYS_NICE / RLIMIT_RTPRIO), falls back to the smallest
/// timer slack, with a warning.
pub fn enter_realtime(priority: i32) -> RtSetup {
    use nix::sys::mman::{mlockall, MlockAllFlags};
    let mut out = RtSetup::default();
    match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
        Ok(()) => out.locked = true,
        Err(e) => out.warnings.push(format!(
            "--rt: mlockall refused ({e}); page faults may delay ticks (raise RLIMIT_MEMLOCK)"
        )),
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler reads `param` only; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        out.fifo = true;
    } else {
        let e = std::io::Error::last_os_error();
        // SAFETY: PR_SET_TIMERSLACK takes an integer argument and touches no memory.
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
        out.warnings.push(format!(
            "--rt: SCHED_FIFO refused ({e}); running with normal scheduling and a 1 ns timer slack \
             (grant CAP_SYS_NICE or an rtprio limit, see docs/field.md)"
        ));
    }
    out
}

/// Pins the calling thread to CPU `cpu`.
pub fn pin_to_cpu(cpu: usize) -> Result<(), PinError> {
    use nix::sched::{sched_setaffinity, CpuSet};
    let mut set = CpuSet::new();
    set.set(cpu)
        .map_err(|source| PinError::NoSuchCpu { cpu, source })?;
    sched_setaffinity(nix::unistd::Pid::from_raw(0), &set)
        .map_err(|source| PinError::Affinity { cpu, source })
}

/// Why the loop's thread could not be pinned to a CPU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PinError {
    /// The CPU is not one of this machine's.
    #[error("--cpu {cpu}: not a CPU of this machine ({source})")]
    NoSuchCpu {
        /// The CPU asked for.
        cpu: usize,
        /// What the system said.
        #[source]
        source: nix::errno::Errno,
    },
    /// The system refused the affinity.
    #[error("--cpu {cpu}: cannot pin the loop ({source})")]
    Affinity {
        /// The CPU asked for.
        cpu: usize,
        /// What the system said.
        #[source]
        source: nix::errno::Errno,
    },
}

/// A histogram of durations in 1 µs bins up to `max_us`, with an overflow bin and the exact
/// maximum. Records without allocating.
#[derive(Debug, Clone)]
pub struct Histogram {
    bins: Vec<u32>,
    count: u64,
    max_ns: u64,
}

impl Histogram {
    /// Bins of 1 µs up to `max_us` (longer durations go to the overflow bin).
    pub fn new(max_us: usize) -> Self {
        Self {
            bins: vec![0; max_us + 1],
            count: 0,
            max_ns: 0,
        }
    }

    /// Records one duration.
    pub fn record(&mut self, ns: u64) {
        let last = self.bins.len() - 1;
        let i = ((ns / 1000) as usize).min(last);
        self.bins[i] = self.bins[i].saturating_add(1);
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// Durations recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The longest, ns.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The `p`-quantile (0..=1), µs: the upper edge of the bin it falls in (the maximum if it
    /// falls in the overflow bin); 0 when empty.
    pub fn quantile_us(&self, p: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((p.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += u64::from(n);
            if seen >= rank {
                return if i == self.bins.len() - 1 {
                    self.max_ns as f64 / 1000.0
                } else {
                    (i + 1) as f64
                };
            }
        }
        self.max_ns as f64 / 1000.0
    }

    /// p50, p99 and the maximum, µs.
    pub fn p50_p99_max_us(&self) -> [f64; 3] {
        [
            self.quantile_us(0.5),
            self.quantile_us(0.99),
            self.max_ns as f64 / 1000.0,
        ]
    }

    /// Empties it.
    pub fn clear(&mut self) {
        self.bins.iter_mut().for_each(|b| *b = 0);
        self.count = 0;
        self.max_ns = 0;
    }
}

/// The loop's timing: wake-up latency, compute time (split into the time inside the bus and
/// the rest, the controller's) and overruns.
#[derive(Debug, Clone)]
pub struct Timing {
    /// Woken − deadline.
    pub wake: Histogram,
    /// Woken → done (tick, learning, logging).
    pub compute: Histogram,
    /// The part of `compute` spent inside the bus's receive and send: the system calls of a
    /// field bus, or the simulated nodes and plant behind `sim:` (which in the field run on
    /// the node controllers, not on the main controller).
    pub bus: Histogram,
    /// `compute` − `bus`: the controller's own work (primitives, coupling, low level, safety,
    /// codec, learning, logging).
    pub control: Histogram,
    /// Ticks that finished after the next deadline.
    pub overruns: u64,
    /// The longest overrun past the next deadline, ns.
    pub longest_overrun_ns: u64,
}

impl Timing {
    /// Empty statistics (histograms up to 10 ms).
    pub fn new() -> Self {
        Self {
            wake: Histogram::new(10_000),
            compute: Histogram::new(10_000),
            bus: Histogram::new(10_000),
            control: Histogram::new(10_000),
            overruns: 0,
            longest_overrun_ns: 0,
        }
    }

    /// Records one tick: its deadline, when it woke and when it was done, of which `bus_ns`
    /// inside the bus, for `period_ns`.
    pub fn record(
        &mut self,
        deadline_ns: u64,
        woke_ns: u64,
        done_ns: u64,
        bus_ns: u64,
        period_ns: u64,
    ) {
        let compute = done_ns.saturating_sub(woke_ns);
        self.wake.record(woke_ns.saturating_sub(deadline_ns));
        self.compute.record(compute);
        self.bus.record(bus_ns.min(compute));
        self.control.record(compute.saturating_sub(bus_ns));
        let next = deadline_ns + period_ns;
        if done_ns > next {
            self.overruns += 1;
            self.longest_overrun_ns = self.longest_overrun_ns.max(done_ns - next);
        }
    }

    /// Empties it.
    pub fn clear(&mut self) {
        self.wake.clear();
        self.compute.clear();
        self.bus.clear();
        self.control.clear();
        self.overruns = 0;
        self.longest_overrun_ns = 0;
    }

    /// One line for the end-of-run summary.
    pub fn summary(&self) -> String {
        let q = |h: &Histogram| {
            let [p50, p99, max] = h.p50_p99_max_us();
            format!("p50 {p50:.0} µs, p99 {p99:.0} µs, max {max:.0} µs")
        };
        format!(
            "timing: {} ticks; wake-up latency {}; compute {} (controller {}; inside the bus {}); {} overruns (longest {:.0} µs past the next deadline)",
            self.wake.count(),
            q(&self.wake),
            q(&self.compute),
            q(&self.control),
            q(&self.bus),
            self.overruns,
            self.longest_overrun_ns as f64 / 1000.0
        )
    }
}

impl Default for Timing {
    fn default() -> Self {
        Self::new()
    }
}

/// The process's peak resident set, KiB, for end-of-run summaries (a long run whose peak keeps
/// growing is leaking; `make soak` checks it stays flat): `VmHWM` of `/proc/self/status`. Not
/// `getrusage`, whose maximum carries over the parent's resident set from before `exec` (a
/// test harness's tens of MiB).
pub fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_come_from_the_bins_and_the_maximum_is_exact() {
        let mut h = Histogram::new(100);
        for us in 1..=100u64 {
            h.record(us * 1000 - 500);
        }
        assert_eq!(h.count(), 100);
        assert_eq!(h.quantile_us(0.5), 50.0);
        assert_eq!(h.quantile_us(0.99), 99.0);
        h.record(5_000_000);
        assert_eq!(h.max_ns(), 5_000_000);
        assert_eq!(
            h.quantile_us(1.0),
            5000.0,
            "overflow bin reports the maximum"
        );
        h.clear();
        assert_eq!(h.quantile_us(0.5), 0.0);
    }

    #[test]
    fn overruns_count_ticks_that_end_after_the_next_deadline() {
        let mut t = Timing::new();
        t.record(0, 50_000, 300_000, 100_000, 1_000_000);
        t.record(1_000_000, 1_010_000, 2_400_000, 0, 1_000_000);
        assert_eq!(t.overruns, 1);
        assert_eq!(t.longest_overrun_ns, 400_000);
        assert_eq!(t.wake.max_ns(), 50_000);
        // The first tick: 250 µs of compute, 100 µs of it inside the bus.
        assert_eq!(
            (t.bus.max_ns(), t.control.quantile_us(0.5)),
            (100_000, 151.0)
        );
        assert_eq!(t.control.max_ns(), 1_390_000);
    }

    #[test]
    fn sleeping_until_an_absolute_deadline_does_not_return_early() {
        let t0 = now_ns();
        sleep_until(t0 + 2_000_000);
        assert!(now_ns() >= t0 + 2_000_000);
        sleep_until(t0); // in the past: returns at once
        let t1 = now_ns();
        wait_until(t1 + 1_000_000, 200_000);
        assert!(now_ns() >= t1 + 1_000_000);
    }
}
