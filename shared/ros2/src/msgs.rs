//! The ROS 2 message types layerguard publishes, as Humble (and Jazzy) define them: their
//! `.msg` text for an MCAP schema (encoding `ros2msg`) and their CDR encoders.
//!
//! A schema is the root type's definition followed by each type it uses, each after a line of
//! 80 `=` and `MSG: package/Type`, as rosbag2's MCAP storage writes them. The field lists are
//! those of `rosbags`' Humble type store; `tests/e2e/recording.rs` decodes these encoders'
//! bytes with it.

use crate::cdr::CdrWriter;

/// One message definition: its name, its `.msg` text, and the types its fields use.
struct Def {
    name: &'static str,
    text: &'static str,
    uses: &'static [&'static str],
}

const DEFS: &[Def] = &[
    Def {
        name: "builtin_interfaces/Time",
        text: "int32 sec\nuint32 nanosec\n",
        uses: &[],
    },
    Def {
        name: "builtin_interfaces/Duration",
        text: "int32 sec\nuint32 nanosec\n",
        uses: &[],
    },
    Def {
        name: "std_msgs/Header",
        text: "builtin_interfaces/Time stamp\nstring frame_id\n",
        uses: &["builtin_interfaces/Time"],
    },
    Def {
        name: "std_msgs/String",
        text: "string data\n",
        uses: &[],
    },
    Def {
        name: "std_msgs/ColorRGBA",
        text: "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
        uses: &[],
    },
    Def {
        name: "sensor_msgs/PointField",
        text: "uint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\nuint8 INT32=5\n\
               uint8 UINT32=6\nuint8 FLOAT32=7\nuint8 FLOAT64=8\n\
               string name\nuint32 offset\nuint8 datatype\nuint32 count\n",
        uses: &[],
    },
    Def {
        name: "sensor_msgs/PointCloud2",
        text: "std_msgs/Header header\nuint32 height\nuint32 width\n\
               sensor_msgs/PointField[] fields\nbool is_bigendian\nuint32 point_step\n\
               uint32 row_step\nuint8[] data\nbool is_dense\n",
        uses: &["std_msgs/Header", "sensor_msgs/PointField"],
    },
    Def {
        name: "sensor_msgs/CompressedImage",
        text: "std_msgs/Header header\nstring format\nuint8[] data\n",
        uses: &["std_msgs/Header"],
    },
    Def {
        name: "geometry_msgs/Point",
        text: "float64 x\nfloat64 y\nfloat64 z\n",
        uses: &[],
    },
    Def {
        name: "geometry_msgs/Vector3",
        text: "float64 x\nfloat64 y\nfloat64 z\n",
        uses: &[],
    },
    Def {
        name: "geometry_msgs/Quaternion",
        text: "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
        uses: &[],
    },
    Def {
        name: "geometry_msgs/Pose",
        text: "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
        uses: &["geometry_msgs/Point", "geometry_msgs/Quaternion"],
    },
    Def {
        name: "geometry_msgs/PoseStamped",
        text: "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
        uses: &["std_msgs/Header", "geometry_msgs/Pose"],
    },
    Def {
        name: "geometry_msgs/Transform",
        text: "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
        uses: &["geometry_msgs/Vector3", "geometry_msgs/Quaternion"],
    },
    Def {
        name: "geometry_msgs/TransformStamped",
        text: "std_msgs/Header header\nstring child_frame_id\n\
               geometry_msgs/Transform transform\n",
        uses: &["std_msgs/Header", "geometry_msgs/Transform"],
    },
    Def {
        name: "tf2_msgs/TFMessage",
        text: "geometry_msgs/TransformStamped[] transforms\n",
        uses: &["geometry_msgs/TransformStamped"],
    },
    Def {
        name: "visualization_msgs/UVCoordinate",
        text: "float32 u\nfloat32 v\n",
        uses: &[],
    },
    Def {
        name: "visualization_msgs/MeshFile",
        text: "string filename\nuint8[] data\n",
        uses: &[],
    },
    Def {
        name: "visualization_msgs/Marker",
        text: "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\n\
               int32 LINE_STRIP=4\nint32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\n\
               int32 POINTS=8\nint32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\n\
               int32 TRIANGLE_LIST=11\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\n\
               int32 DELETEALL=3\n\
               std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n\
               geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\n\
               std_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\n\
               bool frame_locked\ngeometry_msgs/Point[] points\n\
               std_msgs/ColorRGBA[] colors\nstring texture_resource\n\
               sensor_msgs/CompressedImage texture\n\
               visualization_msgs/UVCoordinate[] uv_coordinates\nstring text\n\
               string mesh_resource\nvisualization_msgs/MeshFile mesh_file\n\
               bool mesh_use_embedded_materials\n",
        uses: &[
            "std_msgs/Header",
            "geometry_msgs/Pose",
            "geometry_msgs/Vector3",
            "std_msgs/ColorRGBA",
            "builtin_interfaces/Duration",
            "geometry_msgs/Point",
            "sensor_msgs/CompressedImage",
            "visualization_msgs/UVCoordinate",
            "visualization_msgs/MeshFile",
        ],
    },
    Def {
        name: "visualization_msgs/MarkerArray",
        text: "visualization_msgs/Marker[] markers\n",
        uses: &["visualization_msgs/Marker"],
    },
];

