//! layerguard-geometry: the one geometry vocabulary of layerguard, the robot cell's
//! kinematics and the hand-eye calibration of the profiler.
//!
//! Lengths are millimetres, angles radians (degrees only at protocol boundaries, see
//! [`abb`]), poses are nalgebra `Isometry3<f64>`: a pose `T_A^B` maps coordinates in frame A
//! to frame B. In files a pose is a [`pose::PoseRecord`]: translation mm, quaternion w, x, y, z.
//!
//! Layout:
//! - [`plane`]: a plane `a·x + b·y + c·z + d = 0` with a unit normal, signed distances and
//!   a least-squares fit (the paper's reference surface, Eq. 3).
//! - [`pose`]: the file form of poses, checked quaternions, pose interpolation.
//! - [`abb`]: ABB IRC5 / RAPID conventions (quaternion order, mm, degrees on the wire).
//! - [`robot`]: the IRB 4400 — forward and analytic inverse kinematics, J2/J3 coupling.
//! - [`positioner`]: the IRBP A two-axis positioner.
//! - [`cell`]: robot, positioner, work object and tool in one world: `T_T^W` from joints.
//! - [`handeye`]: the sensor mount `T_S^T` from pose pairs (Tsai–Lenz) or sphere scans, and
//!   the calibration file formats.

pub mod abb;
pub mod cell;
pub mod handeye;
pub mod plane;
pub mod pose;
pub mod positioner;
pub mod robot;

pub use abb::{Joints, PositionerAxes, RapidPose};
pub use cell::CellModel;
pub use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
pub use plane::{Plane, PlaneError};
pub use pose::PoseRecord;
pub use robot::{IkError, Irb4400};
