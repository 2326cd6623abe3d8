//! Valgrind client requests for callgrind (valgrind/callgrind.h), so that a benchmark run
//! under `valgrind --tool=callgrind` can count the instructions of each control tick on its
//! own. Outside valgrind each request is a few register rotations that change nothing (the
//! documented "special instruction preamble"), so the same binary runs natively.
//!
//! On AArch64 (valgrind is x86-only here) the same two requests are marker instructions for
//! the QEMU plugin benches/qemu/insn_count.c: `HINT #101` toggles collection, `HINT #102`
//! writes the count since the last dump to the plugin's file. Both are NOPs on any AArch64
//! CPU (unallocated hint space). The plugin cannot read the label, so [`dump_stats_at`]
//! keeps it here, in order, for [`take_labels`].

/// `VG_USERREQ__RUNNING_ON_VALGRIND` (valgrind.h).
const RUNNING_ON_VALGRIND: u64 = 0x1001;
/// `VG_USERREQ_TOOL_BASE('C', 'T')`: callgrind's first request, `DUMP_STATS_AT` is base + 3.
const CALLGRIND_BASE: u64 = (b'C' as u64) << 24 | (b'T' as u64) << 16;
const TOGGLE_COLLECT: u64 = CALLGRIND_BASE + 2;
const DUMP_STATS_AT: u64 = CALLGRIND_BASE + 3;

/// One client request; returns `default` when not running under valgrind.
#[cfg(target_arch = "x86_64")]
fn request(default: u64, args: [u64; 6]) -> u64 {
    let mut result = default;
    // SAFETY: valgrind's amd64 client-request sequence: rdi is rotated by 3 + 13 + 61 + 51 =
    // 128 bits (back to its value), `xchg rbx, rbx` is a no-op; natively nothing changes
    // but the flags. Under valgrind, rdx receives the answer to the request at [rax].
    unsafe {
        std::arch::asm!(
            "rol rdi, 3",
            "rol rdi, 13",
            "rol rdi, 61",
            "rol rdi, 51",
            "xchg rbx, rbx",
            inout("rdx") result,
            in("rax") args.as_ptr(),
            inout("rdi") 0u64 => _,
        );
    }
    result
}

#[cfg(not(target_arch = "x86_64"))]
fn request(default: u64, _args: [u64; 6]) -> u64 {
    default
}

thread_local! {
    /// The labels of the dumps so far (AArch64: the plugin writes only the counts).
    static LABELS: std::cell::RefCell<Vec<String>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The labels of the dumps since the last call, in order.
pub fn take_labels() -> Vec<String> {
    LABELS.with(|l| std::mem::take(&mut *l.borrow_mut()))
}

/// Whether the program runs under valgrind.
pub fn running_on_valgrind() -> bool {
    request(0, [RUNNING_ON_VALGRIND, 0, 0, 0, 0, 0]) != 0
}

/// Switches callgrind's collection of events on or off (start it with `--collect-atstart=no`).
pub fn toggle_collect() {
    request(0, [TOGGLE_COLLECT, 0, 0, 0, 0, 0]);
    #[cfg(target_arch = "aarch64")]
    // SAFETY: HINT #101 executes as a NOP (unallocated hint space); the plugin counts around it.
    unsafe {
        std::arch::asm!("hint #101", options(nostack, preserves_flags));
    }
}

/// Writes the events collected since the last dump, described by `reason` (NUL-terminated),
/// and zeroes them.
pub fn dump_stats_at(reason: &std::ffi::CStr) {
    request(0, [DUMP_STATS_AT, reason.as_ptr() as u64, 0, 0, 0, 0]);
    #[cfg(target_arch = "aarch64")]
    {
        // SAFETY: HINT #102 executes as a NOP (unallocated hint space); the plugin writes the
        // count since the last dump when it executes.
        unsafe {
            std::arch::asm!("hint #102", options(nostack, preserves_flags));
        }
        LABELS.with(|l| l.borrow_mut().push(reason.to_string_lossy().into_owned()));
    }
}
