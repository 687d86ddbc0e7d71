//! The printing cell: robot, positioner, workpiece and tool placed in one world frame, and
//! the TCP pose in the workpiece frame `T_T^W` that pose fusion needs (paper Eq. 1).
//!
//! ```text
//! T_tcp^world       = robot_base · T_tool0^base(joints) · tool
//! T_workpiece^world = positioner_base · T_turntable^pbase(axes) · workobject
//! T_T^W             = (T_workpiece^world)⁻¹ · T_tcp^world
//! ```
//!
//! # Defaults, and where they come from
//!
//! The defaults rebuild the OpenLMD cell at AIMEN (an IRB 4400 beside an IRBP A-250, the
//! paper's pairing), from public files of `openlmd/aimen`:
//!
//! | field | default | source |
//! |---|---|---|
//! | `robot_base` | (0, 0, 67) mm, no rotation | `aimen_workcell/urdf/abb_robot.xacro`, joint `irb4400` |
//! | `positioner_base` | (1753, 15, −3) mm, rpy (−0.005599, −0.005742, 1.550718) rad | same file, joint `irbp_a250` |
//! | `workobject` | on the turntable centre, turned −1.550718 rad about z | chosen: at zero positioner axes the workpiece axes are those of the robot base, as the OpenLMD routines' work objects are (`[[1550,-185,930],[1,0,0,0]]`) |
//! | `tool` | (215.7, −22.4, 473.8) mm, q = [0.5, 0, −0.86603, 0] | `aimen_driver/rapid/COMMON.sys`, `currentTool` (the laser head) |
//!
//! With that tool the TCP z axis points back up the beam: OpenLMD programs every layer
//! with the orientation `[1, 0, 0, 0]` in the work object, so **a printing pose is the
//! identity rotation in the workpiece frame** and the beam points down (a test checks that
//! a raster over the turntable is reachable that way). The tool is configurable: with a
//! tool whose z axis points along the beam, the printing rotation is a half turn about x.
//!
//! The config form of a `CellModel` (TOML or JSON; every field optional, a missing one keeps
//! its default, an unknown one is an error):
//!
//! ```toml
//! robot_base = { translation_mm = [0.0, 0.0, 67.0], quaternion_wxyz = [1.0, 0.0, 0.0, 0.0] }
//! tool = { translation_mm = [215.7, -22.4, 473.8], quaternion_wxyz = [0.5, 0.0, -0.86603, 0.0] }
//! [robot]
//! j23_coupled = true
//! [positioner]
//! tilt_axis_height_mm = 1020.0
//! turntable_offset_mm = -120.0
//! tilt_limits_deg = [-181.0, 181.0]
//! ```

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::abb::{Joints, PositionerAxes};
use crate::positioner::IrbpA;
use crate::robot::{IkError, Irb4400};

/// Yaw of the OpenLMD positioner base in the world (rad), `abb_robot.xacro`.
const POSITIONER_YAW: f64 = 1.550718;

/// Robot, positioner, work object and tool, all poses in mm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CellModel {
    /// The robot base in the world, `T_base^world`.
    #[serde(with = "crate::pose::record")]
    pub robot_base: Isometry3<f64>,
    /// The positioner base in the world, `T_pbase^world`.
    #[serde(with = "crate::pose::record")]
    pub positioner_base: Isometry3<f64>,
    /// The workpiece frame on the turntable face, `T_W^turntable`.
    #[serde(with = "crate::pose::record")]
    pub workobject: Isometry3<f64>,
    /// The TCP in the flange (tool0) frame, `T_T^tool0` (RAPID `tooldata.tframe`).
    #[serde(with = "crate::pose::record")]
    pub tool: Isometry3<f64>,
    /// The robot model.
    pub robot: Irb4400,
    /// The positioner model.
    pub positioner: IrbpA,
}

