//! Container transmission: many profiles in one frame, each profile one row of
//! rearranged 16-bit fields (the 2900 interface specification, "Rearrangement of the
//! Profile Data"; libmescan `convert_rearranged_container_2_values`). The top profile
//! rates need it (see [`crate::timing`]).
//!
//! The rearrangement register (`0xf0f0080c`) says what a row holds:
//!
//! | bits | meaning |
//! |---|---|
//! | 0–8 | fields: z, x, threshold, intensity, width, moment 0 low/high, moment 1 low/high |
//! | 9 | loopback (not supported by the SDK's converter, refused here) |
//! | 10 | an empty field after the data, for the timestamp |
//! | 11 | the 16-byte trailer (counter and timestamps) in the row's last 16 bytes |
//! | 12–15 | points per profile: 7 → 160, 8 → 320, 9 → 640, 10 → 1280 |
//! | 17 | least significant byte first |
//! | 20–23 | stripes (reflections) 1–4 |
//!
//! A row is, per stripe, each field as `points` 16-bit words in the order of the bits,
//! then the empty field; the trailer overwrites the last 16 bytes. Z and X are the raw
//! words of the profile records (`0` Z: no reflection); the 10-bit fields are shifted up
//! by 6. The frame is `Mono16`, `row bytes / 2` pixels wide and one row per profile high.
//!
//! layerguard's container ([`ContainerLayout::layerguard`]): Z and X of the first stripe,
//! the empty field and the trailer: 6 bytes per point (7680 per 1280-point profile,
//! against 10 240 for its partial profile), and no point lost to the trailer.

use thiserror::Error;

use crate::codec::{DecodeError, PointMm, point_mm};
use crate::layout::{POINT_BYTES, RECORD_BYTES, Reflection, SensorModel, TRAILER_BYTES};
use crate::trailer::Trailer;

/// Field bits, in row order.
const FIELDS: u32 = 0x1FF;
const Z: u32 = 1 << 0;
const X: u32 = 1 << 1;
const LOOPBACK: u32 = 1 << 9;
const EMPTY_FOR_TIMESTAMP: u32 = 1 << 10;
const TIMESTAMP: u32 = 1 << 11;
const LSB_FIRST: u32 = 1 << 17;
const STRIPE_1: u32 = 1 << 20;

/// A rearrangement the SDK would refuse to convert, or that carries no profile.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ContainerError {
    /// The register's points code (bits 12-15) names no 29xx resolution.
    #[error("rearrangement {0:#010x}: points code {1} is not 7..=10 (160 to 1280 points)")]
    Points(u32, u32),
    /// The fields, stripes or timestamp bits give no decodable profile.
    #[error("rearrangement {0:#010x}: {1}")]
    Fields(u32, &'static str),
}

/// A validated rearrangement: what one container row holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ContainerLayout {
    model: SensorModel,
    register: u32,
    points: u16,
}

impl ContainerLayout {
    /// The layout of rearrangement register value `register`.
    pub fn new(model: SensorModel, register: u32) -> Result<Self, ContainerError> {
        let code = (register >> 12) & 0xF;
        let points = match code {
            7 => 160,
            8 => 320,
            9 => 640,
            10 => 1280,
            other => return Err(ContainerError::Points(register, other)),
        };
        let bad = |why| Err(ContainerError::Fields(register, why));
        if register & LOOPBACK != 0 {
            return bad("loopback is not supported");
        }
        if register & (Z | X) != (Z | X) {
            return bad("a profile needs its z and x fields");
        }
        if (register >> 20) & 0xF == 0 {
            return bad("no stripe (reflection) selected");
        }
        if register & TIMESTAMP == 0 {
            return bad("without the timestamp a row has no profile counter or time");
        }
        let layout = ContainerLayout {
            model,
            register,
            points,
        };
        if layout.row_bytes() < TRAILER_BYTES {
            return bad("a row is shorter than the 16-byte trailer");
        }
        Ok(layout)
    }

    /// layerguard's rearrangement at `points` per profile (see the module docs).
    pub fn layerguard(model: SensorModel, points: u16) -> Result<Self, ContainerError> {
        let code = match points {
            160 => 7,
            320 => 8,
            640 => 9,
            1280 => 10,
            _ => return Err(ContainerError::Points(0, 0)),
        };
        Self::new(
            model,
            Z | X | EMPTY_FOR_TIMESTAMP | TIMESTAMP | STRIPE_1 | (code << 12),
        )
    }

    /// The sensor model (scaling of the raw words).
    pub fn model(&self) -> SensorModel {
        self.model
    }

