//! CRC-8/SAE-J1850 and AUTOSAR E2E profile 1, as every node frame uses them.
//!
//! # CRC-8/SAE-J1850
//! Polynomial x⁸ + x⁴ + x³ + x² + 1 (0x1D), not reflected. The standard parameter set
//! (init 0xFF, xorout 0xFF) has the check value `crc8_sae_j1850(b"123456789") = 0x4B`. The
//! table is computed at compile time, so the step does one lookup per byte.
//!
//! # Profile 1, data-ID mode "both"
//! With the CRC in byte 0 and the alive counter in the low nibble of byte 1 (the profile's
//! default offsets), the protected frame of `n` bytes has
//!
//! ```text
//! byte 0 = CRC8(register init 0x00, no final xor; [data_id_lo, data_id_hi, byte 1, …, byte n−1])
//! ```
//!
//! AUTOSAR writes this as chained `Crc_CalculateCRC8(…, start 0xFF, first call = FALSE)`
//! calls whose result is xored with 0xFF again: the two 0xFF xors cancel, so the effective
//! register starts at 0x00 and no xor is applied at the end. Because the data ID enters the
//! CRC but is never sent, a frame that a faulty node puts on the wrong identifier fails the
//! check (masquerading), without costing payload. The counter runs 0, 1, …, 14, 0: the value
//! 15 is reserved, and a frame carrying it fails the check.
//!
//! These are exactly the semantics of `e2e.p01.e2e_p01_protect` / `e2e_p01_check` of the
//! `autosar-e2e` Python package (version 1.0.0, `E2E_P01_DATAID_BOTH`, offset 0, length =
//! the whole frame); `tests/data/e2e_p01_vectors.csv` holds vectors made with it.
//!
//! # Receiver state
//! [`E2eChecker`] follows one message stream's counter. Its statuses are those of the
//! profile's `E2E_P01Check` except that it re-synchronises at once on a wrong sequence
//! (the profile waits for `SyncCounter` good frames first): the control loop wants the newest
//! valid sample and the count of how often the sequence broke, not a lock-out.
//!
//! # References
//! - AUTOSAR, Specification of SW-C End-to-End Communication Protection Library
//!   (AUTOSAR_SWS_E2ELibrary), profile 1.
//! - SAE J1850, Class B data communication network interface (the CRC-8 polynomial).

use thiserror::Error;

/// The CRC-8/SAE-J1850 generator polynomial (x⁸ implicit).
pub const CRC8_POLY: u8 = 0x1D;

/// Byte-wise lookup table of [`CRC8_POLY`], built at compile time.
pub const CRC8_TABLE: [u8; 256] = crc8_table();

/// Largest value of the profile 1 alive counter; 15 is reserved.
pub const MAX_COUNTER: u8 = 14;

/// Smallest frame profile 1 can protect: the CRC byte and the counter byte.
pub const MIN_LEN: usize = 2;

const fn crc8_table() -> [u8; 256] {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut r = i as u8;
        let mut bit = 0;
        while bit < 8 {
            r = if r & 0x80 != 0 {
                (r << 1) ^ CRC8_POLY
            } else {
                r << 1
            };
            bit += 1;
        }
        table[i] = r;
        i += 1;
    }
    table
}

/// Runs the CRC register `reg` over `bytes` (no initial or final xor).
pub fn crc8_update(reg: u8, bytes: &[u8]) -> u8 {
    bytes
        .iter()
        .fold(reg, |r, &b| CRC8_TABLE[usize::from(r ^ b)])
}

/// The standard CRC-8/SAE-J1850 (init 0xFF, xorout 0xFF) of `bytes`.
pub fn crc8_sae_j1850(bytes: &[u8]) -> u8 {
    crc8_update(0xFF, bytes) ^ 0xFF
}

