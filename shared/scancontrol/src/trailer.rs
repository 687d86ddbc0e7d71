//! The 16-byte trailer at the end of every profile buffer: profile counter and the
//! shutter-open / shutter-close timestamps of the sensor's own clock.
//!
//! Four big-endian 32-bit words (2900 interface specification, "Time Stamp"; decoded by
//! libmescan's `timestamp_2_time_and_count`):
//!
//! | bytes | bits  | field |
//! |-------|-------|-------|
//! | 0–3   | 31–30 | flags (reserved for debugging) |
//! |       | 29–24 | reserved |
//! |       | 23–0  | profile counter (wraps at 2^24) |
//! | 4–7   | 31–25 | shutter opened: seconds count (0–127) |
//! |       | 24–12 | shutter opened: cycle count (0–7999, 125 µs each) |
//! |       | 11–0  | shutter opened: cycle offset (0–3071, 1/24.576 MHz each) |
//! | 8–11  | 31–16 | encoder edges × 2, or the state of the digital inputs |
//! |       | 15    | cmmTrigger edge output during the exposure |
//! |       | 14    | cmmTrigger output active |
//! |       | 13–0  | cmmTrigger pulse count |
//! | 12–15 | 31–0  | shutter closed, same format as shutter opened |
//!
//! The timestamps are IEEE 1394 cycle-time values: the clock wraps every 128 s and starts
//! at the sensor's power-up, unrelated to any host clock ([`crate::clock`] maps it).
//! The SDK reads the counter from bytes 1–3 and ignores byte 0; so does this module
//! (byte 0 is kept verbatim so that a buffer re-encodes to the same bytes).

use thiserror::Error;

use crate::layout::TRAILER_BYTES;

/// A trailer that cannot be read, or a timestamp that cannot be built.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum TrailerError {
    /// The trailer bytes are not exactly 16 (the length given).
    #[error("trailer needs {TRAILER_BYTES} bytes, got {0}")]
    Length(usize),
    /// A seconds count of 128 or more.
    #[error("timestamp has seconds count {0} (must be < 128)")]
    Seconds(u8),
    /// A cycle count of 8000 or more.
    #[error("{which} timestamp has cycle count {cycles} (must be < 8000)")]
    CycleCount {
        /// Which timestamp, as the message names it.
        which: &'static str,
        /// The cycle count given.
        cycles: u16,
    },
    /// A cycle offset of 3072 or more.
    #[error("{which} timestamp has cycle offset {offset} (must be < 3072)")]
    CycleOffset {
        /// Which timestamp, as the message names it.
        which: &'static str,
        /// The cycle offset given.
        offset: u16,
    },
}

/// Cycles per second of the 1394 cycle timer.
pub const CYCLES_PER_SECOND: u16 = 8000;
/// Offset ticks per cycle (24.576 MHz).
pub const OFFSETS_PER_CYCLE: u16 = 3072;
/// Period of the sensor clock: it wraps after 128 s.
pub const CLOCK_PERIOD_NS: u64 = 128_000_000_000;
/// The profile counter wraps at this value.
pub const COUNTER_MODULUS: u32 = 1 << 24;

const NS_PER_CYCLE: u64 = 125_000;

/// One sensor-clock reading (1394 cycle time: seconds, cycles, cycle offset).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct CycleTime {
    seconds: u8,
    cycles: u16,
    offset: u16,
}

impl CycleTime {
    /// A reading from its seconds count (< 128), cycle count (< 8000) and cycle offset
    /// (< 3072).
    pub fn new(seconds: u8, cycles: u16, offset: u16) -> Result<Self, TrailerError> {
        if seconds >= 128 {
            return Err(TrailerError::Seconds(seconds));
        }
        CycleTime::checked(seconds, cycles, offset, "a")
    }

    fn checked(
        seconds: u8,
        cycles: u16,
        offset: u16,
        which: &'static str,
    ) -> Result<Self, TrailerError> {
        if cycles >= CYCLES_PER_SECOND {
            return Err(TrailerError::CycleCount { which, cycles });
        }
        if offset >= OFFSETS_PER_CYCLE {
            return Err(TrailerError::CycleOffset { which, offset });
        }
        Ok(CycleTime {
            seconds,
            cycles,
            offset,
        })
    }

    /// The fields of a timestamp word, as the SDK reads them: no range check. A sensor
    /// keeps the cycle count below 8000 and the offset below 3072, but libmescan's
    /// `timestamp_2_time_and_count` takes any value and adds it up
    /// (`s + c / 8000 + o / 24 576 000`), and so does this reader: a buffer the SDK
    /// converts is never dropped here for its timestamp.
    fn from_word(word: u32) -> Self {
        // The masks bound each field to its bit width, so the narrowing casts are exact.
        CycleTime {
            seconds: (word >> 25) as u8,
            cycles: ((word >> 12) & 0x1FFF) as u16,
            offset: (word & 0xFFF) as u16,
        }
    }

