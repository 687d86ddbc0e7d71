//! A raster tool path over the part's top: timed TCP poses `T_T^W` that the robot emulator
//! moves along and the dataset generator scans from.
//!
//! Passes run along the tracks (part u), one per track line at the raster pitch, serpentine,
//! at constant speed, each running `overrun` past the top at both ends so that a sensor
//! mounted ahead of or behind the TCP still sees the ends. The tool keeps one orientation
//! for the whole path: its z axis points down (−z of the workpiece) and its x axis along +u,
//! turned by `tool_yaw_deg` about the tool axis. With [`sensor_mount`] and a yaw of 0 the
//! laser line lies square across the track.
//!
//! The sensor's mount `T_S^T` is not part of the path: the sensor's pose at time t is
//! `path.pose_at(t) * mount` (paper Eq. 1).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

pub use crate::config::RasterParams;
use crate::error::{SynthError, check_range};
use crate::scene::PartGeometry;

/// A TCP pose at a time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimedPose {
    /// Seconds from the start of the path.
    pub t: f64,
    /// `T_T^W`: the TCP's pose in the workpiece frame.
    pub pose: Isometry3<f64>,
}

/// One pass of the raster.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pass {
    /// Time at its first point, s.
    pub start: f64,
    /// Time at its last point, s.
    pub end: f64,
    /// Its track line, part v, mm.
    pub v: f64,
    /// Part u of the TCP at `start` and at `end`, mm.
    pub u_start: f64,
    /// See `u_start`.
    pub u_end: f64,
}

/// A raster path: waypoints joined by straight moves at constant speed.
#[derive(Clone, Debug, PartialEq)]
pub struct RasterPath {
    waypoints: Vec<TimedPose>,
    passes: Vec<Pass>,
    speed: f64,
}

impl RasterPath {
    /// The serpentine raster over `part`'s top.
    pub fn over_top(part: &PartGeometry, params: &RasterParams) -> Result<Self, SynthError> {
        if let Some(pitch) = params.pitch {
            check_range("path.pitch", pitch, 0.2, 100.0)?;
        }
        check_range("path.speed", params.speed, 1.0, 500.0)?;
        check_range("path.standoff", params.standoff, 0.0, 500.0)?;
        check_range("path.overrun", params.overrun, 0.0, 500.0)?;
        check_range("path.tool_yaw_deg", params.tool_yaw_deg, -360.0, 360.0)?;
        let lines = match params.pitch {
            None => part.track_centres(),
            Some(pitch) => {
                let n = ((part.width / pitch).round() as usize).max(1);
                (0..n)
                    .map(|k| (k as f64 - (n as f64 - 1.0) / 2.0) * pitch)
                    .collect()
            }
        };
        let rotation =
            UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                part.yaw + params.tool_yaw_deg.to_radians(),
            ) * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let z = part.top_z + params.standoff;
        let pose = |u: f64, v: f64| {
            let p = part.to_workpiece(u, v);
            Isometry3::from_parts(Translation3::new(p.x, p.y, z), rotation)
        };
        let mut waypoints: Vec<TimedPose> = Vec::with_capacity(2 * lines.len());
        let mut passes = Vec::with_capacity(lines.len());
        for (k, &v) in lines.iter().enumerate() {
            // A line off the top (a cylinder's outermost) still gets a pass over the chord 0.
            let half = part.half_length_at(v).unwrap_or(0.0) + params.overrun;
            let (u_start, u_end) = if k % 2 == 0 {
                (-half, half)
            } else {
                (half, -half)
            };
            let start_pose = pose(u_start, v);
            let start = match waypoints.last() {
                Some(last) => {
                    last.t
                        + (start_pose.translation.vector - last.pose.translation.vector).norm()
                            / params.speed
                }
                None => 0.0,
            };
            let end = start + (u_end - u_start).abs() / params.speed;
            waypoints.push(TimedPose {
                t: start,
                pose: start_pose,
            });
            waypoints.push(TimedPose {
                t: end,
                pose: pose(u_end, v),
            });
            passes.push(Pass {
                start,
                end,
                v,
                u_start,
                u_end,
            });
        }
        Ok(Self {
            waypoints,
            passes,
            speed: params.speed,
        })
    }

    /// The waypoints, in time order (two per pass).
    pub fn waypoints(&self) -> &[TimedPose] {
        &self.waypoints
    }

    /// The passes, in time order.
    pub fn passes(&self) -> &[Pass] {
        &self.passes
    }

    /// TCP speed, mm/s.
    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// Time of the last waypoint, s.
    pub fn duration(&self) -> f64 {
        self.waypoints.last().map_or(0.0, |w| w.t)
    }

    /// The TCP pose at time `t` (clamped to the path; NaN gives the start).
    pub fn pose_at(&self, t: f64) -> Isometry3<f64> {
        let i = self.waypoints.partition_point(|w| w.t <= t);
        match (
            i.checked_sub(1).and_then(|j| self.waypoints.get(j)),
            self.waypoints.get(i),
        ) {
            (Some(a), Some(b)) => {
                let f = if b.t > a.t {
                    (t - a.t) / (b.t - a.t)
                } else {
                    0.0
                };
                layerguard_geometry::pose::interpolate(&a.pose, &b.pose, f)
            }
            (Some(a), None) => a.pose,
            (None, Some(b)) => b.pose,
            (None, None) => Isometry3::identity(),
        }
    }
}