    /// The register value.
    pub fn register(&self) -> u32 {
        self.register
    }

    /// Points per profile.
    pub fn points(&self) -> u16 {
        self.points
    }

    fn fields(&self) -> usize {
        (self.register & FIELDS).count_ones() as usize
    }

    fn stripes(&self) -> usize {
        ((self.register >> 20) & 0xF).count_ones() as usize
    }

    fn lsb_first(&self) -> bool {
        self.register & LSB_FIRST != 0
    }

    /// Bytes of one field (one 16-bit word per point).
    fn field_bytes(&self) -> usize {
        2 * usize::from(self.points)
    }

    /// Bytes of one row (one profile).
    pub fn row_bytes(&self) -> usize {
        let empty = usize::from(self.register & EMPTY_FOR_TIMESTAMP != 0);
        (self.fields() * self.stripes() + empty) * self.field_bytes()
    }

    /// Width of the Mono16 frame, pixels.
    pub fn width_pixels(&self) -> usize {
        self.row_bytes() / 2
    }

    fn word(&self, v: u16) -> [u8; 2] {
        if self.lsb_first() {
            v.to_le_bytes()
        } else {
            v.to_be_bytes()
        }
    }

    fn read(&self, b: &[u8]) -> u16 {
        if self.lsb_first() {
            u16::from_le_bytes([b[0], b[1]])
        } else {
            u16::from_be_bytes([b[0], b[1]])
        }
    }

    /// Appends the row of one profile given as a full `PROFILE` buffer (`points × 64`
    /// bytes, its trailer in the last 16) to `out`: what the sensor's rearrangement
    /// does before it sends a container.
    pub fn encode_row(&self, profile: &[u8], out: &mut Vec<u8>) -> Result<(), DecodeError> {
        let n = usize::from(self.points);
        if profile.len() != n * POINT_BYTES {
            return Err(DecodeError::Length {
                expected: n * POINT_BYTES,
                got: profile.len(),
            });
        }
        let trailer: [u8; TRAILER_BYTES] = profile[profile.len() - TRAILER_BYTES..]
            .try_into()
            .map_err(|_| DecodeError::Length {
                expected: TRAILER_BYTES,
                got: 0,
            })?;
        let start = out.len();
        for stripe in (0..4).filter(|s| self.register & (STRIPE_1 << s) != 0) {
            for field in (0..9).filter(|f| self.register & (1 << f) != 0) {
                for p in profile.chunks_exact(POINT_BYTES) {
                    let r = &p[stripe * RECORD_BYTES..(stripe + 1) * RECORD_BYTES];
                    let head = u32::from_be_bytes([r[0], r[1], r[2], r[3]]);
                    let v = match field {
                        0 => u16::from_be_bytes([r[6], r[7]]),
                        1 => u16::from_be_bytes([r[4], r[5]]),
                        // threshold, intensity, width: 10 bits each, shifted up by 6.
                        2 => ((head & 0x3FF) as u16) << 6,
                        3 => (((head >> 10) & 0x3FF) as u16) << 6,
                        4 => (((head >> 20) & 0x3FF) as u16) << 6,
                        5 => u16::from_be_bytes([r[10], r[11]]),
                        6 => u16::from_be_bytes([r[8], r[9]]),
                        7 => u16::from_be_bytes([r[14], r[15]]),
                        _ => u16::from_be_bytes([r[12], r[13]]),
                    };
                    out.extend_from_slice(&self.word(v));
                }
            }
        }
        if self.register & EMPTY_FOR_TIMESTAMP != 0 {
            out.resize(out.len() + self.field_bytes(), 0);
        }
        let end = out.len();
        debug_assert_eq!(end - start, self.row_bytes());
        out[end - TRAILER_BYTES..].copy_from_slice(&trailer);
        Ok(())
    }