impl Default for CellModel {
    fn default() -> Self {
        Self {
            robot_base: Isometry3::translation(0.0, 0.0, 67.0),
            positioner_base: Isometry3::from_parts(
                Translation3::new(1753.0, 15.0, -3.0),
                UnitQuaternion::from_euler_angles(-0.005599, -0.005742, POSITIONER_YAW),
            ),
            workobject: Isometry3::rotation(Vector3::z() * -POSITIONER_YAW),
            tool: Isometry3::from_parts(
                Translation3::new(215.7, -22.4, 473.8),
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -120f64.to_radians()),
            ),
            robot: Irb4400::default(),
            positioner: IrbpA::default(),
        }
    }
}

impl CellModel {
    /// The cell layerguard's tool paths are written for: [`CellModel::default`] (the OpenLMD cell)
    /// with the tool turned half a turn about its x axis, so that the TCP z axis points
    /// along the beam, down onto the part. The robot emulator and robot-io use it unless
    /// their config gives a `[cell]`.
    pub fn beam_down() -> Self {
        let mut cell = Self::default();
        cell.tool *= Isometry3::rotation(Vector3::x() * std::f64::consts::PI);
        cell
    }

    /// The TCP in the world, `T_tcp^world`.
    pub fn tcp_in_world(&self, joints: &Joints) -> Isometry3<f64> {
        self.robot_base * self.robot.flange(joints) * self.tool
    }

    /// The workpiece frame in the world, `T_W^world`.
    pub fn workpiece_in_world(&self, axes: &PositionerAxes) -> Isometry3<f64> {
        self.positioner_base * self.positioner.turntable(axes) * self.workobject
    }

    /// The TCP in the workpiece frame, `T_T^W` (paper Eq. 1).
    pub fn tcp_in_workpiece(&self, joints: &Joints, axes: &PositionerAxes) -> Isometry3<f64> {
        self.workpiece_in_world(axes).inverse() * self.tcp_in_world(joints)
    }

