//! The message types of the data flow, in the order the data flows.
//!
//! Units: millimetres, radians, unit-less laser power 0..=1. Time: wall-clock ns since the
//! UNIX epoch. Point arrays are packed little-endian `f32` (see [`crate::points`]).

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// Carried by every message: when the data was acquired and its place in its stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    /// Acquisition time of the newest data in the message, ns since the UNIX epoch.
    pub stamp_ns: u64,
    /// Sequence number, per publisher, +1 per message: gaps show lost messages.
    pub seq: u64,
}

/// A rigid pose on the wire: translation in mm and a unit quaternion `w, x, y, z`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Translation, mm.
    pub translation: [f64; 3],
    /// Rotation quaternion `[w, x, y, z]` (the order RAPID uses too).
    pub rotation: [f64; 4],
}

impl From<&Isometry3<f64>> for Pose {
    fn from(p: &Isometry3<f64>) -> Self {
        let q = p.rotation.quaternion();
        Self {
            translation: [p.translation.x, p.translation.y, p.translation.z],
            rotation: [q.w, q.i, q.j, q.k],
        }
    }
}

impl Pose {
    /// The pose as an isometry; `None` if a number is not finite or the quaternion is zero.
    pub fn to_isometry(&self) -> Option<Isometry3<f64>> {
        let [x, y, z] = self.translation;
        let [w, i, j, k] = self.rotation;
        let q = Quaternion::new(w, i, j, k);
        let all_finite = [x, y, z, w, i, j, k].iter().all(|v| v.is_finite());
        if !all_finite || q.norm() < 1e-9 {
            return None;
        }
        Some(Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_quaternion(q),
        ))
    }
}

/// What the robot is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Motion {
    /// Moving along its program.
    Moving,
    /// Standing still in its program (between moves, or at the end of the path).
    Idle,
    /// Motion cancelled by a stop command; only the operator resumes.
    Stopped,
}

/// `robot/state`: one sample of the controller's state stream.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    /// `stamp_ns` is the controller's acquisition time of the sample.
    pub header: Header,
    /// Robot joint angles, radians.
    pub joints: [f64; 6],
    /// Positioner axes (tilt, turn), radians, when a positioner is active.
    pub positioner: Option<[f64; 2]>,
    /// TCP in the workpiece frame, `T_T^W`.
    pub tcp: Pose,
    /// Motion state.
    pub motion: Motion,
    /// Laser-on digital output.
    pub laser_on: bool,
    /// Laser power analog output, 0..=1 of full scale.
    pub laser_power: f32,
}

/// `profiler/profile`: one laser-line profile in the sensor frame (y = 0).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    /// `stamp_ns` is the acquisition time (shutter), mapped to the host clock.
    pub header: Header,
    /// The sensor's own profile counter.
    pub counter: u32,
    /// Points per profile the sensor is configured for (valid or not).
    pub points_per_profile: u16,
    /// Valid points only, in the order across the line: little-endian `f32` pairs `x, z`, mm.
    #[serde(with = "serde_bytes")]
    pub xz: Vec<u8>,
}

/// Where a profile starts in a [`CloudChunk`] and where it was taken.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProfileSpan {
    /// Index of the profile's first point in the chunk's point array.
    pub offset: u32,
    /// Acquisition time, ns.
    pub stamp_ns: u64,
    /// Distance travelled by the TCP since the start of the stream, mm (track-length windows).
    pub odometer_mm: f64,
}

/// `cloud/workpiece`: consecutive profiles transformed into the workpiece frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CloudChunk {
    /// `stamp_ns` is the acquisition time of the newest profile in the chunk.
    pub header: Header,
    /// One entry per profile, in acquisition order.
    pub profiles: Vec<ProfileSpan>,
    /// Largest interval between the two robot samples a pose was interpolated from, ns.
    pub max_pose_gap_ns: u64,
    /// Little-endian `f32` triples `x, y, z`, mm, workpiece frame.
    #[serde(with = "serde_bytes")]
    pub points: Vec<u8>,
}

/// Points in and out of each cleaning stage.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StageCounts {
    /// Points in the raw window.
    pub input: u64,
    /// After the statistical outlier filter.
    pub after_outliers: u64,
    /// After the voxel grid.
    pub after_voxel: u64,
    /// Top-surface points after segmentation.
    pub segmented: u64,
}

/// `cloud/segmented`: one cleaned analysis window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SegmentedWindow {
    /// `stamp_ns` is the acquisition time of the newest profile in the window.
    pub header: Header,
    /// Window number, per cleaning service.
    pub window: u64,
    /// Acquisition time of the oldest profile in the window, ns.
    pub oldest_stamp_ns: u64,
    /// Odometer at the first and last profile of the window, mm.
    pub odometer_mm: [f64; 2],
    /// Ends of the window's newest laser line (its first and last point), workpiece frame,
    /// mm: a region that reaches it may go on beyond the window.
    pub leading_edge: Option<[[f64; 3]; 2]>,
    /// Reference plane of the top surface `[a, b, c, d]`, unit normal facing up.
    pub plane: [f64; 4],
    /// The substrate plane, when the window sees the substrate.
    pub substrate: Option<[f64; 4]>,
    /// Points per stage.
    pub counts: StageCounts,
    /// Time spent cleaning, ms.
    pub clean_ms: f32,
    /// Where the window was archived as PCD, if it was.
    pub archive: Option<String>,
    /// Segmented top-surface points, little-endian `f32` triples, mm, workpiece frame.
    #[serde(with = "serde_bytes")]
    pub points: Vec<u8>,
}

