//! Mapping the sensor's clock to the host wall clock, so that each profile is stamped with
//! the instant it was acquired rather than the instant it arrived.
//!
//! The trailer's timestamps come from the sensor's own clock (since power-up, wrapping
//! every 128 s). For every profile the mapper
//!
//! 1. **unwraps** the shutter-close time into a monotonic sensor time: the step from the
//!    previous profile is the raw difference modulo 128 s plus as many whole periods as
//!    make it closest to the host time that passed between the two arrivals (so a silence
//!    longer than 128 s does not lose a period);
//! 2. takes the sample `arrival − sensor time`. Every sample is the clock offset plus that
//!    profile's transport latency, which is never negative, so the **minimum over a
//!    sliding window** (default 10 s, kept as 10 one-second block minima) is the offset
//!    plus the smallest latency seen: the estimate from the first profile on, and
//!    robust to any number of late profiles;
//! 3. stamps the profile: host time of shutter close = sensor time + offset − the known
//!    sensor latency ([`ClockParams::sensor_latency`]: shutter close to the buffer leaving
//!    the sensor, which the emulator reports in its status), shutter open = that minus
//!    the exposure, **acquisition = the middle of the exposure**.
//!
//! Error budget: the stamps are late by the smallest transport latency in the window,
//! and by whatever part of the sensor's own latency is not given (constants no clock
//! comparison can observe; sub-millisecond on a direct GigE link), plus
//! the drift between the clocks over one window (100 ppm × 10 s = 1 ms); the window is
//! short so that drift cannot accumulate. When the unwrapped step disagrees with the host
//! step by more than the resync threshold (default 1 s: the sensor rebooted, or the host
//! clock was set), the estimate restarts from that profile and [`Stamp::resynced`] says so.

use std::collections::VecDeque;
use std::time::Duration;

use thiserror::Error;

use crate::trailer::{CLOCK_PERIOD_NS, Trailer};

/// Parameters of the clock mapping; [`ClockParams::check`] validates them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockParams {
    window: Duration,
    blocks: u32,
    resync_threshold: Duration,
    sensor_latency: Duration,
}

impl Default for ClockParams {
    /// Window 10 s in 10 blocks, resync threshold 1 s, sensor latency 0.
    fn default() -> Self {
        ClockParams {
            window: Duration::from_secs(10),
            blocks: 10,
            resync_threshold: Duration::from_secs(1),
            sensor_latency: Duration::ZERO,
        }
    }
}

/// Clock parameters that cannot work.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ClockParamsError {
    /// A window shorter than 10 ms or longer than 60 s.
    #[error("window {0:?} must be between 10 ms and 60 s")]
    Window(Duration),
    /// Not 1 to 1000 blocks, or blocks shorter than 1 ms.
    #[error("{0} blocks: the window needs 1 to 1000 blocks of at least 1 ms")]
    Blocks(u32),
    /// A resync threshold shorter than 1 ms or longer than 60 s.
    #[error("resync threshold {0:?} must be between 1 ms and 60 s")]
    ResyncThreshold(Duration),
    /// A sensor latency above 1 s.
    #[error("sensor latency {0:?} must be at most 1 s")]
    SensorLatency(Duration),
}

impl ClockParams {
    /// Length of the sliding window of the minimum.
    pub fn window(mut self, window: Duration) -> Self {
        self.window = window;
        self
    }

    /// Blocks the window is kept in (its resolution).
    pub fn blocks(mut self, blocks: u32) -> Self {
        self.blocks = blocks;
        self
    }

    /// Disagreement between sensor and host steps that restarts the estimate.
    pub fn resync_threshold(mut self, threshold: Duration) -> Self {
        self.resync_threshold = threshold;
        self
    }

    /// Known delay from shutter close to the buffer leaving the sensor (its processing);
    /// subtracted from every stamp.
    pub fn sensor_latency(mut self, latency: Duration) -> Self {
        self.sensor_latency = latency;
        self
    }

