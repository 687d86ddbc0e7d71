//! Profile recordings: the raw buffers as the sensor sent them, each with the host time it
//! arrived, so that a replay decodes and stamps (through [`crate::clock`]) exactly the
//! profiles of the live run.
//!
//! # File format (version 1)
//!
//! All integers little-endian. A 32-byte header:
//!
//! | offset | size | field |
//! |--------|------|-------|
//! | 0      | 8    | magic `LGSCPROF` |
//! | 8      | 2    | format version, 1 |
//! | 10     | 2    | header length in bytes, 32 |
//! | 12     | 2    | sensor model, SDK `TScannerType` (3002 = scanCONTROL 29xx-50) |
//! | 14     | 2    | points per profile |
//! | 16     | 1    | profile configuration, SDK `TProfileConfig` (1 = PROFILE, 5 = PARTIAL_PROFILE) |
//! | 17     | 1    | 0 |
//! | 18     | 8    | partial profile: start point, start point data, point count, point data width (u16 each; 0 for PROFILE) |
//! | 26     | 2    | sensor latency (shutter close to the buffer leaving the sensor), units of 10 µs; 0 if unknown |
//! | 28     | 4    | buffer length in bytes (must match the layout) |
//!
//! then records until the end of the file, each
//!
//! | size | field |
//! |------|-------|
//! | 8    | host arrival time, ns since the UNIX epoch (u64) |
//! | buffer length | the profile buffer, bytes as received (big-endian sensor layout) |
//!
//! One file has one layout; a change of points per profile starts a new file. The file
//! ends cleanly only at a record boundary: anything else is [`RecordingError::Truncated`].

use std::io::{self, Read, Write};

use thiserror::Error;

use crate::layout::{BufferLayout, LAYOUT_RECORD_LEN, LayoutError};

/// First bytes of every recording.
pub const MAGIC: [u8; 8] = *b"LGSCPROF";
/// The format version this crate writes and reads.
pub const VERSION: u16 = 1;
const HEADER_LEN: usize = 32;
const STAMP_LEN: usize = 8;

