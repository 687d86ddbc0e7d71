//! Encoding and decoding of profile buffers, point by point, as the SDK converts them.
//!
//! One reflection of one point is a 16-byte big-endian record (2900 interface
//! specification, "Description of Profile Data Format"; libmescan
//! `convert_profile_2_values` / `convert_part_profile_2_values`):
//!
//! | bytes | content |
//! |-------|---------|
//! | 0–3   | `00` · width (10 bits) · maximum intensity (10 bits) · threshold (10 bits) |
//! | 4–5   | X raw (position along the line) |
//! | 6–7   | Z raw (distance) |
//! | 8–11  | moment 0 (integral intensity) |
//! | 12–15 | moment 1 |
//!
//! Millimetres, exactly as the SDK computes them in `double`:
//! `x = (raw_x − 32768) · scaling` and `z = (raw_z − 32768) · scaling + offset`, except
//! that the SDK returns `z = 0.0` for `raw_z == 0`, the sensor's "no reflection" value
//! ([`sdk_x_mm`], [`sdk_z_mm`]). [`decode_into`] reports such a point as `None`, and so
//! also every point whose X or Z bytes the trailer overwrote.
//!
//! A record whose first two bits are not `00` makes the SDK refuse the whole buffer
//! (`ERROR_PROFTRANS_WRONG_DATA_FORMAT`); [`decode_into`] does the same with
//! [`DecodeError::FormatBits`], checking the requested reflection wherever its first byte
//! is transmitted, as the SDK does.

use thiserror::Error;

use crate::layout::{
    BufferLayout, LayoutError, POINT_BYTES, RECORD_BYTES, Reflection, TRAILER_BYTES,
};
use crate::trailer::{Trailer, TrailerError};

/// A buffer that is not a profile of the given layout.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// The buffer is not the layout's length.
    #[error("profile buffer has {got} bytes, the layout needs {expected}")]
    Length {
        /// Bytes the layout needs.
        expected: usize,
        /// Bytes the buffer has.
        got: usize,
    },
    /// A record whose first two bits are not `00`; the SDK refuses the buffer.
    #[error("point {point}: record starts with bits {bits:#04b}, not 00 (garbled buffer)")]
    FormatBits {
        /// Index of the point in the profile.
        point: usize,
        /// The record's first two bits.
        bits: u8,
    },
    /// The trailer cannot be read.
    #[error("profile trailer: {0}")]
    Trailer(#[from] TrailerError),
    /// The layout cannot give the requested reflection's X and Z.
    #[error(transparent)]
    Layout(#[from] LayoutError),
}

/// Input the encoder cannot turn into a buffer of the layout.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EncodeError {
    /// Not one record per point of the profile.
    #[error("{got} point records for a layout of {expected} points per profile")]
    PointCount {
        /// Points per profile of the layout.
        expected: usize,
        /// Records given.
        got: usize,
    },
}

/// A measured point in the sensor frame: X across the laser line, Z the distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointMm {
    /// X in millimetres.
    pub x_mm: f64,
    /// Z (distance) in millimetres.
    pub z_mm: f64,
}

/// X in millimetres of a raw X word, as the SDK computes it.
pub fn sdk_x_mm(layout: &BufferLayout, raw: u16) -> f64 {
    f64::from(i32::from(raw) - 32768) * layout.model().scaling_mm()
}

/// Z in millimetres of a raw Z word, as the SDK computes it (0.0 for "no reflection").
pub fn sdk_z_mm(layout: &BufferLayout, raw: u16) -> f64 {
    if raw == 0 {
        0.0
    } else {
        f64::from(i32::from(raw) - 32768) * layout.model().scaling_mm()
            + layout.model().z_offset_mm()
    }
}

/// One reflection's 16-byte record, raw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RawRecord {
    /// Reflection width in pixels (10 bits; larger values saturate).
    pub width: u16,
    /// Maximum intensity (10 bits; larger values saturate).
    pub intensity: u16,
    /// Threshold in use (10 bits; larger values saturate).
    pub threshold: u16,
    /// X raw (position along the line).
    pub x: u16,
    /// 0 means no reflection.
    pub z: u16,
    /// Moment 0 (integral intensity).
    pub m0: u32,
    /// Moment 1.
    pub m1: u32,
}

impl RawRecord {
    /// The record of a point without reflection.
    pub const EMPTY: RawRecord = RawRecord {
        width: 0,
        intensity: 0,
        threshold: 0,
        x: 0,
        z: 0,
        m0: 0,
        m1: 0,
    };