    /// Validates the parameters.
    pub fn check(self) -> Result<ValidClockParams, ClockParamsError> {
        let max = Duration::from_secs(60);
        if self.window < Duration::from_millis(10) || self.window > max {
            return Err(ClockParamsError::Window(self.window));
        }
        if self.blocks == 0
            || self.blocks > 1000
            || self.window / self.blocks < Duration::from_millis(1)
        {
            return Err(ClockParamsError::Blocks(self.blocks));
        }
        // Below half the 128 s clock period, so that the wrap stays unambiguous.
        if self.resync_threshold < Duration::from_millis(1) || self.resync_threshold > max {
            return Err(ClockParamsError::ResyncThreshold(self.resync_threshold));
        }
        if self.sensor_latency > Duration::from_secs(1) {
            return Err(ClockParamsError::SensorLatency(self.sensor_latency));
        }
        Ok(ValidClockParams(self))
    }
}

/// Checked [`ClockParams`]; the default is the checked default.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ValidClockParams(ClockParams);

/// Host wall-clock stamps of one profile (ns since the UNIX epoch).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamp {
    /// The middle of the exposure: the profile's acquisition time.
    pub acquisition_ns: u64,
    /// Shutter open: shutter close minus the exposure.
    pub shutter_open_ns: u64,
    /// Shutter close.
    pub shutter_close_ns: u64,
    /// Arrival minus shutter close: the sensor latency given plus this profile's
    /// transport latency above the smallest one.
    pub latency_ns: u64,
    /// The estimate (re)started with this profile: the first one, or after a jump.
    pub resynced: bool,
}

#[derive(Debug, Clone, Copy)]
struct Last {
    close_raw: u64,
    close_unwrapped: u64,
    arrival_ns: u64,
}

/// Maps trailer timestamps to host time (see the module docs for the method).
#[derive(Debug, Clone)]
pub struct ClockMapper {
    block_ns: u64,
    blocks: u64,
    resync_ns: i128,
    sensor_latency_ns: i128,
    last: Option<Last>,
    /// (block index, minimum of `arrival − sensor time` in it), oldest first.
    minima: VecDeque<(u64, i128)>,
    resyncs: u64,
}

impl ClockMapper {
    /// A mapper with no estimate yet; the first profile starts it.
    pub fn new(params: ValidClockParams) -> Self {
        let p = params.0;
        let window_ns = u64::try_from(p.window.as_nanos()).unwrap_or(u64::MAX);
        ClockMapper {
            block_ns: window_ns / u64::from(p.blocks),
            blocks: u64::from(p.blocks),
            resync_ns: i128::try_from(p.resync_threshold.as_nanos()).unwrap_or(i128::MAX),
            sensor_latency_ns: i128::try_from(p.sensor_latency.as_nanos()).unwrap_or(0),
            last: None,
            minima: VecDeque::with_capacity(p.blocks as usize + 1),
            resyncs: 0,
        }
    }