/// Why a frame could not be protected, or a checker configured.
#[derive(Debug, Clone, Copy, Error, PartialEq, Eq)]
pub enum E2eError {
    /// The frame is too short to hold the CRC and the counter.
    #[error("an E2E profile 1 frame needs at least 2 bytes (CRC and counter), got {0}")]
    TooShort(usize),
    /// The largest accepted counter jump is outside 1–14.
    #[error("max counter delta must be 1 to 14, got {0}")]
    MaxDelta(u8),
}

/// The profile 1 alive counter: 0 to 14, wrapping from 14 to 0.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct AliveCounter(u8);

impl AliveCounter {
    /// The first counter value of a stream.
    pub const ZERO: Self = Self(0);

    /// The counter `value`, or `None` for 15 and above (not a profile 1 counter).
    pub fn new(value: u8) -> Option<Self> {
        (value <= MAX_COUNTER).then_some(Self(value))
    }

    /// The counter's value, 0–14.
    pub fn get(self) -> u8 {
        self.0
    }

    /// The value the next frame of the stream carries.
    #[must_use]
    pub fn next(self) -> Self {
        Self((self.0 + 1) % (MAX_COUNTER + 1))
    }
}

/// The profile 1 CRC of `frame` (byte 0 excluded) for `data_id`.
pub fn crc(data_id: u16, frame: &[u8]) -> u8 {
    let [lo, hi] = data_id.to_le_bytes();
    let reg = crc8_update(0x00, &[lo, hi]);
    crc8_update(reg, frame.get(1..).unwrap_or(&[]))
}

/// The alive counter a frame carries (low nibble of byte 1; may be the reserved 15).
pub fn counter_of(frame: &[u8]) -> Option<u8> {
    frame.get(1).map(|b| b & 0x0F)
}

/// Writes `counter` into the low nibble of byte 1 (the high nibble is left alone) and then
/// the CRC into byte 0.
pub fn protect(frame: &mut [u8], data_id: u16, counter: AliveCounter) -> Result<(), E2eError> {
    if frame.len() < MIN_LEN {
        return Err(E2eError::TooShort(frame.len()));
    }
    frame[1] = (frame[1] & 0xF0) | counter.get();
    frame[0] = crc(data_id, frame);
    Ok(())
}

/// The stateless profile 1 check: a valid counter and a matching CRC.
pub fn check(frame: &[u8], data_id: u16) -> bool {
    match (frame.first(), counter_of(frame)) {
        (Some(&c), Some(counter)) => counter <= MAX_COUNTER && c == crc(data_id, frame),
        _ => false,
    }
}

/// How far the counter advanced from `last` to `now`, both 0–14, modulo 15.
fn delta(last: u8, now: u8) -> u8 {
    (now + MAX_COUNTER + 1 - last) % (MAX_COUNTER + 1)
}

/// What the receiver concluded about one frame of a stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum E2eStatus {
    /// Valid, and the next counter value (or the first frame of the stream).
    Ok,
    /// Valid, but frames were lost: the counter advanced by more than 1, at most by the
    /// checker's maximum delta. The data is fresh and may be used.
    OkSomeLost,
    /// Valid, but the same counter as the last frame: stale data, to be ignored.
    Repeated,
    /// Valid CRC, but the counter jumped by more than the maximum delta. The checker
    /// re-synchronises on this frame.
    WrongSequence,
    /// The CRC does not match, the frame is too short, or the counter is the reserved 15.
    WrongCrc,
}

/// How many frames of each status a checker has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct E2eCounts {
    /// [`E2eStatus::Ok`] frames.
    pub ok: u64,
    /// [`E2eStatus::OkSomeLost`] frames.
    pub ok_some_lost: u64,
    /// Frames known to be lost (the missing counter values of `OkSomeLost` frames).
    pub lost: u64,
    /// [`E2eStatus::Repeated`] frames.
    pub repeated: u64,
    /// [`E2eStatus::WrongSequence`] frames.
    pub wrong_sequence: u64,
    /// [`E2eStatus::WrongCrc`] frames.
    pub wrong_crc: u64,
}

