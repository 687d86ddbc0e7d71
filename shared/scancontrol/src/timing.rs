//! Profile rate of a scanCONTROL 2950/2960: set by the shutter and idle times, limited by
//! the measuring field, and at its top only with container transmission.
//!
//! - The rate is not a free number: the sensor takes a profile every `shutter + idle`, both
//!   in steps of 10 µs (registers `0xf0f0081c` and `0xf0f00800`, low 12 bits, 1..=4095
//!   each), so `rate = 100 000 / (shutter + idle)` Hz.
//! - Its maximum depends on the measuring field (register `0xf0f00880`, fields 0..=127):
//!   the 2900 Quick Reference's table "Maximum Acquiring Rate Depending on the Measurement
//!   Field Number", reproduced in [`max_rate_hz`]. The 2950-50 covers its specified range
//!   with field 2 (192 Hz); the factory default field 0 reaches 144 Hz; 2000 Hz needs the
//!   small fields 122..=127.
//! - The same reference: "The frequencies above may be reached with the container
//!   transmission only." Read literally that would forbid the factory default (100 Hz,
//!   field 0, one profile per frame); this crate reads it as the top of the table and
//!   requires container transmission above [`MAX_FRAME_PER_PROFILE_HZ`] (1 kHz, where one
//!   GigE Vision frame per profile costs the host a frame's handling every millisecond).
//!   The emulator enforces it and the profiler service refuses to ask for more.

use thiserror::Error;

/// Time unit of the shutter and idle registers, µs.
pub const STEP_US: u32 = 10;
/// Largest shutter or idle register value (12 bits).
pub const MAX_STEPS: u32 = 4095;
/// Highest field number.
pub const MAX_FIELD: u8 = 127;
/// Above this rate only container transmission is allowed (see the module docs), Hz.
pub const MAX_FRAME_PER_PROFILE_HZ: f64 = 1000.0;

/// The Quick Reference's maximum rate, Hz, by field number: rows of 8 fields.
const TABLE: [[u16; 8]; 16] = [
    [144, 192, 192, 192, 284, 284, 284, 552],
    [181, 239, 239, 239, 354, 354, 354, 680],
    [181, 239, 239, 239, 354, 354, 354, 680],
    [181, 239, 239, 239, 354, 354, 354, 680],
    [241, 318, 318, 318, 469, 469, 469, 892],
    [241, 318, 318, 318, 469, 469, 469, 892],
    [241, 318, 318, 318, 469, 469, 469, 892],
    [241, 318, 318, 318, 469, 469, 469, 892],
    [362, 476, 476, 476, 694, 694, 694, 1282],
    [362, 476, 476, 476, 694, 694, 694, 1282],
    [362, 476, 476, 476, 694, 694, 694, 1282],
    [362, 476, 476, 476, 694, 694, 694, 1282],
    [552, 552, 1030, 1030, 1030, 1030, 1030, 1030],
    [680, 680, 1265, 1265, 1265, 1265, 1265, 1265],
    [892, 892, 1612, 1612, 1612, 1612, 1612, 1612],
    [1282, 1282, 2000, 2000, 2000, 2000, 2000, 2000],
];

/// Highest profile rate of measuring field `field` (0..=127), Hz; `None` beyond 127.
pub fn max_rate_hz(field: u8) -> Option<f64> {
    let f = usize::from(field);
    TABLE.get(f / 8).map(|row| f64::from(row[f % 8]))
}

/// Shutter and idle times, in 10 µs steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    /// Shutter (exposure) time, steps of 10 µs.
    pub shutter: u32,
    /// Idle time between two exposures, steps of 10 µs.
    pub idle: u32,
}

impl Timing {
    /// The profile rate these times give, Hz.
    pub fn rate_hz(&self) -> f64 {
        1e6 / f64::from(STEP_US * (self.shutter + self.idle))
    }

    /// Reads the registers' low 12 bits (their upper bits carry presence and auto flags);
    /// `None` when either is 0.
    pub fn from_registers(shutter: u32, idle: u32) -> Option<Self> {
        let (shutter, idle) = (shutter & 0xFFF, idle & 0xFFF);
        (shutter > 0 && idle > 0).then_some(Self { shutter, idle })
    }
}

/// A rate the sensor cannot run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RateError {
    /// No such measuring field.
    #[error("measuring field {0} does not exist (0 to 127)")]
    Field(u8),
    /// Faster than the measuring field allows.
    #[error(
        "{requested} profiles/s is above the {max} profiles/s of measuring field {field}; \
         the nearest rate it runs is {max}"
    )]
    AboveField {
        /// Rate asked for, profiles per second.
        requested: f64,
        /// The measuring field.
        field: u8,
        /// The field's highest rate, profiles per second.
        max: f64,
    },
    /// The shutter alone takes longer than the period.
    #[error(
        "{requested} profiles/s with a {shutter_us} µs shutter: shutter + idle (at least 10 µs) \
         allows at most {max:.1} profiles/s"
    )]
    Shutter {
        /// Rate asked for, profiles per second.
        requested: f64,
        /// Shutter time, µs (rounded up to 10 µs).
        shutter_us: u32,
        /// Highest rate with this shutter, profiles per second.
        max: f64,
    },
    /// Slower than the longest shutter and idle times allow.
    #[error(
        "{requested} profiles/s is below the slowest rate, {min:.2} profiles/s (shutter + idle \
         at most 2 x 40.95 ms)"
    )]
    TooSlow {
        /// Rate asked for, profiles per second.
        requested: f64,
        /// Slowest rate with this shutter, profiles per second.
        min: f64,
    },
    /// One profile per frame cannot go this fast.
    #[error(
        "{requested} profiles/s needs container transmission (one profile per frame runs up \
         to {MAX_FRAME_PER_PROFILE_HZ} profiles/s)"
    )]
    NeedsContainer {
        /// Rate asked for, profiles per second.
        requested: f64,
    },
    /// Not a positive finite number.
    #[error("{0} profiles/s is not a rate")]
    NotARate(f64),
}