    /// Stamps one profile from its trailer and the host time its buffer arrived.
    pub fn map(&mut self, trailer: &Trailer, arrival_ns: u64) -> Stamp {
        let close_raw = trailer.shutter_close().as_nanos();
        let exposure =
            (close_raw + CLOCK_PERIOD_NS - trailer.shutter_open().as_nanos()) % CLOCK_PERIOD_NS;
        let period = i128::from(CLOCK_PERIOD_NS);

        let mut resynced = self.last.is_none();
        let close_unwrapped = match self.last {
            None => close_raw,
            Some(last) => {
                let d_raw =
                    i128::from((close_raw + CLOCK_PERIOD_NS - last.close_raw) % CLOCK_PERIOD_NS);
                let d_host = i128::from(arrival_ns) - i128::from(last.arrival_ns);
                let periods = (d_host - d_raw + period / 2).div_euclid(period).max(0);
                let d = d_raw + periods * period;
                if (d - d_host).abs() > self.resync_ns {
                    resynced = true;
                }
                last.close_unwrapped
                    .saturating_add(u64::try_from(d).unwrap_or(u64::MAX))
            }
        };
        if resynced {
            if self.last.is_some() {
                self.resyncs += 1;
            }
            self.minima.clear();
        }
        self.last = Some(Last {
            close_raw,
            close_unwrapped,
            arrival_ns,
        });

        let sample = i128::from(arrival_ns) - i128::from(close_unwrapped);
        let block = close_unwrapped / self.block_ns;
        match self.minima.back_mut() {
            Some((b, m)) if *b == block => *m = (*m).min(sample),
            _ => self.minima.push_back((block, sample)),
        }
        while self
            .minima
            .front()
            .is_some_and(|(b, _)| b + self.blocks <= block)
        {
            self.minima.pop_front();
        }
        let offset = self.minima.iter().map(|&(_, m)| m).min().unwrap_or(sample);

        let to_host = |t: i128| u64::try_from(t).unwrap_or(0);
        let close = i128::from(close_unwrapped) + offset - self.sensor_latency_ns;
        let exposure = i128::from(exposure);
        Stamp {
            acquisition_ns: to_host(close - exposure / 2),
            shutter_open_ns: to_host(close - exposure),
            shutter_close_ns: to_host(close),
            latency_ns: to_host(i128::from(arrival_ns) - close),
            resynced,
        }
    }

    /// The current offset estimate: host time minus unwrapped sensor time, ns.
    pub fn offset_ns(&self) -> Option<i128> {
        self.minima.iter().map(|&(_, m)| m).min()
    }

    /// How often the estimate restarted after the first profile.
    pub fn resyncs(&self) -> u64 {
        self.resyncs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trailer::CycleTime;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const EPOCH: u64 = 1_780_000_000_000_000_000;
    const EXPOSURE: u64 = 200_000;

    fn trailer_at(sensor_close_ns: u64) -> Trailer {
        Trailer::new(
            0,
            CycleTime::from_nanos(sensor_close_ns - EXPOSURE),
            CycleTime::from_nanos(sensor_close_ns),
        )
    }

    /// Feeds profiles at `rate` for `n` profiles; the sensor clock runs `(1 + ppm·1e−6)`
    /// times the host clock, powered up at host time `boot`; latency = 100 µs + U(0, 2 ms).
    /// Returns the worst |stamp − true acquisition − 100 µs| after the first `skip`.
    fn run(
        mapper: &mut ClockMapper,
        boot: u64,
        host_start: u64,
        n: u64,
        rate: f64,
        ppm: f64,
        skip: u64,
    ) -> u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut worst = 0;
        for k in 0..n {
            let true_close = host_start + (k as f64 * 1e9 / rate) as u64;
            let sensor_close = ((true_close - boot) as f64 * (1.0 + ppm * 1e-6)) as u64;
            let arrival = true_close + 100_000 + rng.gen_range(0..2_000_000);
            let s = mapper.map(&trailer_at(sensor_close), arrival);
            // The 1394 offset tick is 40.7 ns: the exposure survives to within a tick.
            assert!((s.shutter_close_ns - s.shutter_open_ns).abs_diff(EXPOSURE) <= 41);
            if ppm == 0.0 {
                assert!(s.latency_ns <= arrival - true_close);
            }
            if k >= skip {
                let err =
                    (s.acquisition_ns as i128 - (true_close - EXPOSURE / 2) as i128 - 100_000)
                        .unsigned_abs();
                worst = worst.max(err as u64);
            }
        }
        worst
    }

    #[test]
    fn stamps_are_the_acquisition_time_not_the_arrival_time() {
        let mut m = ClockMapper::new(ClockParams::default().check().unwrap());
        // 2000 profiles/s for 20 s; the floor of the latency is found within a second.
        let worst = run(
            &mut m,
            EPOCH - 5_000_000_000,
            EPOCH,
            40_000,
            2000.0,
            0.0,
            2000,
        );
        assert!(worst < 10_000, "worst error {worst} ns");
        assert_eq!(m.resyncs(), 0);
    }