/// The receiving side of one message stream (one data ID).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct E2eChecker {
    data_id: u16,
    max_delta: u8,
    last: Option<u8>,
    counts: E2eCounts,
}

impl E2eChecker {
    /// A checker for the stream `data_id` that accepts counter jumps up to `max_delta`
    /// (1 = no frame may be lost; at most 14, since the counter has 15 values).
    pub fn new(data_id: u16, max_delta: u8) -> Result<Self, E2eError> {
        if !(1..=MAX_COUNTER).contains(&max_delta) {
            return Err(E2eError::MaxDelta(max_delta));
        }
        Ok(Self {
            data_id,
            max_delta,
            last: None,
            counts: E2eCounts::default(),
        })
    }

    /// Checks the next received frame of the stream and counts the result.
    pub fn check(&mut self, frame: &[u8]) -> E2eStatus {
        let status = self.classify(frame);
        self.count(status, frame);
        status
    }

    fn classify(&self, frame: &[u8]) -> E2eStatus {
        let Some(counter) = counter_of(frame).filter(|_| check(frame, self.data_id)) else {
            return E2eStatus::WrongCrc;
        };
        let Some(last) = self.last else {
            return E2eStatus::Ok;
        };
        match delta(last, counter) {
            0 => E2eStatus::Repeated,
            1 => E2eStatus::Ok,
            d if d <= self.max_delta => E2eStatus::OkSomeLost,
            _ => E2eStatus::WrongSequence,
        }
    }

    fn count(&mut self, status: E2eStatus, frame: &[u8]) {
        let lost = self.lost_before(frame);
        let c = &mut self.counts;
        match status {
            E2eStatus::Ok => c.ok += 1,
            E2eStatus::OkSomeLost => {
                c.ok_some_lost += 1;
                c.lost += u64::from(lost);
            }
            E2eStatus::Repeated => c.repeated += 1,
            E2eStatus::WrongSequence => c.wrong_sequence += 1,
            E2eStatus::WrongCrc => c.wrong_crc += 1,
        }
        if status != E2eStatus::WrongCrc {
            self.last = counter_of(frame);
        }
    }

    /// Counter values skipped between the last frame and `frame` (only meaningful for a
    /// valid frame; the reserved 15 and a repeat give 0).
    fn lost_before(&self, frame: &[u8]) -> u8 {
        match (self.last, counter_of(frame)) {
            (Some(last), Some(c)) if c <= MAX_COUNTER => delta(last, c).saturating_sub(1),
            _ => 0,
        }
    }

    /// The counts so far.
    pub fn counts(&self) -> E2eCounts {
        self.counts
    }

    /// The data ID this checker expects.
    pub fn data_id(&self) -> u16 {
        self.data_id
    }

