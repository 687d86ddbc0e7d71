//! layerguard's messages as ROS 2 messages: what a recording's ROS channels, and any ROS 2
//! tool, see of the cell.
//!
//! ROS's units and conventions: metres (layerguard's millimetres / 1000), quaternions
//! `x, y, z, w`, one frame `workpiece` (the part's frame, where every cloud and region is) with
//! the TCP as its child frame `tcp`. Topics are `/layerguard/<cell>/...`, the cell id made a
//! valid ROS name token (see [`ros_cell`]).

use layerguard_wire::msg::{
    Alert, CloudChunk, CommandReply, DefectReport, RegionKind, RobotCommand, RobotState,
    SegmentedWindow,
};
use layerguard_wire::{DecodeError, decode, points};

use crate::msgs::{self, Header, Marker, Pose, RosType, Shape, Time, Transform};

/// The frame of the clouds, the regions and the TCP pose.
pub const WORKPIECE_FRAME: &str = "workpiece";
/// The TCP's frame, a child of [`WORKPIECE_FRAME`].
pub const TCP_FRAME: &str = "tcp";

/// One ROS 2 message made from a layerguard message.
#[derive(Clone, Debug, PartialEq)]
pub struct RosMessage {
    /// Its topic, `/layerguard/<cell>/...` or `/tf`.
    pub topic: String,
    /// Its type.
    pub ty: RosType,
    /// Its CDR payload.
    pub cdr: Vec<u8>,
}

/// A cell id as a ROS name token: `-` becomes `_`, and one that starts with a digit gets a
/// `cell_` prefix (a ROS token starts with a letter or `_`). `cell-1` and `cell_1` map to the
/// same token, so a site recording both must give them ids that differ in more than that.
pub fn ros_cell(cell: &str) -> String {
    let token: String = cell
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if token.starts_with(|c: char| c.is_ascii_digit()) {
        format!("cell_{token}")
    } else {
        token
    }
}

/// The ROS topic of `path` (for example `cloud/segmented`) in `cell`.
pub fn ros_topic(cell: &str, path: &str) -> String {
    format!("/layerguard/{}/{path}", ros_cell(cell))
}

/// A header stamped `stamp_ns` in the workpiece frame.
pub fn header(stamp_ns: u64) -> Header {
    Header {
        stamp: Time::from_ns(stamp_ns),
        frame_id: WORKPIECE_FRAME.into(),
    }
}

/// A `PointCloud2` of packed millimetre `f32` triples (a wire message's `points`), in metres.
pub fn cloud(stamp_ns: u64, points_mm: &[u8]) -> Result<Vec<u8>, DecodeError> {
    let metres: Vec<[f32; 3]> = points::unpack_xyz(points_mm)?
        .iter()
        .map(|p| [p.x / 1000.0, p.y / 1000.0, p.z / 1000.0])
        .collect();
    Ok(msgs::point_cloud_xyz(&header(stamp_ns), &metres))
}

/// A `std_msgs/String` holding `v` as JSON.
pub fn json<T: serde::Serialize>(v: &T) -> Vec<u8> {
    // The wire types are plain data: serialising them to JSON cannot fail.
    msgs::string(&serde_json::to_string(v).unwrap_or_default())
}

/// The TCP of a robot sample as a `PoseStamped` and a `TFMessage` (`workpiece` → `tcp`).
pub fn tcp(s: &RobotState) -> (Vec<u8>, Vec<u8>) {
    let pose = tcp_pose(s);
    let h = header(s.header.stamp_ns);
    let tf = Transform {
        header: h.clone(),
        child_frame_id: TCP_FRAME.into(),
        pose,
    };
    (msgs::pose_stamped(&h, &pose), msgs::tf_message(&[tf]))
}

