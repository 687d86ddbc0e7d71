//! Buffer layouts: which bytes of a profile buffer belong to which point and field.
//!
//! The sensor measures every point as four reflections ("stripes") of one 16-byte record
//! each, 64 bytes per point. What it transmits depends on the profile configuration:
//!
//! - [`ProfileConfig::Profile`] (SDK `PROFILE = 1`): all 64 bytes of every point;
//!   `points × 64` bytes. The trailer overwrites the fourth reflection of the last point.
//! - [`ProfileConfig::Partial`] (SDK `PARTIAL_PROFILE = 5`): of the points
//!   `start_point .. start_point + point_count`, only the bytes
//!   `start_point_data .. start_point_data + point_data_width` of each 64-byte point;
//!   `point_count × point_data_width` bytes. The trailer overwrites the last
//!   `ceil(16 / point_data_width)` points.
//!
//! The configuration layerguard uses is [`BufferLayout::layerguard`]: a partial profile of
//! all points, bytes 0..8 of each (the first reflection's flag bits, width, maximum
//! intensity, threshold, X and Z). 1280 points take 10 240 bytes (20.5 MB/s at
//! 2000 profiles/s); the full profile would take 81 920 bytes (164 MB/s), above the
//! 400 Mbit/s a single sensor can send. Starting the window at byte 0 keeps the record's
//! leading `00` bits, which the SDK checks to reject a garbled buffer.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Bytes of one reflection's record.
pub const RECORD_BYTES: usize = 16;
/// Reflections (stripes) measured per point.
pub const REFLECTIONS: usize = 4;
/// Bytes of one point in the full profile.
pub const POINT_BYTES: usize = RECORD_BYTES * REFLECTIONS;
/// Bytes of the trailer (profile counter and timestamps) at the end of every buffer.
pub const TRAILER_BYTES: usize = 16;
/// Most points per profile of a scanCONTROL 29xx.
pub const MAX_POINTS: u16 = 1280;

/// A buffer layout that the SDK would refuse to convert.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum LayoutError {
    /// Points per profile that are not one of the four resolutions.
    #[error("{0} points per profile: a scanCONTROL 29xx measures 160, 320, 640 or 1280")]
    Points(u16),
    /// A partial profile the SDK refuses, and why.
    #[error("partial profile {0:?}: {1}")]
    Partial(PartialProfile, &'static str),
    /// A model code that is no known `TScannerType`.
    #[error("sensor model code {0} is not a scanCONTROL 29xx known to this crate")]
    UnknownModel(u16),
    /// A profile configuration code other than 1 or 5.
    #[error("profile configuration code {0} is not PROFILE (1) or PARTIAL_PROFILE (5)")]
    UnknownConfig(u8),
    /// A reflection whose X and Z bytes the layout does not transmit.
    #[error("reflection {0} is not in the transmitted bytes of this layout (need X and Z)")]
    ReflectionNotTransmitted(u8),
}

/// A scanCONTROL 29xx by measuring range, with the SDK's raw-to-millimetre scaling
/// (`get_scaling_and_offset_by_type` in libmescan, and the 2900 interface specification).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum SensorModel {
    /// scanCONTROL 29xx-10 (0.0005 mm per raw count).
    #[serde(rename = "29xx-10")]
    Sc29xx10,
    /// scanCONTROL 29xx-25 (0.001 mm per raw count).
    #[serde(rename = "29xx-25")]
    Sc29xx25,
    /// The sensor of the cell: scanCONTROL 2950-50.
    #[serde(rename = "29xx-50")]
    Sc29xx50,
    /// scanCONTROL 29xx-100 (0.005 mm per raw count).
    #[serde(rename = "29xx-100")]
    Sc29xx100,
}