    /// Forgets the last counter (the next valid frame is `Ok`), keeping the counts: for a
    /// node that rebooted.
    pub fn resync(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CRC bit by bit, to check the table against.
    fn crc8_bitwise(mut reg: u8, bytes: &[u8]) -> u8 {
        for &b in bytes {
            reg ^= b;
            for _ in 0..8 {
                reg = if reg & 0x80 != 0 {
                    (reg << 1) ^ 0x1D
                } else {
                    reg << 1
                };
            }
        }
        reg
    }

    fn protected(data_id: u16, counter: u8, payload: &[u8]) -> Vec<u8> {
        let mut f = payload.to_vec();
        protect(&mut f, data_id, AliveCounter::new(counter).unwrap()).unwrap();
        f
    }

    #[test]
    fn check_value_of_the_standard_crc() {
        assert_eq!(crc8_sae_j1850(b"123456789"), 0x4B);
        assert_eq!(crc8_sae_j1850(b""), 0x00);
    }

    #[test]
    fn table_matches_the_bitwise_crc() {
        for i in 0..=255u8 {
            assert_eq!(
                CRC8_TABLE[usize::from(i)],
                crc8_bitwise(0, &[i]),
                "entry {i}"
            );
        }
        let data = b"coupled cooperative primitives";
        assert_eq!(crc8_update(0x5A, data), crc8_bitwise(0x5A, data));
    }

    #[test]
    fn the_package_s_own_example_is_reproduced() {
        // autosar-e2e's test suite: 8 zero bytes, data ID 0x123, counter 0 → CRC 0xCC.
        assert_eq!(protected(0x123, 0, &[0; 8])[0], 0xCC);
    }

    #[test]
    fn counter_wraps_from_14_to_0_and_refuses_15() {
        assert_eq!(AliveCounter::new(14).unwrap().next(), AliveCounter::ZERO);
        assert_eq!(AliveCounter::new(3).unwrap().next().get(), 4);
        assert!(AliveCounter::new(15).is_none());
        let mut f = protected(0x181, 0, &[0; 8]);
        f[1] |= 0x0F;
        f[0] = crc(0x181, &f);
        assert!(
            !check(&f, 0x181),
            "the reserved counter 15 must fail the check"
        );
    }

    #[test]
    fn protect_keeps_the_high_nibble_and_needs_two_bytes() {
        let f = protected(0x100, 5, &[0, 0xA0, 1, 2]);
        assert_eq!(f[1], 0xA5);
        assert!(check(&f, 0x100));
        assert!(
            !check(&f, 0x101),
            "another data ID must fail (masquerading)"
        );
        assert_eq!(
            protect(&mut [0u8], 1, AliveCounter::ZERO),
            Err(E2eError::TooShort(1))
        );
        assert!(!check(&[], 0) && !check(&[0], 0));
    }

    #[test]
    fn checker_refuses_a_bad_max_delta() {
        assert_eq!(E2eChecker::new(0, 0), Err(E2eError::MaxDelta(0)));
        assert_eq!(E2eChecker::new(0, 15), Err(E2eError::MaxDelta(15)));
        assert!(E2eChecker::new(0, 14).is_ok());
    }

    #[test]
    fn checker_follows_a_wrapping_stream() {
        let mut ch = E2eChecker::new(0x180, 1).unwrap();
        let mut counter = AliveCounter::new(12).unwrap();
        for _ in 0..40 {
            let f = protected(0x180, counter.get(), &[0; 8]);
            assert_eq!(ch.check(&f), E2eStatus::Ok);
            counter = counter.next();
        }
        assert_eq!(ch.counts().ok, 40);
    }

    #[test]
    fn checker_classifies_loss_repeat_jump_and_corruption() {
        let mut ch = E2eChecker::new(0x200, 3).unwrap();
        let f = |c| protected(0x200, c, &[0, 0, 7, 7]);
        assert_eq!(ch.check(&f(13)), E2eStatus::Ok);
        assert_eq!(ch.check(&f(13)), E2eStatus::Repeated);
        assert_eq!(ch.check(&f(1)), E2eStatus::OkSomeLost); // 14, 0 lost across the wrap
        assert_eq!(ch.check(&f(6)), E2eStatus::WrongSequence);
        assert_eq!(ch.check(&f(7)), E2eStatus::Ok, "re-synchronised on 6");
        let mut bad = f(8);
        bad[3] ^= 0x10;
        assert_eq!(ch.check(&bad), E2eStatus::WrongCrc);
        assert_eq!(
            ch.check(&f(8)),
            E2eStatus::Ok,
            "a bad frame does not move the counter"
        );
        let c = ch.counts();
        assert_eq!(
            (
                c.ok,
                c.ok_some_lost,
                c.lost,
                c.repeated,
                c.wrong_sequence,
                c.wrong_crc
            ),
            (3, 1, 2, 1, 1, 1)
        );
        ch.resync();
        assert_eq!(ch.check(&f(2)), E2eStatus::Ok);
    }
}