/// A ROS 2 message type layerguard writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RosType {
    /// `sensor_msgs/msg/PointCloud2`.
    PointCloud2,
    /// `visualization_msgs/msg/MarkerArray`.
    MarkerArray,
    /// `geometry_msgs/msg/PoseStamped`.
    PoseStamped,
    /// `tf2_msgs/msg/TFMessage`.
    TfMessage,
    /// `std_msgs/msg/String`.
    String,
}

impl RosType {
    /// Every type, for tests and listings.
    pub const ALL: [RosType; 5] = [
        Self::PointCloud2,
        Self::MarkerArray,
        Self::PoseStamped,
        Self::TfMessage,
        Self::String,
    ];

    fn short(self) -> &'static str {
        match self {
            Self::PointCloud2 => "sensor_msgs/PointCloud2",
            Self::MarkerArray => "visualization_msgs/MarkerArray",
            Self::PoseStamped => "geometry_msgs/PoseStamped",
            Self::TfMessage => "tf2_msgs/TFMessage",
            Self::String => "std_msgs/String",
        }
    }

    /// The full type name, `package/msg/Type` (an MCAP schema's name, a ROS 2 type name).
    pub fn name(self) -> String {
        let (pkg, ty) = self.short().split_once('/').unwrap_or(("", self.short()));
        format!("{pkg}/msg/{ty}")
    }

    /// The MCAP schema text (`ros2msg`): the definition and those of every type it uses.
    pub fn schema(self) -> String {
        let mut order = Vec::new();
        collect(self.short(), &mut order);
        let mut out = String::new();
        for (i, name) in order.iter().enumerate() {
            let Some(def) = DEFS.iter().find(|d| d.name == *name) else {
                continue;
            };
            if i > 0 {
                out.push_str(&"=".repeat(80));
                out.push_str("\nMSG: ");
                out.push_str(def.name);
                out.push('\n');
            }
            out.push_str(def.text);
        }
        out
    }
}

/// Depth first, each type once, the root first.
fn collect(name: &'static str, order: &mut Vec<&'static str>) {
    if order.contains(&name) {
        return;
    }
    order.push(name);
    if let Some(def) = DEFS.iter().find(|d| d.name == name) {
        for u in def.uses {
            collect(u, order);
        }
    }
}

/// `builtin_interfaces/Time` from ns since the UNIX epoch (ROS 2's wall-clock stamps).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// The stamp of `ns` since the epoch (saturating in 2038, as `int32 sec` does).
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            // Below 10^9, so the cast is exact.
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    fn put(&self, w: &mut CdrWriter) {
        w.i32(self.sec).u32(self.nanosec);
    }
}

/// `std_msgs/Header`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Header {
    /// When the data was taken.
    pub stamp: Time,
    /// The frame its coordinates are in.
    pub frame_id: String,
}

impl Header {
    fn put(&self, w: &mut CdrWriter) {
        self.stamp.put(w);
        w.string(&self.frame_id);
    }
}

/// `geometry_msgs/Pose`: position in metres, orientation as a unit quaternion `x, y, z, w`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Position, m.
    pub position: [f64; 3],
    /// Orientation `[x, y, z, w]` (ROS's order).
    pub orientation: [f64; 4],
}

impl Pose {
    /// No translation, no rotation.
    pub const IDENTITY: Pose = Pose {
        position: [0.0; 3],
        orientation: [0.0, 0.0, 0.0, 1.0],
    };

    fn put(&self, w: &mut CdrWriter) {
        for v in self.position.iter().chain(&self.orientation) {
            w.f64(*v);
        }
    }
}

/// `sensor_msgs/PointCloud2` of `x, y, z` `float32` points, unorganised (height 1), in
/// metres.
pub fn point_cloud_xyz(header: &Header, points_m: &[[f32; 3]]) -> Vec<u8> {
    const FLOAT32: u8 = 7;
    let mut w = CdrWriter::with_capacity(points_m.len() * 12 + 128);
    header.put(&mut w);
    w.u32(1).len(points_m.len()).len(3);
    for (name, offset) in [("x", 0), ("y", 4), ("z", 8)] {
        w.string(name).u32(offset).u8(FLOAT32).u32(1);
    }
    let row = u32::try_from(points_m.len() * 12).unwrap_or(u32::MAX);
    w.bool(false).u32(12).u32(row);
    w.len(points_m.len() * 12);
    for v in points_m.iter().flatten() {
        w.raw(&v.to_le_bytes());
    }
    w.bool(points_m.iter().flatten().all(|v| v.is_finite()));
    w.finish()
}