    /// The robot joints that put the TCP at `tcp_in_workpiece` with the positioner at
    /// `axes`, nearest to `seed` (see [`Irb4400::inverse`]).
    pub fn inverse(
        &self,
        tcp_in_workpiece: &Isometry3<f64>,
        axes: &PositionerAxes,
        seed: &Joints,
    ) -> Result<Joints, IkError> {
        if !self.positioner.within_limits(axes) {
            let [lower_deg, upper_deg] = self.positioner.tilt_limits_deg;
            return Err(IkError::PositionerLimits {
                tilt_deg: axes.tilt.to_degrees(),
                lower_deg,
                upper_deg,
            });
        }
        let flange = self.robot_base.inverse()
            * self.workpiece_in_world(axes)
            * tcp_in_workpiece
            * self.tool.inverse();
        self.robot.inverse(&flange, seed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn tcp_in_workpiece_composes_the_chain() {
        let cell = CellModel::default();
        let j = Joints([0.1, 0.4, -0.2, 0.3, 0.9, -0.5]);
        let axes = PositionerAxes {
            tilt: 0.2,
            turn: 1.0,
        };
        let t = cell.tcp_in_workpiece(&j, &axes);
        let back = cell.workpiece_in_world(&axes) * t;
        let direct = cell.tcp_in_world(&j);
        assert!((back.translation.vector - direct.translation.vector).norm() < 1e-9);
        // Oracle: push a point through each transform by hand.
        let p = nalgebra::Point3::new(3.0, -4.0, 5.0);
        let via_chain = cell.robot_base * (cell.robot.flange(&j) * (cell.tool * p));
        assert!((direct * p - via_chain).norm() < 1e-9);
    }

    #[test]
    fn defaults_put_the_workpiece_in_front_of_the_robot_axis_aligned() {
        let cell = CellModel::default();
        let w = cell.workpiece_in_world(&PositionerAxes::ZERO);
        let t = w.translation.vector;
        assert!(
            (t.x - 1753.0).abs() < 10.0 && t.y.abs() < 20.0 && (t.z - 897.0).abs() < 10.0,
            "{t}"
        );
        // Axis-aligned with the robot base within the positioner's measured 0.33° tilt.
        assert!(w.rotation.angle_to(&cell.robot_base.rotation) < 0.01);
    }

    #[test]
    fn default_cell_reaches_a_layer_raster_with_the_beam_down() {
        let cell = CellModel::default();
        let mut seed = Joints::ZERO;
        // Start from a configuration found from the zero seed, then follow the raster as the
        // emulator will, seeding each point with the previous one.
        for (axes, heading) in [
            (0.0, 0.0),
            (std::f64::consts::FRAC_PI_2, -std::f64::consts::FRAC_PI_2),
        ] {
            let axes = PositionerAxes {
                tilt: 0.0,
                turn: axes,
            };
            for layer in 0..=10 {
                for row in -3..=3 {
                    for col in -3..=3 {
                        let p = Translation3::new(
                            20.0 * f64::from(col),
                            20.0 * f64::from(row),
                            5.0 * f64::from(layer),
                        );
                        // Keep the TCP heading fixed in the world while the turntable turns.
                        let target = Isometry3::from_parts(
                            p,
                            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading),
                        );
                        let j = cell
                            .inverse(&target, &axes, &seed)
                            .unwrap_or_else(|e| panic!("{p:?} at {axes:?}: {e}"));
                        let got = cell.tcp_in_workpiece(&j, &axes);
                        assert!((got.translation.vector - target.translation.vector).norm() < 1e-6);
                        assert!(got.rotation.angle_to(&target.rotation) < 1e-9);
                        // The beam (−z of this tool) points down in the world.
                        let beam = cell.tcp_in_world(&j).rotation * -Vector3::z();
                        assert!(beam.z < -0.999, "beam {beam}");
                        seed = j;
                    }
                }
            }
        }
    }

    #[test]
    fn cell_inverse_round_trips_and_refuses_positioner_limits() {
        let cell = CellModel::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let j = cell.robot.controller_joints([
                rng.gen_range(-0.5..0.5),
                rng.gen_range(0.0..0.8),
                rng.gen_range(-0.6..0.3),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(0.3..1.5),
                rng.gen_range(-2.0..2.0),
            ]);
            let axes = PositionerAxes {
                tilt: rng.gen_range(-1.0..1.0),
                turn: rng.gen_range(-3.0..3.0),
            };
            let target = cell.tcp_in_workpiece(&j, &axes);
            let sol = cell.inverse(&target, &axes, &j).expect("reachable");
            let got = cell.tcp_in_workpiece(&sol, &axes);
            assert!((got.translation.vector - target.translation.vector).norm() < 1e-6);
        }
        let tilt_too_far = PositionerAxes {
            tilt: 3.3,
            turn: 0.0,
        };
        let err = cell
            .inverse(&Isometry3::identity(), &tilt_too_far, &Joints::ZERO)
            .unwrap_err();
        assert!(matches!(err, IkError::PositionerLimits { .. }), "{err}");
    }

    #[test]
    fn config_reads_partial_files_and_refuses_typos() {
        let cell: CellModel = toml::from_str(
            "tool = { translation_mm = [0.0, 0.0, 300.0], quaternion_wxyz = [0.0, 1.0, 0.0, 0.0] }\n\
             [robot]\nj23_coupled = false\n",
        )
        .expect("parses");
        assert_eq!(cell.tool.translation.vector, Vector3::new(0.0, 0.0, 300.0));
        assert!(!cell.robot.j23_coupled);
        assert_eq!(cell.positioner_base, CellModel::default().positioner_base);
        assert!(
            toml::from_str::<CellModel>(
                "tcp = { translation_mm = [0.0, 0.0, 1.0], quaternion_wxyz = [1.0, 0.0, 0.0, 0.0] }"
            )
            .is_err()
        );
        assert!(toml::from_str::<CellModel>("[robot]\nj23 = true\n").is_err());
        let written = toml::to_string(&CellModel::default()).expect("writes");
        let back: CellModel = toml::from_str(&written).expect("reads back");
        assert!(
            (back.tool.translation.vector - CellModel::default().tool.translation.vector).norm()
                < 1e-12
        );
    }
}
