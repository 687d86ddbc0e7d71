//! The capture core: a raw buffer in, a stamped profile out. Decoding is the SDK's
//! conversion (`layerguard_scancontrol::decode_into` for a profile buffer, the container
//! converter for a container row); the stamp is the shutter time mapped
//! to the host clock (not the arrival time); the counter gives the lost profiles.

use layerguard_scancontrol::{
    ClockMapper, CounterStep, DecodeError, GapCounter, PointMm, Reflection, Transmission,
    ValidClockParams,
};

use crate::sensor::RawBuffer;

/// One profile ready to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct Captured {
    /// Acquisition time on the host clock, ns.
    pub acquisition_ns: u64,
    /// From acquisition to arrival, ns.
    pub latency_ns: u64,
    /// The sensor's profile counter.
    pub counter: u32,
    /// What the counter says about the stream.
    pub step: CounterStep,
    /// The clock mapping restarted at this profile.
    pub resynced: bool,
    /// Valid points `(x, z)`, mm, sensor frame, in order across the line.
    pub xz: Vec<[f32; 2]>,
}

/// Decoder, clock mapping and gap counting of one sensor stream.
pub struct Capture {
    transmission: Transmission,
    clock: ClockMapper,
    gaps: GapCounter,
    points: Vec<Option<PointMm>>,
}

impl Capture {
    /// A capture of profiles transmitted as `transmission`.
    pub fn new(transmission: Transmission, clock: ValidClockParams) -> Self {
        Self {
            transmission,
            clock: ClockMapper::new(clock),
            gaps: GapCounter::new(),
            points: Vec::new(),
        }
    }

    /// How the profiles arrive.
    pub fn transmission(&self) -> &Transmission {
        &self.transmission
    }

    /// The running gap totals.
    pub fn gaps(&self) -> &GapCounter {
        &self.gaps
    }

    /// Decodes and stamps one buffer. A truncated or garbled buffer is an error and
    /// changes nothing (the caller drops it and counts it).
    pub fn process(&mut self, raw: &RawBuffer) -> Result<Captured, DecodeError> {
        let trailer =
            self.transmission
                .decode_into(Reflection::FIRST, &raw.bytes, &mut self.points)?;
        let stamp = self.clock.map(&trailer, raw.arrival_ns);
        let step = self.gaps.observe(trailer.profile_counter());
        let xz = self
            .points
            .iter()
            .flatten()
            .map(|p| [p.x_mm as f32, p.z_mm as f32])
            .collect();
        Ok(Captured {
            acquisition_ns: stamp.acquisition_ns,
            latency_ns: stamp.latency_ns,
            counter: trailer.profile_counter(),
            step,
            resynced: stamp.resynced,
            xz,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use layerguard_scancontrol::{
        BufferLayout, ClockParams, CycleTime, RawRecord, SensorModel, Trailer, encode_into,
    };

    fn buffer(layout: &BufferLayout, counter: u32, t_ns: u64) -> Vec<u8> {
        let records: Vec<RawRecord> = (0..layout.points())
            .map(|i| {
                let x = -20.0 + 40.0 * f64::from(i) / f64::from(layout.points());
                // Every tenth point has no reflection.
                if i % 10 == 0 {
                    RawRecord::default()
                } else {
                    RawRecord::from_mm(layout, x, 95.5).expect("in range")
                }
            })
            .collect();
        let t = CycleTime::from_nanos(t_ns);
        let mut out = Vec::new();
        encode_into(layout, &records, &Trailer::new(counter, t, t), &mut out).expect("encodes");
        out
    }

    #[test]
    fn decodes_stamps_and_counts_gaps() {
        let layout = BufferLayout::layerguard(SensorModel::Sc29xx50, 160).expect("layout");
        let mut c = Capture::new(
            Transmission::Profile(layout),
            ClockParams::default().check().expect("clock"),
        );
        let host0 = 1_765_000_000_000_000_000u64;
        let a = c
            .process(&RawBuffer {
                arrival_ns: host0 + 1_000_000,
                bytes: buffer(&layout, 7, 0),
            })
            .expect("first");
        assert_eq!(a.step, CounterStep::First);
        assert!(a.xz.iter().all(|p| (p[1] - 95.5).abs() < 0.002));
        assert!(a.xz.len() < 160 && a.xz.len() >= 140, "{}", a.xz.len());
        // Profile 8 lost: 9 arrives 2 ms of sensor time later.
        let b = c
            .process(&RawBuffer {
                arrival_ns: host0 + 3_000_000,
                bytes: buffer(&layout, 9, 2_000_000),
            })
            .expect("third");
        assert_eq!(b.step, CounterStep::Missing(1));
        assert_eq!(c.gaps().missing(), 1);
        // Stamped from the sensor clock: 2 ms apart, not the arrival difference.
        assert_eq!(b.acquisition_ns - a.acquisition_ns, 2_000_000);
        assert!(b.acquisition_ns <= b.acquisition_ns + b.latency_ns);
    }

    #[test]
    fn a_truncated_buffer_is_an_error_and_changes_nothing() {
        let layout = BufferLayout::layerguard(SensorModel::Sc29xx50, 160).expect("layout");
        let mut c = Capture::new(
            Transmission::Profile(layout),
            ClockParams::default().check().expect("clock"),
        );
        let mut bytes = buffer(&layout, 1, 0);
        bytes.truncate(bytes.len() - 5);
        assert!(
            c.process(&RawBuffer {
                arrival_ns: 1,
                bytes
            })
            .is_err()
        );
        assert_eq!(c.gaps().received(), 0);
    }
}
