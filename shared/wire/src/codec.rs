//! The envelope and the only `encode`/`decode`.
//!
//! A payload is `version: u16 little-endian`, `kind: u8`, then the postcard encoding of the
//! message. The kind byte makes a message published on the wrong key a clear error rather
//! than a misread; the version lets a mixed deployment refuse what it cannot read.

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::msg;

/// Protocol version of this crate's messages. Bump on any change of a message's layout.
pub const PROTOCOL_VERSION: u16 = 2;

const ENVELOPE: usize = 3;

/// A message that can cross Zenoh.
pub trait Message: Serialize + DeserializeOwned {
    /// The kind byte of the envelope, unique per type.
    const KIND: u8;
    /// Type name for errors and metrics labels.
    const NAME: &'static str;
}

macro_rules! message {
    ($t:ty, $kind:expr, $name:expr) => {
        impl Message for $t {
            const KIND: u8 = $kind;
            const NAME: &'static str = $name;
        }
    };
}

message!(msg::RobotState, 1, "robot_state");
message!(msg::Profile, 2, "profile");
message!(msg::CloudChunk, 3, "cloud_chunk");
message!(msg::SegmentedWindow, 4, "segmented_window");
message!(msg::DefectReport, 5, "defect_report");
message!(msg::Alert, 6, "alert");
message!(msg::RobotCommand, 7, "robot_command");
message!(msg::CommandReply, 8, "command_reply");

/// Why bytes could not be decoded.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum DecodeError {
    /// Shorter than the envelope.
    #[error("payload of {0} bytes is shorter than the 3-byte envelope")]
    Truncated(usize),
    /// Another protocol version.
    #[error("protocol version {got} is not the supported version {expected}")]
    Version {
        /// Version in the payload.
        got: u16,
        /// Version of this build.
        expected: u16,
    },
    /// Another message type.
    #[error("payload holds message kind {got}, expected {expected} ({name})")]
    Kind {
        /// Kind in the payload.
        got: u8,
        /// Kind expected.
        expected: u8,
        /// Name of the type expected.
        name: &'static str,
    },
    /// The body is not a valid encoding of the type.
    #[error("malformed {name} body: {reason}")]
    Body {
        /// Name of the type expected.
        name: &'static str,
        /// postcard's reason.
        reason: String,
    },
    /// Bytes left over after the body.
    #[error("{extra} unexpected bytes after a {name} body")]
    Trailing {
        /// Name of the type.
        name: &'static str,
        /// Bytes left.
        extra: usize,
    },
    /// A packed point array whose length is not a multiple of its stride.
    #[error("point array of {len} bytes is not a multiple of {stride}")]
    PointArray {
        /// Length in bytes.
        len: usize,
        /// Bytes per point.
        stride: usize,
    },
}

/// Encodes `m` in its envelope.
pub fn encode<M: Message>(m: &M) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    out.push(M::KIND);
    // Serializing into a Vec cannot fail for these types: no maps with non-string keys, no
    // unsized sequences; an error here would be a bug in a message definition.
    match postcard::to_extend(m, out) {
        Ok(v) => v,
        Err(e) => unreachable!("postcard cannot fail to encode {}: {e}", M::NAME),
    }
}