impl SensorModel {
    /// The model's name, e.g. "scanCONTROL 29xx-50".
    pub const fn name(self) -> &'static str {
        match self {
            SensorModel::Sc29xx10 => "scanCONTROL 29xx-10",
            SensorModel::Sc29xx25 => "scanCONTROL 29xx-25",
            SensorModel::Sc29xx50 => "scanCONTROL 29xx-50",
            SensorModel::Sc29xx100 => "scanCONTROL 29xx-100",
        }
    }

    /// Millimetres per raw count, X and Z alike.
    pub const fn scaling_mm(self) -> f64 {
        match self {
            SensorModel::Sc29xx10 => 0.0005,
            SensorModel::Sc29xx25 => 0.001,
            SensorModel::Sc29xx50 => 0.002,
            SensorModel::Sc29xx100 => 0.005,
        }
    }

    /// Z of the raw value 32768, millimetres from the sensor.
    pub const fn z_offset_mm(self) -> f64 {
        match self {
            SensorModel::Sc29xx10 => 55.0,
            SensorModel::Sc29xx25 => 65.0,
            SensorModel::Sc29xx50 => 95.0,
            SensorModel::Sc29xx100 => 250.0,
        }
    }

    /// The SDK's `TScannerType` value, used as the model code in files and on the wire.
    pub const fn sdk_type(self) -> u16 {
        match self {
            SensorModel::Sc29xx25 => 3000,
            SensorModel::Sc29xx100 => 3001,
            SensorModel::Sc29xx50 => 3002,
            SensorModel::Sc29xx10 => 3003,
        }
    }

    /// The model of an SDK `TScannerType` value.
    pub fn from_sdk_type(code: u16) -> Result<Self, LayoutError> {
        match code {
            3000 => Ok(SensorModel::Sc29xx25),
            3001 => Ok(SensorModel::Sc29xx100),
            3002 => Ok(SensorModel::Sc29xx50),
            3003 => Ok(SensorModel::Sc29xx10),
            other => Err(LayoutError::UnknownModel(other)),
        }
    }
}

/// The SDK's `TPartialProfile`: which points, and which bytes of each point, are sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartialProfile {
    /// First transmitted point (multiple of 4).
    pub start_point: u16,
    /// First transmitted byte of each 64-byte point (multiple of 4).
    pub start_point_data: u16,
    /// Transmitted points (multiple of 4).
    pub point_count: u16,
    /// Transmitted bytes per point (multiple of 4).
    pub point_data_width: u16,
}

/// What the sensor transmits per profile (the SDK's `TProfileConfig`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProfileConfig {
    /// `PROFILE`: every byte of every point.
    Profile,
    /// `PARTIAL_PROFILE`: a window of points and of bytes per point.
    Partial(PartialProfile),
}

impl ProfileConfig {
    /// The SDK's `TProfileConfig` value.
    pub const fn sdk_code(&self) -> u8 {
        match self {
            ProfileConfig::Profile => 1,
            ProfileConfig::Partial(_) => 5,
        }
    }
}

/// Bytes of a layout record ([`BufferLayout::to_record`]).
pub const LAYOUT_RECORD_LEN: usize = 14;

/// A validated layout: sensor model, points per profile and profile configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BufferLayout {
    model: SensorModel,
    points: u16,
    config: ProfileConfig,
}

impl BufferLayout {
    /// A layout, checked as the SDK checks it before converting.
    pub fn new(
        model: SensorModel,
        points: u16,
        config: ProfileConfig,
    ) -> Result<Self, LayoutError> {
        check_points(points)?;
        if let ProfileConfig::Partial(p) = config {
            let bad = |why| Err(LayoutError::Partial(p, why));
            if p.point_count == 0 || p.point_data_width == 0 {
                return bad("point count and data width must not be 0");
            }
            if !p.point_count.is_multiple_of(4) || !p.start_point.is_multiple_of(4) {
                return bad("start point and point count must be multiples of 4");
            }
            if !p.point_data_width.is_multiple_of(4) || !p.start_point_data.is_multiple_of(4) {
                return bad("start point data and data width must be multiples of 4");
            }
            if usize::from(p.start_point_data) + usize::from(p.point_data_width) > POINT_BYTES {
                return bad("start point data + data width exceeds the 64 bytes of a point");
            }
            if u32::from(p.start_point) + u32::from(p.point_count) > u32::from(points) {
                return bad("start point + point count exceeds the points per profile");
            }
            if usize::from(p.point_count) * usize::from(p.point_data_width) < TRAILER_BYTES {
                return bad("the buffer is shorter than the 16-byte trailer");
            }
        }
        Ok(BufferLayout {
            model,
            points,
            config,
        })
    }

    /// The layout layerguard runs: all points, bytes 0..8 of each (first reflection's
    /// flags, width, intensity, threshold, X, Z). The trailer costs the last two points.
    pub fn layerguard(model: SensorModel, points: u16) -> Result<Self, LayoutError> {
        BufferLayout::new(
            model,
            points,
            ProfileConfig::Partial(PartialProfile {
                start_point: 0,
                start_point_data: 0,
                point_count: points,
                point_data_width: 8,
            }),
        )
    }