/// `geometry_msgs/PoseStamped`.
pub fn pose_stamped(header: &Header, pose: &Pose) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header.put(&mut w);
    pose.put(&mut w);
    w.finish()
}

/// One `geometry_msgs/TransformStamped`: `child` in `header.frame_id`.
#[derive(Clone, Debug, PartialEq)]
pub struct Transform {
    /// Stamp and parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The child's pose in the parent (translation m, rotation `x, y, z, w`).
    pub pose: Pose,
}

/// `tf2_msgs/TFMessage`.
pub fn tf_message(transforms: &[Transform]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.len(transforms.len());
    for t in transforms {
        t.header.put(&mut w);
        w.string(&t.child_frame_id);
        t.pose.put(&mut w);
    }
    w.finish()
}

/// `std_msgs/String`.
pub fn string(data: &str) -> Vec<u8> {
    let mut w = CdrWriter::with_capacity(data.len() + 8);
    w.string(data);
    w.finish()
}

/// The shape of a [`Marker`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// `CUBE`: a box of `scale` at `pose`.
    Cube,
    /// `SPHERE`.
    Sphere,
    /// `TEXT_VIEW_FACING`: `text`, `scale.z` high.
    Text,
}

impl Shape {
    fn code(self) -> i32 {
        match self {
            Self::Cube => 1,
            Self::Sphere => 2,
            Self::Text => 9,
        }
    }
}

/// One `visualization_msgs/Marker` to add (or replace, by `ns` and `id`).
#[derive(Clone, Debug, PartialEq)]
pub struct Marker {
    /// Stamp and frame.
    pub header: Header,
    /// Namespace.
    pub ns: String,
    /// Id within the namespace.
    pub id: i32,
    /// Shape.
    pub shape: Shape,
    /// Where, m.
    pub pose: Pose,
    /// Size, m.
    pub scale: [f64; 3],
    /// Colour `r, g, b, a`, 0..=1.
    pub color: [f32; 4],
    /// Text of a [`Shape::Text`] marker.
    pub text: String,
}

/// `visualization_msgs/MarkerArray`.
pub fn marker_array(markers: &[Marker]) -> Vec<u8> {
    const ADD: i32 = 0;
    let mut w = CdrWriter::with_capacity(markers.len() * 256 + 8);
    w.len(markers.len());
    for m in markers {
        m.header.put(&mut w);
        w.string(&m.ns).i32(m.id).i32(m.shape.code()).i32(ADD);
        m.pose.put(&mut w);
        for v in m.scale {
            w.f64(v);
        }
        for v in m.color {
            w.f32(v);
        }
        // lifetime 0 (forever), not frame-locked, no points or colours, no texture
        w.i32(0).u32(0).bool(false).len(0).len(0).string("");
        Header {
            stamp: Time { sec: 0, nanosec: 0 },
            frame_id: String::new(),
        }
        .put(&mut w);
        w.string("").bytes(&[]).len(0).string(&m.text).string("");
        // mesh_file: no file, no data; mesh_use_embedded_materials
        w.string("").bytes(&[]).bool(false);
    }
    w.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_schema_lists_each_type_it_uses_once_after_the_root() {
        let s = RosType::MarkerArray.schema();
        assert!(s.starts_with("visualization_msgs/Marker[] markers\n"));
        for used in [
            "visualization_msgs/Marker",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "builtin_interfaces/Duration",
            "sensor_msgs/CompressedImage",
        ] {
            assert_eq!(s.matches(&format!("MSG: {used}\n")).count(), 1, "{used}");
        }
        assert_eq!(RosType::PointCloud2.name(), "sensor_msgs/msg/PointCloud2");
        for t in RosType::ALL {
            for line in t.schema().lines() {
                assert!(!line.is_empty(), "{t:?}: no blank line in a schema");
            }
        }
    }

    #[test]
    fn a_stamp_splits_into_seconds_and_nanoseconds() {
        assert_eq!(
            Time::from_ns(1_700_000_000_123_456_789),
            Time {
                sec: 1_700_000_000,
                nanosec: 123_456_789
            }
        );
        assert_eq!(Time::from_ns(u64::MAX).sec, i32::MAX);
    }

    #[test]
    fn a_cloud_carries_its_points_after_its_fields() {
        let h = Header {
            stamp: Time::from_ns(5),
            frame_id: "workpiece".into(),
        };
        let b = point_cloud_xyz(&h, &[[1.0, 2.0, 3.0]]);
        let tail = &b[b.len() - 13..];
        assert_eq!(&tail[..4], &1.0f32.to_le_bytes());
        assert_eq!(tail[12], 1, "is_dense");
        let b = point_cloud_xyz(&h, &[[f32::NAN, 0.0, 0.0]]);
        assert_eq!(b[b.len() - 1], 0, "a NaN makes the cloud not dense");
    }
}