    /// Decodes one row into `points` (cleared first; one entry per point, `None` where
    /// Z is 0 or the trailer overwrote X or Z), as the SDK's converter computes them, and
    /// returns the row's trailer.
    pub fn decode_row_into(
        &self,
        reflection: Reflection,
        row: &[u8],
        points: &mut Vec<Option<PointMm>>,
    ) -> Result<Trailer, DecodeError> {
        points.clear();
        if row.len() != self.row_bytes() {
            return Err(DecodeError::Length {
                expected: self.row_bytes(),
                got: row.len(),
            });
        }
        let r = u32::from(reflection.index());
        if self.register & (STRIPE_1 << r) == 0 {
            return Err(DecodeError::Layout(
                crate::LayoutError::ReflectionNotTransmitted(reflection.index()),
            ));
        }
        let trailer = Trailer::from_bytes(&row[row.len() - TRAILER_BYTES..])?;
        let stripes_before = ((self.register >> 20) & ((1 << r) - 1)).count_ones() as usize;
        let stripe = stripes_before * self.fields() * self.field_bytes();
        let (z0, x0) = (stripe, stripe + self.field_bytes());
        let intact = row.len() - TRAILER_BYTES;
        let scaling = self.model.scaling_mm();
        let offset = self.model.z_offset_mm();
        points.reserve(usize::from(self.points));
        for i in 0..usize::from(self.points) {
            let (zi, xi) = (z0 + 2 * i, x0 + 2 * i);
            if zi + 2 > intact || xi + 2 > intact {
                points.push(None);
                continue;
            }
            let (x, z) = (self.read(&row[xi..]), self.read(&row[zi..]));
            points.push(point_mm(scaling, offset, x, z));
        }
        Ok(trailer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{RawRecord, decode_into, encode_into};
    use crate::layout::{BufferLayout, ProfileConfig};
    use crate::trailer::CycleTime;

    fn full_profile(points: u16) -> (BufferLayout, Vec<u8>) {
        let layout =
            BufferLayout::new(SensorModel::Sc29xx50, points, ProfileConfig::Profile).unwrap();
        let records: Vec<RawRecord> = (0..points)
            .map(|i| {
                if i % 7 == 0 {
                    RawRecord::default()
                } else {
                    RawRecord::from_mm(&layout, -20.0 + 0.03 * f64::from(i), 95.25).unwrap()
                }
            })
            .collect();
        let t = CycleTime::from_nanos(1_234_567_890);
        let mut buf = Vec::new();
        encode_into(&layout, &records, &Trailer::new(77, t, t), &mut buf).unwrap();
        (layout, buf)
    }

    #[test]
    fn a_container_row_decodes_to_the_profile_it_was_made_from() {
        let (layout, profile) = full_profile(640);
        let c = ContainerLayout::layerguard(SensorModel::Sc29xx50, 640).unwrap();
        assert_eq!(c.row_bytes(), 3 * 2 * 640);
        let mut row = Vec::new();
        c.encode_row(&profile, &mut row).unwrap();
        let (mut from_row, mut from_profile) = (Vec::new(), Vec::new());
        let t = c
            .decode_row_into(Reflection::FIRST, &row, &mut from_row)
            .unwrap();
        let t2 = decode_into(&layout, Reflection::FIRST, &profile, &mut from_profile).unwrap();
        assert_eq!(t, t2);
        assert_eq!(t.profile_counter(), 77);
        // The full profile's trailer overwrote the last point's fourth reflection only;
        // the row keeps every first reflection.
        assert_eq!(from_row, from_profile);
        assert_eq!(from_row.iter().filter(|p| p.is_none()).count(), 92);
    }

    #[test]
    fn least_significant_byte_first_and_no_empty_field() {
        let (_, profile) = full_profile(160);
        let c = ContainerLayout::new(SensorModel::Sc29xx50, 0x0012_7803).unwrap();
        assert_eq!(c.row_bytes(), 2 * 2 * 160);
        let mut row = Vec::new();
        c.encode_row(&profile, &mut row).unwrap();
        let mut pts = Vec::new();
        c.decode_row_into(Reflection::FIRST, &row, &mut pts)
            .unwrap();
        // The trailer overwrote the last 8 X words: those points are lost.
        assert!(pts[152..].iter().all(Option::is_none));
        assert!(pts[150].is_some());
    }

    #[test]
    fn unusable_rearrangements_are_refused() {
        let m = SensorModel::Sc29xx50;
        assert!(ContainerLayout::new(m, 0x0010_0803).is_err()); // points code 0
        assert!(ContainerLayout::new(m, 0x0010_A801).is_err()); // no x
        assert!(ContainerLayout::new(m, 0x0000_A803).is_err()); // no stripe
        assert!(ContainerLayout::new(m, 0x0010_A003).is_err()); // no timestamp
        assert!(ContainerLayout::new(m, 0x0010_AA03).is_err()); // loopback
        let c = ContainerLayout::layerguard(m, 1280).unwrap();
        let mut pts = Vec::new();
        assert!(matches!(
            c.decode_row_into(Reflection::FIRST, &[0; 100], &mut pts),
            Err(DecodeError::Length { .. })
        ));
        assert!(
            c.decode_row_into(
                Reflection::new(1).unwrap(),
                &vec![0; c.row_bytes()],
                &mut pts
            )
            .is_err()
        );
    }
}