    fn to_word(self) -> u32 {
        (u32::from(self.seconds) << 25) | (u32::from(self.cycles) << 12) | u32::from(self.offset)
    }

    /// The reading of a clock that has run `ns` nanoseconds since power-up (truncated to
    /// the 24.576 MHz tick, wrapped at 128 s).
    pub fn from_nanos(ns: u64) -> Self {
        let t = ns % CLOCK_PERIOD_NS;
        let within_second = t % 1_000_000_000;
        let within_cycle = within_second % NS_PER_CYCLE;
        // Each quotient is below its field's limit (128, 8000, 3072), so the casts are exact.
        CycleTime {
            seconds: (t / 1_000_000_000) as u8,
            cycles: (within_second / NS_PER_CYCLE) as u16,
            offset: (within_cycle * 384 / 15_625) as u16,
        }
    }

    /// Nanoseconds since the last wrap of the clock (0 ≤ t < 128 s), rounded to the
    /// nearest nanosecond (one offset tick is 15625/384 ns ≈ 40.7 ns).
    pub fn as_nanos(self) -> u64 {
        u64::from(self.seconds) * 1_000_000_000
            + u64::from(self.cycles) * NS_PER_CYCLE
            + (u64::from(self.offset) * 15_625 + 192) / 384
    }

    /// Seconds since the last wrap, computed exactly as the SDK does:
    /// `seconds + cycles / 8000 + offset / 24 576 000`.
    pub fn as_secs_f64(self) -> f64 {
        f64::from(self.seconds)
            + f64::from(self.cycles) / 8000.0
            + f64::from(self.offset) / 24_576_000.0
    }

    /// Seconds count (0–127).
    pub fn seconds(self) -> u8 {
        self.seconds
    }
    /// Cycle count within the second (125 µs each).
    pub fn cycles(self) -> u16 {
        self.cycles
    }
    /// Cycle offset within the cycle (1/24.576 MHz each).
    pub fn offset(self) -> u16 {
        self.offset
    }
}

/// The decoded trailer of one profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Trailer {
    status_byte: u8,
    profile_counter: u32,
    shutter_open: CycleTime,
    encoder_or_inputs: u16,
    cmm: u16,
    shutter_close: CycleTime,
}

impl Trailer {
    /// A trailer as the sensor writes it; the counter wraps modulo 2^24, the other fields
    /// (flags, encoder, cmmTrigger) are zero.
    pub fn new(profile_counter: u32, shutter_open: CycleTime, shutter_close: CycleTime) -> Self {
        Trailer {
            status_byte: 0,
            profile_counter: profile_counter % COUNTER_MODULUS,
            shutter_open,
            encoder_or_inputs: 0,
            cmm: 0,
            shutter_close,
        }
    }