/// Decodes a payload made by [`encode`].
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, DecodeError> {
    if bytes.len() < ENVELOPE {
        return Err(DecodeError::Truncated(bytes.len()));
    }
    let got = u16::from_le_bytes([bytes[0], bytes[1]]);
    if got != PROTOCOL_VERSION {
        return Err(DecodeError::Version {
            got,
            expected: PROTOCOL_VERSION,
        });
    }
    if bytes[2] != M::KIND {
        return Err(DecodeError::Kind {
            got: bytes[2],
            expected: M::KIND,
            name: M::NAME,
        });
    }
    let (m, rest) =
        postcard::take_from_bytes::<M>(&bytes[ENVELOPE..]).map_err(|e| DecodeError::Body {
            name: M::NAME,
            reason: e.to_string(),
        })?;
    if !rest.is_empty() {
        return Err(DecodeError::Trailing {
            name: M::NAME,
            extra: rest.len(),
        });
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::*;
    use crate::points::{pack_xyz, pack_xz};
    use nalgebra::Point3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn h(seq: u64) -> Header {
        Header {
            stamp_ns: 1_765_000_000_000_000_000 + seq,
            seq,
        }
    }

    fn region() -> DefectRegion {
        DefectRegion {
            kind: RegionKind::Bulge,
            centroid: [10.0, 20.0, 5.5],
            bbox_min: [8.0, 18.0, 5.2],
            bbox_max: [12.0, 22.0, 6.0],
            points: 420,
            max_deviation_mm: 0.6,
            area_mm2: 12.5,
            truncated: false,
        }
    }

    fn round_trip<M: Message + PartialEq + std::fmt::Debug>(m: M) {
        let bytes = encode(&m);
        assert_eq!(decode::<M>(&bytes).expect("decodes"), m);
        // Every strict prefix is an error, never a panic.
        for cut in 0..bytes.len() {
            assert!(
                decode::<M>(&bytes[..cut]).is_err(),
                "{} cut at {cut}",
                M::NAME
            );
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(matches!(
            decode::<M>(&longer),
            Err(DecodeError::Trailing { .. })
        ));
        let mut old = bytes;
        old[0] = old[0].wrapping_add(1);
        assert!(matches!(
            decode::<M>(&old),
            Err(DecodeError::Version { .. })
        ));
    }

    #[test]
    fn every_message_round_trips() {
        round_trip(RobotState {
            header: h(1),
            joints: [0.1, -0.2, 0.3, 0.0, 1.2, -3.1],
            positioner: Some([0.0, 1.57]),
            tcp: Pose {
                translation: [1.0, 2.0, 3.0],
                rotation: [0.0, 1.0, 0.0, 0.0],
            },
            motion: Motion::Moving,
            laser_on: true,
            laser_power: 0.9,
        });
        round_trip(Profile {
            header: h(2),
            counter: 77,
            points_per_profile: 1280,
            xz: pack_xz(&[[1.0, 95.0], [-1.0, 94.5]]),
        });
        round_trip(CloudChunk {
            header: h(3),
            profiles: vec![ProfileSpan {
                offset: 0,
                stamp_ns: 5,
                odometer_mm: 0.5,
            }],
            max_pose_gap_ns: 4_000_000,
            points: pack_xyz(&[Point3::new(1.0, 2.0, 3.0)]),
        });
        round_trip(SegmentedWindow {
            header: h(4),
            window: 9,
            oldest_stamp_ns: 1,
            odometer_mm: [0.0, 25.0],
            leading_edge: Some([[-20.0, 5.0, 10.0], [20.0, 5.0, 10.0]]),
            plane: [0.0, 0.0, 1.0, -5.0],
            substrate: Some([0.0, 0.0, 1.0, 0.0]),
            counts: StageCounts {
                input: 10,
                after_outliers: 9,
                after_voxel: 5,
                segmented: 4,
            },
            clean_ms: 12.5,
            archive: Some("/var/lib/layerguard/w9.pcd".into()),
            points: pack_xyz(&[Point3::new(0.0, 0.0, 5.0)]),
        });
        round_trip(DefectReport {
            header: h(5),
            window: 9,
            oldest_stamp_ns: 1,
            class: DefectClass::Bulge,
            regions: vec![region()],
            plane: [0.0, 0.0, 1.0, -5.0],
            layer: 20,
            model_version: "knn-1".into(),
            identify_ms: 3.0,
            surface_points: 1200,
        });
        round_trip(Alert {
            header: h(6),
            severity: Severity::Warning,
            kind: AlertKind::NoSurface { seconds: 12.5 },
            message: "nothing in view".into(),
        });
        round_trip(Alert {
            header: h(6),
            severity: Severity::Critical,
            kind: AlertKind::Defect {
                class: DefectClass::Wavy,
                window: 9,
                layer: 20,
                regions: vec![region()],
            },
            message: "wavy layer".into(),
        });
        round_trip(Alert {
            header: h(7),
            severity: Severity::Warning,
            kind: AlertKind::PipelineDown {
                services: vec!["inspector".into()],
            },
            message: "down".into(),
        });
        round_trip(RobotCommand {
            header: h(8),
            id: 3,
            requester: "alerting".into(),
            command: SafeCommand::Pause,
            reason: "bulge".into(),
        });
        round_trip(CommandReply {
            header: h(9),
            command_id: 3,
            requester: "alerting".into(),
            ok: true,
            detail: "9 1".into(),
        });
    }

    #[test]
    fn wrong_kind_is_a_typed_error() {
        let bytes = encode(&CommandReply {
            header: h(1),
            command_id: 1,
            requester: String::new(),
            ok: false,
            detail: String::new(),
        });
        assert!(matches!(
            decode::<RobotCommand>(&bytes),
            Err(DecodeError::Kind {
                got: 8,
                expected: 7,
                ..
            })
        ));
    }

    #[test]
    fn garbage_never_panics() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..2000 {
            let len = rng.gen_range(0..200);
            let mut bytes: Vec<u8> = (0..len).map(|_| rng.r#gen()).collect();
            if bytes.len() >= 3 && rng.gen_bool(0.5) {
                bytes[0..2].copy_from_slice(&PROTOCOL_VERSION.to_le_bytes());
                bytes[2] = rng.gen_range(1..=8);
            }
            let _ = decode::<RobotState>(&bytes);
            let _ = decode::<CloudChunk>(&bytes);
            let _ = decode::<Alert>(&bytes);
            let _ = decode::<RobotCommand>(&bytes);
        }
        assert_eq!(decode::<Profile>(&[]), Err(DecodeError::Truncated(0)));
    }

    #[test]
    fn a_command_cannot_ask_for_laser_on() {
        // The enum has four variants; any other variant index is a malformed body.
        let mut bytes = encode(&RobotCommand {
            header: h(1),
            id: 1,
            requester: "x".into(),
            command: SafeCommand::LaserOff,
            reason: String::new(),
        });
        // header (2 varints) + id + requester(len+1) -> the variant byte follows.
        let at = bytes.len() - 2;
        assert_eq!(bytes[at], 1);
        bytes[at] = 4;
        assert!(matches!(
            decode::<RobotCommand>(&bytes),
            Err(DecodeError::Body { .. })
        ));
    }
}