    /// The record of a reflection at `(x_mm, z_mm)`, quantised to the nearest raw count;
    /// `None` when not finite or outside what the 16-bit words carry (Z raw 0 is reserved
    /// for "no reflection"). Width, intensity, threshold and moments are zero.
    pub fn from_mm(layout: &BufferLayout, x_mm: f64, z_mm: f64) -> Option<Self> {
        let per_mm = 1.0 / layout.model().scaling_mm();
        // Nearest count by truncating `v + 0.5` (positive here): no libm `round` call in
        // the emulator's per-point loop. NaN fails the range check.
        let raw = |v: f64, lo: f64| {
            let r = v * per_mm + 32768.5;
            (r >= lo && r < 65536.0).then_some(r as u16)
        };
        Some(RawRecord {
            x: raw(x_mm, 0.0)?,
            z: raw(z_mm - layout.model().z_offset_mm(), 1.0)?,
            ..RawRecord::EMPTY
        })
    }

    /// Bytes 0–7: flags, width, intensity, threshold, X, Z (one big-endian u64).
    fn head(&self) -> u64 {
        let ten = |v: u16| u64::from(v.min(1023));
        (ten(self.width) << 52)
            | (ten(self.intensity) << 42)
            | (ten(self.threshold) << 32)
            | (u64::from(self.x) << 16)
            | u64::from(self.z)
    }

    fn write_to(&self, out: &mut [u8]) {
        out[0..8].copy_from_slice(&self.head().to_be_bytes());
        out[8..12].copy_from_slice(&self.m0.to_be_bytes());
        out[12..16].copy_from_slice(&self.m1.to_be_bytes());
    }
}

/// A decoded profile: trailer and one entry per transmitted point.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedProfile {
    /// The profile's trailer.
    pub trailer: Trailer,
    /// Index in the profile of `points[0]` (the partial profile's start point).
    pub first_point: usize,
    /// `None`: no reflection, or overwritten by the trailer.
    pub points: Vec<Option<PointMm>>,
}

/// Decodes a buffer of `layout` into a new [`DecodedProfile`].
pub fn decode(
    layout: &BufferLayout,
    reflection: Reflection,
    buffer: &[u8],
) -> Result<DecodedProfile, DecodeError> {
    let mut points = Vec::with_capacity(layout.transmitted_points());
    let trailer = decode_into(layout, reflection, buffer, &mut points)?;
    Ok(DecodedProfile {
        trailer,
        first_point: layout.first_point(),
        points,
    })
}

/// Decodes a buffer of `layout` into `points` (cleared first; one entry per transmitted
/// point) and returns its trailer. On error `points` holds nothing of the buffer.
pub fn decode_into(
    layout: &BufferLayout,
    reflection: Reflection,
    buffer: &[u8],
    points: &mut Vec<Option<PointMm>>,
) -> Result<Trailer, DecodeError> {
    points.clear();
    let expected = layout.buffer_len();
    if buffer.len() != expected {
        return Err(DecodeError::Length {
            expected,
            got: buffer.len(),
        });
    }
    let (x_off, z_off) = layout.xz_offsets(reflection)?;
    let flag_off = layout.field_offset(RECORD_BYTES * usize::from(reflection.index()), 1);
    let trailer = Trailer::from_bytes(&buffer[expected - TRAILER_BYTES..])?;

    // Points whose X, Z (and flag) bytes all lie before the trailer: a prefix.
    let last_byte = x_off.max(z_off + 1).max(flag_off.unwrap_or(0));
    let stride = layout.point_stride();
    let intact = (expected - TRAILER_BYTES)
        .saturating_sub(last_byte)
        .div_ceil(stride);

    let scaling = layout.model().scaling_mm();
    let offset = layout.model().z_offset_mm();
    points.reserve(layout.transmitted_points());
    for (i, p) in buffer.chunks_exact(stride).take(intact).enumerate() {
        if let Some(f) = flag_off {
            let bits = p[f] >> 6;
            if bits != 0 {
                points.clear();
                return Err(DecodeError::FormatBits {
                    point: layout.first_point() + i,
                    bits,
                });
            }
        }
        let z = u16::from_be_bytes([p[z_off], p[z_off + 1]]);
        let x = u16::from_be_bytes([p[x_off], p[x_off + 1]]);
        points.push(point_mm(scaling, offset, x, z));
    }
    points.resize(layout.transmitted_points(), None);
    Ok(trailer)
}