/// The ROS messages of one layerguard message published on `path` (the key after
/// `layerguard/<cell>/`) in `cell`. A path with no ROS form (the raw profiles, health) gives
/// none; bytes that do not decode as the path's message give the error.
pub fn to_ros(cell: &str, path: &str, payload: &[u8]) -> Result<Vec<RosMessage>, DecodeError> {
    let one = |p: &str, ty, cdr| RosMessage {
        topic: ros_topic(cell, p),
        ty,
        cdr,
    };
    Ok(match path {
        "cloud/workpiece" => {
            let c: CloudChunk = decode(payload)?;
            vec![one(
                path,
                RosType::PointCloud2,
                cloud(c.header.stamp_ns, &c.points)?,
            )]
        }
        "cloud/segmented" => {
            let w: SegmentedWindow = decode(payload)?;
            vec![one(
                path,
                RosType::PointCloud2,
                cloud(w.header.stamp_ns, &w.points)?,
            )]
        }
        "defects/report" => {
            let r: DefectReport = decode(payload)?;
            vec![
                one(
                    "defects/markers",
                    RosType::MarkerArray,
                    msgs::marker_array(&markers(&r)),
                ),
                one(path, RosType::String, json(&r)),
            ]
        }
        "robot/state" => {
            let (pose, tf) = tcp(&decode::<RobotState>(payload)?);
            vec![
                one("robot/tcp", RosType::PoseStamped, pose),
                RosMessage {
                    topic: "/tf".into(),
                    ty: RosType::TfMessage,
                    cdr: tf,
                },
            ]
        }
        "alerts" => vec![one(path, RosType::String, json(&decode::<Alert>(payload)?))],
        "robot/command" => vec![one(
            path,
            RosType::String,
            json(&decode::<RobotCommand>(payload)?),
        )],
        "robot/reply" => vec![one(
            path,
            RosType::String,
            json(&decode::<CommandReply>(payload)?),
        )],
        _ => Vec::new(),
    })
}

/// The TCP in the workpiece frame, metres.
pub fn tcp_pose(s: &RobotState) -> Pose {
    let [x, y, z] = s.tcp.translation;
    let [w, i, j, k] = s.tcp.rotation;
    Pose {
        position: [x / 1000.0, y / 1000.0, z / 1000.0],
        orientation: [i, j, k, w],
    }
}

/// Markers of a report's regions: a translucent box over each region's bounds (red for a
/// bulge, blue for a dent) and a label above it. Ids are unique per window and region, so a
/// viewer keeps every window's regions (the part's defect map) instead of replacing them.
pub fn markers(r: &DefectReport) -> Vec<Marker> {
    let h = header(r.header.stamp_ns);
    let mut out = Vec::with_capacity(r.regions.len() * 2);
    for (i, reg) in r.regions.iter().enumerate() {
        let (color, name) = match reg.kind {
            RegionKind::Bulge => ([0.9, 0.1, 0.1, 0.6], "bulge"),
            RegionKind::Dent => ([0.1, 0.3, 0.95, 0.6], "dent"),
        };
        let centre: [f64; 3] =
            std::array::from_fn(|a| (reg.bbox_min[a] + reg.bbox_max[a]) / 2000.0);
        // A flat region still gets a visible box: at least 0.1 mm on each side.
        let scale: [f64; 3] =
            std::array::from_fn(|a| ((reg.bbox_max[a] - reg.bbox_min[a]) / 1000.0).max(1e-4));
        // 1000 ids per window leave room for any region count a window can have.
        let id = i32::try_from((r.window % 2_000_000) * 1000 + (i as u64 % 500) * 2).unwrap_or(0);
        out.push(Marker {
            header: h.clone(),
            ns: "defects".into(),
            id,
            shape: Shape::Cube,
            pose: Pose {
                position: centre,
                ..Pose::IDENTITY
            },
            scale,
            color,
            text: String::new(),
        });
        let mut above = centre;
        above[2] += scale[2] / 2.0 + 0.002;
        out.push(Marker {
            header: h.clone(),
            ns: "defects".into(),
            id: id + 1,
            shape: Shape::Text,
            pose: Pose {
                position: above,
                ..Pose::IDENTITY
            },
            scale: [0.0, 0.0, 0.0015],
            color: [1.0, 1.0, 1.0, 1.0],
            text: format!(
                "{name} {:+.2} mm, {:.1} mm², window {}, layer {}",
                reg.max_deviation_mm, reg.area_mm2, r.window, r.layer
            ),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_ids_become_ros_tokens() {
        assert_eq!(ros_cell("cell-1"), "cell_1");
        assert_eq!(ros_cell("7a"), "cell_7a");
        assert_eq!(
            ros_topic("demo", "cloud/segmented"),
            "/layerguard/demo/cloud/segmented"
        );
    }

    #[test]
    fn what_does_not_decode_is_an_error_and_raw_profiles_have_no_ros_form() {
        assert!(to_ros("demo", "cloud/segmented", &[1, 2, 3]).is_err());
        assert!(
            to_ros("demo", "profiler/profile", &[])
                .expect("no ros form")
                .is_empty()
        );
    }
}