    #[test]
    fn the_128_s_wrap_and_drift_are_followed() {
        let mut m = ClockMapper::new(ClockParams::default().check().unwrap());
        // 100 profiles/s for 400 s: three wraps of the sensor clock, which runs 100 ppm
        // slow, so the window's minimum is its oldest sample (the worst case).
        let worst = run(
            &mut m,
            EPOCH - 120_000_000_000,
            EPOCH,
            40_000,
            100.0,
            -100.0,
            200,
        );
        // Bound: drift over one window (1 ms) + what the minimum misses at 100/s.
        assert!(worst < 1_200_000, "worst error {worst} ns");
        assert_eq!(m.resyncs(), 0);
    }

    #[test]
    fn a_silence_longer_than_the_clock_period_keeps_the_mapping() {
        let mut m = ClockMapper::new(
            ClockParams::default()
                .window(Duration::from_secs(60))
                .check()
                .unwrap(),
        );
        let boot = EPOCH - 1_000_000_000;
        run(&mut m, boot, EPOCH, 1000, 500.0, 0.0, 0);
        // 300 s later (2.3 clock periods) the next profile still maps right.
        let true_close = EPOCH + 302_000_000_000;
        let s = m.map(&trailer_at(true_close - boot), true_close + 150_000);
        assert!(!s.resynced);
        let err = s.shutter_close_ns as i128 - true_close as i128;
        assert!((0..=150_000).contains(&err), "error {err}");
    }

    #[test]
    fn a_sensor_reboot_restarts_the_estimate() {
        let mut m = ClockMapper::new(ClockParams::default().check().unwrap());
        let first = m.map(&trailer_at(10_000_000_000), EPOCH);
        assert!(first.resynced);
        run(&mut m, EPOCH - 10_000_000_000, EPOCH, 500, 500.0, 0.0, 0);
        // The sensor restarts: its clock reads 3 s while the host moved on 1 s.
        let host = EPOCH + 2_000_000_000;
        let s = m.map(&trailer_at(3_000_000_000), host + 80_000);
        assert!(s.resynced);
        assert_eq!(m.resyncs(), 1);
        let worst = run(
            &mut m,
            host - 3_000_000_000,
            host + 2_000_000,
            2000,
            500.0,
            0.0,
            500,
        );
        // The minimum of 500 latencies spread over 2 ms is within tens of µs of the floor.
        assert!(worst < 100_000, "worst error after resync {worst} ns");
    }

    #[test]
    fn a_known_sensor_latency_is_taken_off() {
        let params = ClockParams::default()
            .sensor_latency(Duration::from_millis(3))
            .check()
            .unwrap();
        let mut m = ClockMapper::new(params);
        let boot = EPOCH - 2_000_000_000;
        // Each buffer leaves 3 ms after its shutter closed and takes 100 µs to arrive.
        for k in 0..100u64 {
            let close = EPOCH + k * 1_000_000;
            let s = m.map(&trailer_at(close - boot), close + 3_000_000 + 100_000);
            assert!(s.shutter_close_ns.abs_diff(close + 100_000) < 41, "{k}");
            assert!(s.latency_ns.abs_diff(3_000_000) < 41);
        }
    }

    #[test]
    fn params_are_validated() {
        assert!(ClockParams::default().check().is_ok());
        assert!(matches!(
            ClockParams::default().window(Duration::ZERO).check(),
            Err(ClockParamsError::Window(_))
        ));
        assert!(matches!(
            ClockParams::default().blocks(0).check(),
            Err(ClockParamsError::Blocks(0))
        ));
        assert!(matches!(
            ClockParams::default()
                .window(Duration::from_millis(10))
                .blocks(20)
                .check(),
            Err(ClockParamsError::Blocks(20))
        ));
        assert!(matches!(
            ClockParams::default()
                .resync_threshold(Duration::from_secs(100))
                .check(),
            Err(ClockParamsError::ResyncThreshold(_))
        ));
        assert!(matches!(
            ClockParams::default()
                .sensor_latency(Duration::from_secs(2))
                .check(),
            Err(ClockParamsError::SensorLatency(_))
        ));
    }
}