/// The shutter and idle times for `rate_hz` on `field` with a shutter of `shutter_us`
/// (rounded to 10 µs, at least one step): the idle time rounded to the nearest step, so
/// that [`Timing::rate_hz`] is the nearest rate the sensor runs. Refused above the field's
/// maximum, and above [`MAX_FRAME_PER_PROFILE_HZ`] unless `container`.
pub fn timing_for(
    rate_hz: f64,
    field: u8,
    shutter_us: u32,
    container: bool,
) -> Result<Timing, RateError> {
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(RateError::NotARate(rate_hz));
    }
    let max = max_rate_hz(field).ok_or(RateError::Field(field))?;
    if rate_hz > max {
        return Err(RateError::AboveField {
            requested: rate_hz,
            field,
            max,
        });
    }
    if !container && rate_hz > MAX_FRAME_PER_PROFILE_HZ {
        return Err(RateError::NeedsContainer { requested: rate_hz });
    }
    let shutter = shutter_us.div_ceil(STEP_US).clamp(1, MAX_STEPS);
    let period = (1e6 / (f64::from(STEP_US) * rate_hz)).round();
    let idle = period - f64::from(shutter);
    if idle < 1.0 {
        return Err(RateError::Shutter {
            requested: rate_hz,
            shutter_us: shutter * STEP_US,
            max: 1e6 / f64::from(STEP_US * (shutter + 1)),
        });
    }
    if idle > f64::from(MAX_STEPS) {
        return Err(RateError::TooSlow {
            requested: rate_hz,
            min: 1e6 / f64::from(STEP_US * (shutter + MAX_STEPS)),
        });
    }
    Ok(Timing {
        shutter,
        idle: idle as u32,
    })
}

/// Why a [`Timing`] cannot run on a field (the device's own check at acquisition start).
pub fn check_timing(timing: Timing, field: u8, container: bool) -> Result<(), RateError> {
    let rate = timing.rate_hz();
    let max = max_rate_hz(field).ok_or(RateError::Field(field))?;
    // A period rounded to 10 µs may land a hair above the table's figure (2000 Hz is
    // exactly 50 steps; 192 Hz is 520.8).
    if rate > max * (1.0 + 1e-9) {
        return Err(RateError::AboveField {
            requested: rate,
            field,
            max,
        });
    }
    if !container && rate > MAX_FRAME_PER_PROFILE_HZ * (1.0 + 1e-9) {
        return Err(RateError::NeedsContainer { requested: rate });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quick_reference_table() {
        assert_eq!(max_rate_hz(0), Some(144.0));
        assert_eq!(max_rate_hz(2), Some(192.0));
        assert_eq!(max_rate_hz(7), Some(552.0));
        assert_eq!(max_rate_hz(121), Some(1282.0));
        assert_eq!(max_rate_hz(122), Some(2000.0));
        assert_eq!(max_rate_hz(127), Some(2000.0));
        assert_eq!(max_rate_hz(128), None);
    }

    #[test]
    fn rates_come_from_shutter_and_idle() {
        let t = timing_for(2000.0, 127, 100, true).unwrap();
        assert_eq!(
            t,
            Timing {
                shutter: 10,
                idle: 40
            }
        );
        assert_eq!(t.rate_hz(), 2000.0);
        // 192 Hz is 520.8 steps: the nearest the sensor runs is 521 steps, 191.94 Hz.
        let t = timing_for(192.0, 2, 100, false).unwrap();
        assert_eq!(t.shutter + t.idle, 521);
        assert!((t.rate_hz() - 191.94).abs() < 0.01);
        assert!(check_timing(t, 2, false).is_ok());
        assert_eq!(
            Timing::from_registers(0x8300_000a, 0x8200_03de),
            Some(Timing {
                shutter: 10,
                idle: 990
            })
        );
        assert_eq!(Timing::from_registers(0x8300_0000, 5), None);
    }

    #[test]
    fn impossible_rates_are_refused_with_what_is_possible() {
        assert_eq!(
            timing_for(300.0, 2, 100, false),
            Err(RateError::AboveField {
                requested: 300.0,
                field: 2,
                max: 192.0
            })
        );
        assert_eq!(
            timing_for(2000.0, 127, 100, false),
            Err(RateError::NeedsContainer { requested: 2000.0 })
        );
        assert!(matches!(
            timing_for(1000.0, 127, 1000, false),
            Err(RateError::Shutter { .. })
        ));
        assert!(matches!(
            timing_for(1.0, 0, 100, false),
            Err(RateError::TooSlow { .. })
        ));
        assert!(matches!(
            timing_for(f64::NAN, 0, 100, false),
            Err(RateError::NotARate(_))
        ));
        assert_eq!(
            timing_for(100.0, 200, 100, false),
            Err(RateError::Field(200))
        );
        let fast = Timing {
            shutter: 10,
            idle: 40,
        };
        assert!(check_timing(fast, 2, true).is_err());
        assert!(check_timing(fast, 127, false).is_err());
        assert!(check_timing(fast, 127, true).is_ok());
    }
}