/// A recording that cannot be written or read.
#[derive(Debug, Error)]
pub enum RecordingError {
    /// Reading or writing the underlying stream failed.
    #[error("recording I/O: {0}")]
    Io(#[from] io::Error),
    /// The file does not start with [`MAGIC`] (the bytes found).
    #[error("not a layerguard profile recording (magic {0:02x?})")]
    Magic([u8; 8]),
    /// A format version other than [`VERSION`].
    #[error("recording format version {0}; this build reads version {VERSION}")]
    Version(u16),
    /// A header whose length fields are inconsistent, and how.
    #[error("recording header: {0}")]
    Header(String),
    /// A header whose layout the SDK would refuse.
    #[error("recording header: {0}")]
    Layout(#[from] LayoutError),
    /// The file ends inside the header or a record.
    #[error("recording truncated in {what} (record {record}): {have} of {need} bytes")]
    Truncated {
        /// The part cut short: the header, a record's time or a record's buffer.
        what: &'static str,
        /// Index of the record cut short (from 0).
        record: u64,
        /// Bytes present.
        have: usize,
        /// Bytes the part needs.
        need: usize,
    },
    /// A buffer to write that is not the layout's length.
    #[error("record of {got} bytes in a recording of {expected}-byte buffers")]
    BufferLength {
        /// Bytes of the layout's buffers.
        expected: usize,
        /// Bytes of the buffer given.
        got: usize,
    },
}

fn header_bytes(layout: &BufferLayout, latency: std::time::Duration) -> [u8; HEADER_LEN] {
    let mut h = [0u8; HEADER_LEN];
    h[0..8].copy_from_slice(&MAGIC);
    h[8..10].copy_from_slice(&VERSION.to_le_bytes());
    h[10..12].copy_from_slice(&(HEADER_LEN as u16).to_le_bytes());
    h[12..26].copy_from_slice(&layout.to_record(0));
    let latency_10us = u16::try_from(latency.as_micros() / 10).unwrap_or(u16::MAX);
    h[26..28].copy_from_slice(&latency_10us.to_le_bytes());
    let len = u32::try_from(layout.buffer_len()).unwrap_or(u32::MAX);
    h[28..32].copy_from_slice(&len.to_le_bytes());
    h
}

fn parse_header(
    h: &[u8; HEADER_LEN],
) -> Result<(BufferLayout, std::time::Duration), RecordingError> {
    let u16_at = |i: usize| u16::from_le_bytes([h[i], h[i + 1]]);
    let mut magic = [0u8; 8];
    magic.copy_from_slice(&h[0..8]);
    if magic != MAGIC {
        return Err(RecordingError::Magic(magic));
    }
    if u16_at(8) != VERSION {
        return Err(RecordingError::Version(u16_at(8)));
    }
    if usize::from(u16_at(10)) != HEADER_LEN {
        return Err(RecordingError::Header(format!(
            "header length {} (expected {HEADER_LEN})",
            u16_at(10)
        )));
    }
    let mut record = [0u8; LAYOUT_RECORD_LEN];
    record.copy_from_slice(&h[12..26]);
    let (layout, _) = BufferLayout::from_record(&record)?;
    let len = u32::from_le_bytes([h[28], h[29], h[30], h[31]]);
    if usize::try_from(len).ok() != Some(layout.buffer_len()) {
        return Err(RecordingError::Header(format!(
            "buffer length {len} does not match the layout's {}",
            layout.buffer_len()
        )));
    }
    let latency = std::time::Duration::from_micros(10 * u64::from(u16_at(26)));
    Ok((layout, latency))
}

/// Writes a recording: the header at creation, then one record per buffer.
pub struct RecordingWriter<W: Write> {
    inner: W,
    layout: BufferLayout,
    records: u64,
}

impl<W: Write> RecordingWriter<W> {
    /// Starts a recording of `layout` buffers (wrap files in a `BufWriter`).
    pub fn new(inner: W, layout: BufferLayout) -> Result<Self, RecordingError> {
        Self::with_latency(inner, layout, std::time::Duration::ZERO)
    }

    /// Starts a recording that also keeps the sensor's latency, so that a replay stamps its
    /// profiles as the live capture did (10 µs resolution).
    pub fn with_latency(
        mut inner: W,
        layout: BufferLayout,
        latency: std::time::Duration,
    ) -> Result<Self, RecordingError> {
        inner.write_all(&header_bytes(&layout, latency))?;
        Ok(RecordingWriter {
            inner,
            layout,
            records: 0,
        })
    }

    /// Appends one buffer with the host time it arrived.
    pub fn write(&mut self, arrival_ns: u64, buffer: &[u8]) -> Result<(), RecordingError> {
        if buffer.len() != self.layout.buffer_len() {
            return Err(RecordingError::BufferLength {
                expected: self.layout.buffer_len(),
                got: buffer.len(),
            });
        }
        self.inner.write_all(&arrival_ns.to_le_bytes())?;
        self.inner.write_all(buffer)?;
        self.records += 1;
        Ok(())
    }

    /// The layout of every buffer in this recording.
    pub fn layout(&self) -> &BufferLayout {
        &self.layout
    }

    /// Records written so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Flushes and returns the inner writer.
    pub fn finish(mut self) -> Result<W, RecordingError> {
        self.inner.flush()?;
        Ok(self.inner)
    }
}

/// One recorded profile.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Record {
    /// Host arrival time, ns since the UNIX epoch.
    pub arrival_ns: u64,
    /// The profile buffer, bytes as received.
    pub buffer: Vec<u8>,
}

/// Reads a recording record by record (wrap files in a `BufReader`).
pub struct RecordingReader<R: Read> {
    inner: R,
    layout: BufferLayout,
    latency: std::time::Duration,
    records: u64,
}

/// Reads up to `buf.len()` bytes; fewer only at the end of the input.
fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

impl<R: Read> RecordingReader<R> {
    /// Reads and checks the header.
    pub fn new(mut inner: R) -> Result<Self, RecordingError> {
        let mut h = [0u8; HEADER_LEN];
        let n = read_full(&mut inner, &mut h)?;
        if n < HEADER_LEN {
            return Err(RecordingError::Truncated {
                what: "the header",
                record: 0,
                have: n,
                need: HEADER_LEN,
            });
        }
        let (layout, latency) = parse_header(&h)?;
        Ok(RecordingReader {
            inner,
            layout,
            latency,
            records: 0,
        })
    }