    /// Decodes the trailer from exactly 16 bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, TrailerError> {
        let b: &[u8; TRAILER_BYTES] = bytes
            .try_into()
            .map_err(|_| TrailerError::Length(bytes.len()))?;
        let word = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        Ok(Trailer {
            status_byte: b[0],
            profile_counter: word(0) & (COUNTER_MODULUS - 1),
            shutter_open: CycleTime::from_word(word(4)),
            encoder_or_inputs: u16::from_be_bytes([b[8], b[9]]),
            cmm: u16::from_be_bytes([b[10], b[11]]),
            shutter_close: CycleTime::from_word(word(12)),
        })
    }

    /// The 16 bytes the sensor writes for this trailer.
    pub fn to_bytes(&self) -> [u8; TRAILER_BYTES] {
        let mut out = [0u8; TRAILER_BYTES];
        let w0 = (u32::from(self.status_byte) << 24) | self.profile_counter;
        out[0..4].copy_from_slice(&w0.to_be_bytes());
        out[4..8].copy_from_slice(&self.shutter_open.to_word().to_be_bytes());
        out[8..10].copy_from_slice(&self.encoder_or_inputs.to_be_bytes());
        out[10..12].copy_from_slice(&self.cmm.to_be_bytes());
        out[12..16].copy_from_slice(&self.shutter_close.to_word().to_be_bytes());
        out
    }

    /// Profile number, 24 bits, wrapping.
    pub fn profile_counter(&self) -> u32 {
        self.profile_counter
    }
    /// Sensor-clock time at which the shutter opened (bytes 4–7).
    pub fn shutter_open(&self) -> CycleTime {
        self.shutter_open
    }
    /// Sensor-clock time at which the shutter closed (bytes 12–15).
    pub fn shutter_close(&self) -> CycleTime {
        self.shutter_close
    }
    /// Encoder edges × 2, or the digital input state (bytes 8–9).
    pub fn encoder_or_inputs(&self) -> u16 {
        self.encoder_or_inputs
    }
    /// Byte 0: two debug flag bits and reserved bits, not interpreted.
    pub fn status_byte(&self) -> u8 {
        self.status_byte
    }
    /// Whether a cmmTrigger edge was output during the exposure.
    pub fn cmm_edge(&self) -> bool {
        self.cmm & 0x8000 != 0
    }
    /// Whether the cmmTrigger output was active.
    pub fn cmm_active(&self) -> bool {
        self.cmm & 0x4000 != 0
    }
    /// cmmTrigger pulses since activation (14 bits).
    pub fn cmm_pulse_count(&self) -> u16 {
        self.cmm & 0x3FFF
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_built_trailer_decodes_to_the_documented_fields() {
        // counter 0x012345; open = 5 s + 1234 cycles + 567 ticks; encoder 0xBEEF;
        // cmm: edge + active + 42 pulses; close = 127 s + 7999 cycles + 3071 ticks.
        let open = (5u32 << 25) | (1234 << 12) | 567;
        let close = (127u32 << 25) | (7999 << 12) | 3071;
        let mut b = Vec::new();
        b.extend_from_slice(&0x8001_2345u32.to_be_bytes());
        b.extend_from_slice(&open.to_be_bytes());
        b.extend_from_slice(&[0xBE, 0xEF, 0xC0, 42]);
        b.extend_from_slice(&close.to_be_bytes());
        let t = Trailer::from_bytes(&b).unwrap();
        assert_eq!(t.profile_counter(), 0x012345);
        assert_eq!(t.status_byte(), 0x80);
        assert_eq!(
            (
                t.shutter_open().seconds(),
                t.shutter_open().cycles(),
                t.shutter_open().offset()
            ),
            (5, 1234, 567)
        );
        // The SDK's formula, written out.
        assert_eq!(
            t.shutter_open().as_secs_f64(),
            5.0 + 1234.0 / 8000.0 + 567.0 / 24_576_000.0
        );
        assert_eq!(t.encoder_or_inputs(), 0xBEEF);
        assert!(t.cmm_edge() && t.cmm_active());
        assert_eq!(t.cmm_pulse_count(), 42);
        assert_eq!(
            t.shutter_close().as_nanos(),
            127_000_000_000 + 7999 * 125_000 + 124_959
        );
        assert_eq!(t.to_bytes().as_slice(), b.as_slice());
    }

    #[test]
    fn out_of_range_cycle_fields_are_added_up_as_the_sdk_does() {
        // Cycle count 8000 and offset 3072: no sensor writes them, the SDK converts them.
        let mut b = [0u8; 16];
        b[4..8].copy_from_slice(&((3u32 << 25) | (8000 << 12) | 3072).to_be_bytes());
        b[12..16].copy_from_slice(&((3u32 << 25) | (8191 << 12) | 4095).to_be_bytes());
        let t = Trailer::from_bytes(&b).unwrap();
        assert_eq!(
            t.shutter_open().as_secs_f64(),
            3.0 + 1.0 + 3072.0 / 24_576_000.0
        );
        assert_eq!(t.shutter_open().as_nanos(), 4_000_125_000);
        assert_eq!(t.shutter_close().cycles(), 8191);
        assert_eq!(t.to_bytes(), b);
        assert_eq!(Trailer::from_bytes(&b[..15]), Err(TrailerError::Length(15)));
        // Building one is still checked.
        assert!(CycleTime::new(0, 8000, 0).is_err());
        assert!(CycleTime::new(0, 0, 3072).is_err());
    }

    #[test]
    fn nanos_round_trip_within_one_tick() {
        for ns in [
            0u64,
            1,
            40,
            41,
            124_999,
            125_000,
            999_999_999,
            3_141_592_653,
            127_999_999_999,
            128_000_000_123,
        ] {
            let c = CycleTime::from_nanos(ns);
            let back = c.as_nanos();
            let wrapped = ns % CLOCK_PERIOD_NS;
            assert!(back <= wrapped + 1 && wrapped < back + 41, "{ns}: {back}");
            assert!((c.as_secs_f64() * 1e9 - back as f64).abs() < 1.0);
        }
    }

    #[test]
    fn counter_wraps_at_24_bits() {
        let t = Trailer::new(
            COUNTER_MODULUS + 7,
            CycleTime::default(),
            CycleTime::default(),
        );
        assert_eq!(t.profile_counter(), 7);
        assert_eq!(Trailer::from_bytes(&t.to_bytes()).unwrap(), t);
    }
}