/// The point of raw words `x` and `z` in millimetres, as the SDK computes them (`None`
/// for Z 0, no reflection), for a model's `scaling` and Z `offset`.
#[inline]
pub(crate) fn point_mm(scaling: f64, offset: f64, x: u16, z: u16) -> Option<PointMm> {
    (z != 0).then(|| PointMm {
        x_mm: f64::from(i32::from(x) - 32768) * scaling,
        z_mm: f64::from(i32::from(z) - 32768) * scaling + offset,
    })
}

/// Encodes one profile as the sensor sends it and appends it to `out`: `records` holds
/// the first reflection of every point of the profile (`layout.points()` of them; the
/// other reflections are sent empty), the transmitted window of each is written, and the
/// trailer overwrites the buffer's last 16 bytes. On error nothing is appended.
pub fn encode_into(
    layout: &BufferLayout,
    records: &[RawRecord],
    trailer: &Trailer,
    out: &mut Vec<u8>,
) -> Result<(), EncodeError> {
    if records.len() != usize::from(layout.points()) {
        return Err(EncodeError::PointCount {
            expected: usize::from(layout.points()),
            got: records.len(),
        });
    }
    let start = out.len();
    out.resize(start + layout.buffer_len(), 0);
    let window = layout.window_start()..layout.window_start() + layout.point_stride();
    let first = layout.first_point();
    let records = &records[first..first + layout.transmitted_points()];
    let chunks = out[start..].chunks_exact_mut(layout.point_stride());
    let mut point = [0u8; POINT_BYTES];
    if window == (0..8) {
        // layerguard's layout, the emulator's hot loop: one 8-byte store per point.
        for (chunk, r) in chunks.zip(records) {
            chunk.copy_from_slice(&r.head().to_be_bytes());
        }
    } else {
        for (chunk, r) in chunks.zip(records) {
            r.write_to(&mut point[..RECORD_BYTES]);
            chunk.copy_from_slice(&point[window.clone()]);
        }
    }
    let len = out.len();
    out[len - TRAILER_BYTES..].copy_from_slice(&trailer.to_bytes());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::{PartialProfile, ProfileConfig, SensorModel};
    use crate::trailer::CycleTime;

    fn lg(points: u16) -> BufferLayout {
        BufferLayout::layerguard(SensorModel::Sc29xx50, points).unwrap()
    }

    /// A 160-point buffer of the layerguard layout, built byte by byte from the documented
    /// record format rather than with the encoder.
    fn hand_built() -> Vec<u8> {
        let mut b = Vec::new();
        for i in 0..160u32 {
            // width 5, intensity 700, threshold 128 -> 00 0000000101 1010111100 0010000000
            let head: u32 = (5 << 20) | (700 << 10) | 128;
            b.extend_from_slice(&head.to_be_bytes());
            let (x, z): (u16, u16) = match i {
                0 => (32768, 32768),
                1 => (32768 + 500, 32768 - 2500),
                2 => (1234, 0),
                3 => (65535, 65535),
                _ => (30000 + i as u16, 40000),
            };
            b.extend_from_slice(&x.to_be_bytes());
            b.extend_from_slice(&z.to_be_bytes());
        }
        let trailer = [
            0x00, 0x00, 0x30, 0x39, 0x0A, 0x00, 0x10, 0x01, 0, 0, 0, 0, 0x0A, 0x00, 0x20, 0x02,
        ];
        let n = b.len();
        b[n - 16..].copy_from_slice(&trailer);
        b
    }

    #[test]
    fn hand_built_buffer_gives_the_documented_millimetres() {
        let l = lg(160);
        let p = decode(&l, Reflection::FIRST, &hand_built()).unwrap();
        assert_eq!(p.points.len(), 160);
        assert_eq!(
            p.points[0],
            Some(PointMm {
                x_mm: 0.0,
                z_mm: 95.0
            })
        );
        // x = 500 · 0.002 = 1.0, z = −2500 · 0.002 + 95 = 90.0
        let p1 = p.points[1].unwrap();
        assert!((p1.x_mm - 1.0).abs() < 1e-12 && (p1.z_mm - 90.0).abs() < 1e-12);
        assert_eq!(p.points[2], None, "raw Z 0 is no reflection");
        let p3 = p.points[3].unwrap();
        assert!((p3.x_mm - 65.534).abs() < 1e-9 && (p3.z_mm - 160.534).abs() < 1e-9);
        let p9 = p.points[9].unwrap();
        assert!((p9.x_mm - (30009.0 - 32768.0) * 0.002).abs() < 1e-12);
        assert!((p9.z_mm - ((40000.0 - 32768.0) * 0.002 + 95.0)).abs() < 1e-12);
        // The trailer overwrote the last two 8-byte points.
        assert!(p.points[157].is_some());
        assert_eq!(&p.points[158..], &[None, None]);
        assert_eq!(p.trailer.profile_counter(), 12345);
        // 0x0A001001: 5 s, 1 cycle, 1 tick; 0x0A002002: 5 s, 2 cycles, 2 ticks.
        assert_eq!(p.trailer.shutter_open(), CycleTime::new(5, 1, 1).unwrap());
        assert_eq!(p.trailer.shutter_close(), CycleTime::new(5, 2, 2).unwrap());
    }

    #[test]
    fn decode_matches_the_sdk_functions_point_by_point() {
        let l = lg(160);
        let b = hand_built();
        let p = decode(&l, Reflection::FIRST, &b).unwrap();
        for (i, got) in p.points.iter().enumerate().take(158) {
            let x = u16::from_be_bytes([b[i * 8 + 4], b[i * 8 + 5]]);
            let z = u16::from_be_bytes([b[i * 8 + 6], b[i * 8 + 7]]);
            let want = (z != 0).then(|| PointMm {
                x_mm: sdk_x_mm(&l, x),
                z_mm: sdk_z_mm(&l, z),
            });
            assert_eq!(*got, want, "point {i}");
        }
        assert_eq!(sdk_z_mm(&l, 0), 0.0);
    }

    #[test]
    fn encode_then_decode_round_trips_every_layout() {
        let full = BufferLayout::new(SensorModel::Sc29xx50, 320, ProfileConfig::Profile).unwrap();
        let xz_only = BufferLayout::new(
            SensorModel::Sc29xx50,
            320,
            ProfileConfig::Partial(PartialProfile {
                start_point: 40,
                start_point_data: 4,
                point_count: 200,
                point_data_width: 4,
            }),
        )
        .unwrap();
        for l in [lg(320), full, xz_only] {
            let records: Vec<RawRecord> = (0..320)
                .map(|i| {
                    if i % 7 == 3 {
                        RawRecord::EMPTY
                    } else {
                        RawRecord::from_mm(
                            &l,
                            -20.0 + 0.125 * f64::from(i),
                            80.0 + 0.01 * f64::from(i),
                        )
                        .unwrap()
                    }
                })
                .collect();
            let trailer = Trailer::new(
                99,
                CycleTime::from_nanos(1_000_000),
                CycleTime::from_nanos(1_100_000),
            );
            let mut buf = Vec::new();
            encode_into(&l, &records, &trailer, &mut buf).unwrap();
            assert_eq!(buf.len(), l.buffer_len());
            let p = decode(&l, Reflection::FIRST, &buf).unwrap();
            assert_eq!(p.trailer, trailer);
            let lost = match l.config() {
                ProfileConfig::Profile => 0,
                ProfileConfig::Partial(p) => TRAILER_BYTES / usize::from(p.point_data_width),
            };
            for (k, got) in p.points.iter().enumerate() {
                let i = k + l.first_point();
                if k >= p.points.len() - lost || i % 7 == 3 {
                    assert_eq!(*got, None, "point {i}");
                } else {
                    let g = got.unwrap();
                    assert!(
                        (g.x_mm - (-20.0 + 0.125 * i as f64)).abs() <= 0.001 + 1e-9,
                        "x {i}"
                    );
                    assert!(
                        (g.z_mm - (80.0 + 0.01 * i as f64)).abs() <= 0.001 + 1e-9,
                        "z {i}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_trailing_points_lost_are_those_libmescan_and_sam_xl_lose() {
        // A partial profile from byte 0 of `w` bytes per point: libmescan's
        // `convert_part_profile_2_values` converts the points that start before the last 16
        // bytes (`for (i = 0; i < N*W - 16; i += W)`); sam-xl's driver marks the last
        // `(16 + W - 1) / W` invalid; decoding drops the points whose X or Z bytes (4..8)
        // the trailer overwrote. At sam-xl's 8 bytes and at 16 the three agree. At other
        // widths sam-xl drops more than it must (12, 24, 32), and libmescan converts a
        // point the trailer overwrote (20): decoding keeps the intact ones only.
        let n = 640usize;
        for w in [8u16, 12, 16, 20, 24, 32] {
            let l = BufferLayout::new(
                SensorModel::Sc29xx50,
                n as u16,
                ProfileConfig::Partial(PartialProfile {
                    start_point: 0,
                    start_point_data: 0,
                    point_count: n as u16,
                    point_data_width: w,
                }),
            )
            .unwrap();
            let records: Vec<RawRecord> = (0..n)
                .map(|i| RawRecord::from_mm(&l, -10.0 + 0.03 * i as f64, 95.0).unwrap())
                .collect();
            let mut buf = Vec::new();
            encode_into(&l, &records, &Trailer::default(), &mut buf).unwrap();
            let kept = decode(&l, Reflection::FIRST, &buf)
                .unwrap()
                .points
                .iter()
                .filter(|p| p.is_some())
                .count();
            let w = usize::from(w);
            let trailer_at = n * w - TRAILER_BYTES;
            let intact = (0..n).filter(|k| k * w + 8 <= trailer_at).count();
            let libmescan = (0..n).filter(|k| k * w < trailer_at).count();
            let sam_xl = n - TRAILER_BYTES.div_ceil(w);
            assert_eq!(kept, intact, "width {w}");
            if w == 8 || w == 16 {
                assert_eq!((kept, kept), (libmescan, sam_xl), "width {w}");
                assert_eq!(n - kept, 16 / w);
            } else if w == 20 {
                assert_eq!(libmescan, kept + 1);
            } else {
                assert!(sam_xl < kept && kept == libmescan, "width {w}");
            }
        }
    }

    #[test]
    fn truncated_and_garbled_buffers_are_typed_errors() {
        let l = lg(160);
        let b = hand_built();
        assert_eq!(
            decode(&l, Reflection::FIRST, &b[..b.len() - 1]),
            Err(DecodeError::Length {
                expected: 1280,
                got: 1279
            })
        );
        assert!(matches!(
            decode(&l, Reflection::FIRST, &[]),
            Err(DecodeError::Length { .. })
        ));
        let mut garbled = b.clone();
        garbled[8 * 17] |= 0x80;
        assert_eq!(
            decode(&l, Reflection::FIRST, &garbled),
            Err(DecodeError::FormatBits {
                point: 17,
                bits: 0b10
            })
        );
        // Cycle fields out of the sensor's range are read, as the SDK reads them.
        let mut g = b.clone();
        let n = g.len();
        g[n - 10] = 0xFF;
        g[n - 11] = 0xFF;
        assert!(decode(&l, Reflection::FIRST, &g).is_ok());
        assert!(matches!(
            decode(&l, Reflection::new(2).unwrap(), &b),
            Err(DecodeError::Layout(LayoutError::ReflectionNotTransmitted(
                2
            )))
        ));
        let mut points = vec![Some(PointMm {
            x_mm: 1.0,
            z_mm: 1.0,
        })];
        assert!(decode_into(&l, Reflection::FIRST, &garbled, &mut points).is_err());
        assert!(points.is_empty(), "no stale points after an error");
    }

    #[test]
    fn out_of_range_points_do_not_encode() {
        let l = lg(160);
        assert!(RawRecord::from_mm(&l, 0.0, f64::NAN).is_none());
        assert!(
            RawRecord::from_mm(&l, 70.0, 95.0).is_none(),
            "x beyond 65.534 mm"
        );
        assert!(
            RawRecord::from_mm(&l, 0.0, 29.4).is_none(),
            "z below the first raw count"
        );
        let r = RawRecord::from_mm(&l, -65.536, 29.466).unwrap();
        assert_eq!((r.x, r.z), (0, 1));
        // Nearest raw count on both sides of zero.
        for (x, raw) in [
            (0.0011, 32769),
            (0.0009, 32768),
            (-0.0009, 32768),
            (-0.0011, 32767),
        ] {
            assert_eq!(RawRecord::from_mm(&l, x, 95.0).unwrap().x, raw, "{x}");
        }
        let mut buf = Vec::new();
        let t = Trailer::default();
        assert_eq!(
            encode_into(&l, &[RawRecord::EMPTY; 10], &t, &mut buf),
            Err(EncodeError::PointCount {
                expected: 160,
                got: 10
            })
        );
    }
}