    /// The layout of every buffer in this recording.
    pub fn layout(&self) -> &BufferLayout {
        &self.layout
    }

    /// The sensor latency the live capture used (zero if the recording does not say).
    pub fn latency(&self) -> std::time::Duration {
        self.latency
    }

    /// Reads the next record's buffer into `buffer` and returns its arrival time;
    /// `Ok(None)` at the clean end of the recording.
    pub fn read_into(&mut self, buffer: &mut Vec<u8>) -> Result<Option<u64>, RecordingError> {
        let mut stamp = [0u8; STAMP_LEN];
        let n = read_full(&mut self.inner, &mut stamp)?;
        if n == 0 {
            return Ok(None);
        }
        if n < STAMP_LEN {
            return Err(RecordingError::Truncated {
                what: "a record's time",
                record: self.records,
                have: n,
                need: STAMP_LEN,
            });
        }
        let need = self.layout.buffer_len();
        buffer.resize(need, 0);
        let n = read_full(&mut self.inner, buffer)?;
        if n < need {
            buffer.clear();
            return Err(RecordingError::Truncated {
                what: "a record's buffer",
                record: self.records,
                have: n,
                need,
            });
        }
        self.records += 1;
        Ok(Some(u64::from_le_bytes(stamp)))
    }

    /// Records read so far.
    pub fn records(&self) -> u64 {
        self.records
    }
}

impl<R: Read> Iterator for RecordingReader<R> {
    type Item = Result<Record, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        let mut buffer = Vec::new();
        self.read_into(&mut buffer)
            .transpose()
            .map(|r| r.map(|arrival_ns| Record { arrival_ns, buffer }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ClockMapper;
    use crate::codec::{RawRecord, decode, encode_into};
    use crate::layout::Reflection;
    use crate::layout::SensorModel;
    use crate::trailer::{CycleTime, Trailer};

    fn layout() -> BufferLayout {
        BufferLayout::layerguard(SensorModel::Sc29xx50, 320).unwrap()
    }

    /// Twenty encoded profiles with arrival times, as a live run would record them.
    fn live_run() -> Vec<(u64, Vec<u8>)> {
        let l = layout();
        (0..20u64)
            .map(|k| {
                let records: Vec<RawRecord> = (0..320)
                    .map(|i| {
                        RawRecord::from_mm(&l, f64::from(i) * 0.1 - 16.0, 90.0 + (k as f64) * 0.01)
                            .unwrap()
                    })
                    .collect();
                let sensor = 5_000_000_000 + k * 500_000;
                let t = Trailer::new(
                    k as u32,
                    CycleTime::from_nanos(sensor - 100_000),
                    CycleTime::from_nanos(sensor),
                );
                let mut buf = Vec::new();
                encode_into(&l, &records, &t, &mut buf).unwrap();
                (
                    1_780_000_000_000_000_000 + k * 500_000 + 300_000 + (k % 3) * 70_000,
                    buf,
                )
            })
            .collect()
    }

    fn recorded(run: &[(u64, Vec<u8>)]) -> Vec<u8> {
        let mut w = RecordingWriter::new(Vec::new(), layout()).unwrap();
        for (t, b) in run {
            w.write(*t, b).unwrap();
        }
        assert_eq!(w.records(), run.len() as u64);
        w.finish().unwrap()
    }

    #[test]
    fn the_sensor_latency_is_kept() {
        let layout = BufferLayout::layerguard(SensorModel::Sc29xx50, 160).expect("layout");
        let w = RecordingWriter::with_latency(
            Vec::new(),
            layout,
            std::time::Duration::from_micros(6000),
        )
        .expect("writer");
        let bytes = w.finish().expect("finish");
        let r = RecordingReader::new(&bytes[..]).expect("reader");
        assert_eq!(r.latency(), std::time::Duration::from_micros(6000));
    }

    #[test]
    fn a_recorded_file_replays_the_same_profiles() {
        let run = live_run();
        let file = recorded(&run);
        assert_eq!(file.len(), 32 + run.len() * (8 + 2560));

        let mut live_clock = ClockMapper::new(Default::default());
        let mut replay_clock = ClockMapper::new(Default::default());
        let reader = RecordingReader::new(file.as_slice()).unwrap();
        assert_eq!(*reader.layout(), layout());
        let mut n = 0;
        for (rec, (t, b)) in reader.zip(&run) {
            let rec = rec.unwrap();
            assert_eq!((rec.arrival_ns, &rec.buffer), (*t, b));
            let live = decode(&layout(), Reflection::FIRST, b).unwrap();
            let replayed = decode(&layout(), Reflection::FIRST, &rec.buffer).unwrap();
            assert_eq!(live, replayed);
            assert_eq!(
                live_clock.map(&live.trailer, *t),
                replay_clock.map(&replayed.trailer, rec.arrival_ns)
            );
            n += 1;
        }
        assert_eq!(n, run.len());
    }

    #[test]
    fn a_truncated_recording_is_a_clear_error() {
        let run = live_run();
        let file = recorded(&run);
        // Cut inside the third record's buffer, inside its stamp, and inside the header.
        let cuts = [
            (32 + 2 * 2568 + 100, "a record's buffer", 2),
            (32 + 2568 + 3, "a record's time", 1),
            (20, "the header", 0),
        ];
        for (cut, what_expected, record_expected) in cuts {
            let result: Result<Vec<Record>, RecordingError> =
                RecordingReader::new(&file[..cut]).and_then(|r| r.collect());
            match result {
                Err(RecordingError::Truncated { what, record, .. }) => {
                    assert_eq!(
                        (what, record),
                        (what_expected, record_expected),
                        "cut at {cut}"
                    );
                }
                other => panic!("cut at {cut}: expected a truncation error, got {other:?}"),
            }
        }
        // Cut exactly at a record boundary: a shorter but valid recording.
        let ok: Vec<Record> = RecordingReader::new(&file[..32 + 5 * 2568])
            .unwrap()
            .map(Result::unwrap)
            .collect();
        assert_eq!(ok.len(), 5);
    }

    #[test]
    fn bad_headers_and_wrong_buffers_are_rejected() {
        let file = recorded(&live_run());
        let mut bad = file.clone();
        bad[0] = b'X';
        assert!(matches!(
            RecordingReader::new(bad.as_slice()),
            Err(RecordingError::Magic(_))
        ));
        let mut bad = file.clone();
        bad[8] = 9;
        assert!(matches!(
            RecordingReader::new(bad.as_slice()),
            Err(RecordingError::Version(9))
        ));
        let mut bad = file.clone();
        bad[14] = 100; // 356 points per profile
        assert!(matches!(
            RecordingReader::new(bad.as_slice()),
            Err(RecordingError::Layout(_))
        ));
        let mut bad = file.clone();
        bad[28] ^= 1;
        assert!(matches!(
            RecordingReader::new(bad.as_slice()),
            Err(RecordingError::Header(_))
        ));
        let mut w = RecordingWriter::new(Vec::new(), layout()).unwrap();
        assert!(matches!(
            w.write(0, &[0u8; 10]),
            Err(RecordingError::BufferLength {
                expected: 2560,
                got: 10
            })
        ));
    }
}