/// The paper's four classes (labels 0–3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum DefectClass {
    /// 0: no defect.
    None,
    /// 1: bulge.
    Bulge,
    /// 2: dent.
    Dent,
    /// 3: wavy (bulges and dents together).
    Wavy,
}

impl DefectClass {
    /// The paper's label.
    pub fn label(self) -> u8 {
        match self {
            Self::None => 0,
            Self::Bulge => 1,
            Self::Dent => 2,
            Self::Wavy => 3,
        }
    }

    /// The class of a label, if it is one.
    pub fn from_label(label: u8) -> Option<Self> {
        match label {
            0 => Some(Self::None),
            1 => Some(Self::Bulge),
            2 => Some(Self::Dent),
            3 => Some(Self::Wavy),
            _ => None,
        }
    }

    /// Lower-case name: `none`, `bulge`, `dent`, `wavy`.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Bulge => "bulge",
            Self::Dent => "dent",
            Self::Wavy => "wavy",
        }
    }
}

/// Kind of a located region.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum RegionKind {
    /// Above the reference plane by more than half a layer.
    Bulge,
    /// Below it by more than half a layer.
    Dent,
}

/// A located defect region, workpiece frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DefectRegion {
    /// Bulge or dent.
    pub kind: RegionKind,
    /// Centroid, mm.
    pub centroid: [f64; 3],
    /// Bounding box minimum corner, mm.
    pub bbox_min: [f64; 3],
    /// Bounding box maximum corner, mm.
    pub bbox_max: [f64; 3],
    /// Points in the region.
    pub points: u32,
    /// Largest signed distance from the reference plane, mm (negative for a dent).
    pub max_deviation_mm: f64,
    /// Area covered in the plane, mm².
    pub area_mm2: f64,
    /// The region reaches the window's newest laser line: it may be cut off there, and is
    /// seen whole in a later window.
    pub truncated: bool,
}

/// `defects/report`: the inspector's verdict on one window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DefectReport {
    /// `stamp_ns` is the acquisition time of the newest profile in the window.
    pub header: Header,
    /// The window it judges.
    pub window: u64,
    /// Acquisition time of the oldest profile in the window, ns.
    pub oldest_stamp_ns: u64,
    /// The class.
    pub class: DefectClass,
    /// Located regions.
    pub regions: Vec<DefectRegion>,
    /// Reference plane used `[a, b, c, d]`.
    pub plane: [f64; 4],
    /// Layer number (height of the reference plane over the substrate / layer thickness).
    pub layer: u32,
    /// Model that classified the window.
    pub model_version: String,
    /// Time spent identifying, ms.
    pub identify_ms: f32,
    /// Top-surface points judged. 0: the window held no part top (the laser line over empty
    /// space or the bare substrate, cleaning's `counts.segmented` = 0); its class is then
    /// `None` because nothing was there to judge, and the report only says that the
    /// pipeline is alive.
    pub surface_points: u32,
}

/// How bad an alert is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Severity {
    /// For the record.
    Info,
    /// An operator should look.
    Warning,
    /// The process is being paused.
    Critical,
}

/// What an alert is about.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum AlertKind {
    /// A surface defect was found.
    Defect {
        /// Its class.
        class: DefectClass,
        /// Window it was found in.
        window: u64,
        /// Layer.
        layer: u32,
        /// The regions found.
        regions: Vec<DefectRegion>,
    },
    /// A pause was requested and not acknowledged before the deadline.
    PauseNotAcknowledged {
        /// The command id.
        command_id: u64,
    },
    /// A pause was acknowledged by the controller: laser power 0, laser off, motion stopped.
    Paused {
        /// The command id.
        command_id: u64,
    },
    /// A pipeline service or link went silent.
    PipelineDown {
        /// The services missing.
        services: Vec<String>,
    },
    /// Every pipeline service is back.
    PipelineUp,
    /// The pipeline runs but has seen no part top for a while with the laser on: what is
    /// deposited there goes uninspected (the line past the part or out of range, a
    /// misaligned or fouled sensor).
    NoSurface {
        /// How long nothing was in view, s.
        seconds: f64,
    },
}

/// `alerts`: something an operator must know.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Alert {
    /// `stamp_ns` is when the alert was raised.
    pub header: Header,
    /// Severity.
    pub severity: Severity,
    /// What it is about.
    pub kind: AlertKind,
    /// One sentence for the operator.
    pub message: String,
}

/// The only commands the pipeline can send: each makes the process safer. There is no way
/// to express "laser on" or "resume" here: resuming is an operator action at the edge box.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SafeCommand {
    /// Laser power analog output to 0.
    LaserPowerZero,
    /// Laser-on digital output off.
    LaserOff,
    /// Cancel motion.
    StopMotion,
    /// All three, in that order (the paper's pause).
    Pause,
}

/// `robot/command`: a safe command for robot-io.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotCommand {
    /// `stamp_ns` is when the command was issued.
    pub header: Header,
    /// Unique per requester; the reply names it. A retry keeps the id.
    pub id: u64,
    /// Who asks (service name).
    pub requester: String,
    /// What to do.
    pub command: SafeCommand,
    /// Why, in one sentence.
    pub reason: String,
}

/// `robot/reply`: robot-io's answer to a [`RobotCommand`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CommandReply {
    /// `stamp_ns` is when the controller's last reply arrived.
    pub header: Header,
    /// The command answered.
    pub command_id: u64,
    /// Its requester.
    pub requester: String,
    /// True only if the controller replied OK to every step.
    pub ok: bool,
    /// The controller's replies or the reason of the refusal.
    pub detail: String,
}