    /// The same configuration kind at another number of points per profile: a full
    /// profile stays full, a partial profile that covered every point keeps covering
    /// every point with the same byte window; any other partial window is kept as is
    /// (and must still fit).
    pub fn with_points(&self, points: u16) -> Result<Self, LayoutError> {
        let config = match self.config {
            ProfileConfig::Partial(p) if p.start_point == 0 && p.point_count == self.points => {
                ProfileConfig::Partial(PartialProfile {
                    point_count: points,
                    ..p
                })
            }
            other => other,
        };
        BufferLayout::new(self.model, points, config)
    }

    /// The layout as its 14-byte record, which the emulator link's status and the
    /// recording header both carry (little endian): the model's SDK type (u16), points per
    /// profile (u16), the configuration's SDK code (u8), one byte the container uses for
    /// itself (`spare`), then the partial window's start point, start point data, point
    /// count and data width (u16 each; 0 for a full profile).
    pub fn to_record(&self, spare: u8) -> [u8; LAYOUT_RECORD_LEN] {
        let p = match self.config {
            ProfileConfig::Profile => PartialProfile {
                start_point: 0,
                start_point_data: 0,
                point_count: 0,
                point_data_width: 0,
            },
            ProfileConfig::Partial(p) => p,
        };
        let mut r = [0u8; LAYOUT_RECORD_LEN];
        r[0..2].copy_from_slice(&self.model.sdk_type().to_le_bytes());
        r[2..4].copy_from_slice(&self.points.to_le_bytes());
        r[4] = self.config.sdk_code();
        r[5] = spare;
        for (i, v) in [
            p.start_point,
            p.start_point_data,
            p.point_count,
            p.point_data_width,
        ]
        .into_iter()
        .enumerate()
        {
            r[6 + 2 * i..8 + 2 * i].copy_from_slice(&v.to_le_bytes());
        }
        r
    }

    /// A layout from its record ([`BufferLayout::to_record`]), checked as [`BufferLayout::new`]
    /// checks it, with the record's spare byte.
    pub fn from_record(r: &[u8; LAYOUT_RECORD_LEN]) -> Result<(Self, u8), LayoutError> {
        let u16_at = |i: usize| u16::from_le_bytes([r[i], r[i + 1]]);
        let model = SensorModel::from_sdk_type(u16_at(0))?;
        let config = match r[4] {
            1 => ProfileConfig::Profile,
            5 => ProfileConfig::Partial(PartialProfile {
                start_point: u16_at(6),
                start_point_data: u16_at(8),
                point_count: u16_at(10),
                point_data_width: u16_at(12),
            }),
            other => return Err(LayoutError::UnknownConfig(other)),
        };
        Ok((BufferLayout::new(model, u16_at(2), config)?, r[5]))
    }

    /// The sensor model.
    pub fn model(&self) -> SensorModel {
        self.model
    }

    /// Points per profile the sensor measures (its resolution setting).
    pub fn points(&self) -> u16 {
        self.points
    }

    /// The profile configuration.
    pub fn config(&self) -> ProfileConfig {
        self.config
    }

    /// Index of the first transmitted point in the profile.
    pub fn first_point(&self) -> usize {
        match self.config {
            ProfileConfig::Profile => 0,
            ProfileConfig::Partial(p) => usize::from(p.start_point),
        }
    }

    /// Points the buffer carries.
    pub fn transmitted_points(&self) -> usize {
        match self.config {
            ProfileConfig::Profile => usize::from(self.points),
            ProfileConfig::Partial(p) => usize::from(p.point_count),
        }
    }

    /// Bytes of one point in the buffer.
    pub fn point_stride(&self) -> usize {
        match self.config {
            ProfileConfig::Profile => POINT_BYTES,
            ProfileConfig::Partial(p) => usize::from(p.point_data_width),
        }
    }

    /// Offset within the 64-byte point of the first transmitted byte.
    pub fn window_start(&self) -> usize {
        match self.config {
            ProfileConfig::Profile => 0,
            ProfileConfig::Partial(p) => usize::from(p.start_point_data),
        }
    }

    /// Bytes of one profile buffer, trailer included (it overwrites the end).
    pub fn buffer_len(&self) -> usize {
        self.transmitted_points() * self.point_stride()
    }

    /// Where, relative to the start of a point in the buffer, the given bytes of a
    /// 64-byte point are; `None` when the window does not carry all of them.
    pub(crate) fn field_offset(&self, point_offset: usize, len: usize) -> Option<usize> {
        let start = self.window_start();
        let end = start + self.point_stride();
        (point_offset >= start && point_offset + len <= end).then(|| point_offset - start)
    }