/// A sensor mount `T_S^T` for a TCP whose z axis points down: the sensor looks along the
/// tool axis, `height` mm above the TCP, `trail` mm behind it along −x of the tool, with the
/// laser line along the tool's y axis (across the travel when the tool's x follows the
/// track). For a sensor at mid range over the top, `height = 95 − standoff`.
pub fn sensor_mount(trail: f64, height: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(-trail, 0.0, -height),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{PartConfig, PartShape, SceneConfig};
    use crate::scene::Scene;
    use nalgebra::Point3;

    fn part(shape: PartShape) -> PartGeometry {
        let part = match shape {
            PartShape::Cylinder => PartConfig {
                shape,
                radius: Some(12.0),
                yaw_deg: 20.0,
                ..PartConfig::default()
            },
            _ => PartConfig {
                shape,
                yaw_deg: 20.0,
                center_x: 3.0,
                ..PartConfig::default()
            },
        };
        let scene = Scene::new(&SceneConfig {
            part: Some(part),
            ..SceneConfig::default()
        })
        .expect("scene");
        *scene.part().expect("part")
    }

    #[test]
    fn passes_follow_the_tracks_at_constant_speed_and_height() {
        let g = part(PartShape::Block);
        let path = RasterPath::over_top(&g, &RasterParams::default()).expect("path");
        assert_eq!(path.passes().len(), g.track_centres().len());
        for (pass, v) in path.passes().iter().zip(g.track_centres()) {
            assert_eq!(pass.v, v);
            assert!((pass.end - pass.start - (40.0 + 80.0) / 25.0).abs() < 1e-12);
            for i in 0..=10 {
                let t = pass.start + (pass.end - pass.start) * f64::from(i) / 10.0;
                let p = path.pose_at(t).translation.vector;
                let (u, pv) = g.to_part(&nalgebra::Point2::new(p.x, p.y));
                assert!((pv - v).abs() < 1e-9 && (p.z - g.top_z - 10.0).abs() < 1e-12);
                let expected = pass.u_start + (pass.u_end - pass.u_start) * f64::from(i) / 10.0;
                assert!((u - expected).abs() < 1e-9, "u {u} expected {expected}");
            }
        }
        // Serpentine: every pass starts where the previous one ended, one pitch over.
        for w in path.passes().windows(2) {
            assert_eq!(w[0].u_end, w[1].u_start);
            assert!((w[1].start - w[0].end - 2.5 / 25.0).abs() < 1e-12);
        }
        assert_eq!(path.pose_at(-5.0), path.waypoints()[0].pose);
        assert_eq!(path.pose_at(f64::NAN), path.waypoints()[0].pose);
        assert_eq!(
            path.pose_at(1e9),
            path.waypoints().last().expect("waypoint").pose
        );
    }

    #[test]
    fn the_default_mount_puts_the_line_across_the_track_at_mid_range() {
        let g = part(PartShape::Cylinder);
        let path = RasterPath::over_top(&g, &RasterParams::default()).expect("path");
        let pass = path.passes()[path.passes().len() / 2];
        let t = 0.5 * (pass.start + pass.end);
        let sensor = path.pose_at(t) * sensor_mount(30.0, 85.0);
        // The laser line (sensor x) is perpendicular to the track, the view straight down.
        let line = sensor.rotation * Vector3::x();
        let track = g.track_direction();
        assert!((line.x * track.x + line.y * track.y).abs() < 1e-12);
        assert!((sensor.rotation * Vector3::z() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        // The nominal top is 95 mm away along the view, 30 mm behind the TCP.
        let seen = sensor * Point3::new(0.0, 0.0, 95.0);
        assert!((seen.z - g.top_z).abs() < 1e-9);
        let tcp = path.pose_at(t).translation.vector;
        let behind = (tcp.x - seen.x) * track.x + (tcp.y - seen.y) * track.y;
        assert!((behind - 30.0).abs() < 1e-9);
    }

    #[test]
    fn bad_parameters_are_refused() {
        let g = part(PartShape::Wall);
        for params in [
            RasterParams {
                speed: 0.0,
                ..RasterParams::default()
            },
            RasterParams {
                pitch: Some(f64::NAN),
                ..RasterParams::default()
            },
            RasterParams {
                overrun: -1.0,
                ..RasterParams::default()
            },
        ] {
            assert!(RasterPath::over_top(&g, &params).is_err(), "{params:?}");
        }
    }
}