    /// Offsets (relative to a point's start in the buffer) of the X and Z words of a
    /// reflection, as needed for decoding.
    pub(crate) fn xz_offsets(&self, reflection: Reflection) -> Result<(usize, usize), LayoutError> {
        let base = RECORD_BYTES * usize::from(reflection.index());
        match (
            self.field_offset(base + 4, 2),
            self.field_offset(base + 6, 2),
        ) {
            (Some(x), Some(z)) => Ok((x, z)),
            _ => Err(LayoutError::ReflectionNotTransmitted(reflection.index())),
        }
    }
}

/// The points per profile a scanCONTROL 29xx measures: its four resolutions (transmission
/// modes 2 to 5; the SDK's `set_resolution` refuses any other with
/// `NOT_SUPPORTED_RESOLUTION`, and `get_resolutions` lists these).
pub const RESOLUTIONS: [u16; 4] = [1280, 640, 320, 160];

/// Checks points per profile against the sensor's four resolutions ([`RESOLUTIONS`]).
pub fn check_points(points: u16) -> Result<(), LayoutError> {
    if RESOLUTIONS.contains(&points) {
        Ok(())
    } else {
        Err(LayoutError::Points(points))
    }
}

/// One of the four reflections the sensor reports per point (0 = the first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Reflection(u8);

impl Reflection {
    /// The first reflection (index 0).
    pub const FIRST: Reflection = Reflection(0);

    /// Reflection `index` (0..=3), `None` beyond the fourth.
    pub fn new(index: u8) -> Option<Self> {
        (usize::from(index) < REFLECTIONS).then_some(Reflection(index))
    }

    /// Index of the reflection (0..=3).
    pub fn index(&self) -> u8 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_are_the_four_resolutions() {
        for p in [160, 320, 640, 1280] {
            assert!(check_points(p).is_ok(), "{p}");
        }
        // 480 and 1120 pass the SDK's check_resolution but no transmission mode has them.
        for p in [0, 80, 159, 161, 480, 960, 1000, 1120, 1440, 2048] {
            assert_eq!(check_points(p), Err(LayoutError::Points(p)));
        }
    }

    #[test]
    fn layerguard_layout_sizes() {
        let l = BufferLayout::layerguard(SensorModel::Sc29xx50, 1280).unwrap();
        assert_eq!(l.buffer_len(), 10_240);
        assert_eq!(l.transmitted_points(), 1280);
        assert_eq!(l.xz_offsets(Reflection::FIRST), Ok((4, 6)));
        assert_eq!(
            l.xz_offsets(Reflection::new(1).unwrap()),
            Err(LayoutError::ReflectionNotTransmitted(1))
        );
        let full = BufferLayout::new(SensorModel::Sc29xx50, 1280, ProfileConfig::Profile).unwrap();
        assert_eq!(full.buffer_len(), 81_920);
        assert_eq!(full.xz_offsets(Reflection::new(3).unwrap()), Ok((52, 54)));
    }

    #[test]
    fn partial_profiles_are_checked() {
        let ok = PartialProfile {
            start_point: 0,
            start_point_data: 4,
            point_count: 640,
            point_data_width: 4,
        };
        assert!(BufferLayout::new(SensorModel::Sc29xx50, 640, ProfileConfig::Partial(ok)).is_ok());
        let cases = [
            PartialProfile {
                point_count: 0,
                ..ok
            },
            PartialProfile {
                point_count: 6,
                ..ok
            },
            PartialProfile {
                start_point_data: 2,
                ..ok
            },
            PartialProfile {
                start_point_data: 60,
                point_data_width: 8,
                ..ok
            },
            PartialProfile {
                start_point: 4,
                ..ok
            },
        ];
        for p in cases {
            assert!(matches!(
                BufferLayout::new(SensorModel::Sc29xx50, 640, ProfileConfig::Partial(p)),
                Err(LayoutError::Partial(..))
            ));
        }
    }

    #[test]
    fn with_points_keeps_the_configuration() {
        let l = BufferLayout::layerguard(SensorModel::Sc29xx50, 1280).unwrap();
        let m = l.with_points(320).unwrap();
        assert_eq!(
            m,
            BufferLayout::layerguard(SensorModel::Sc29xx50, 320).unwrap()
        );
        assert!(l.with_points(100).is_err());
    }

    #[test]
    fn model_codes_round_trip() {
        for m in [
            SensorModel::Sc29xx10,
            SensorModel::Sc29xx25,
            SensorModel::Sc29xx50,
            SensorModel::Sc29xx100,
        ] {
            assert_eq!(SensorModel::from_sdk_type(m.sdk_type()), Ok(m));
        }
        assert_eq!(
            SensorModel::from_sdk_type(2002),
            Err(LayoutError::UnknownModel(2002))
        );
    }
}
