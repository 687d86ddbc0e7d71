//! Hand-eye calibration: the profiler's mount `T_S^T`, the sensor frame in the TCP frame
//! (paper Eq. 1, `T_S^W = T_T^W · T_S^T`).
//!
//! Two methods:
//!
//! - [`tsai_lenz`]: from pairs of poses — the TCP in a fixed frame and a calibration target
//!   seen in the sensor frame at the same station — by solving `AX = XB` as Tsai and Lenz
//!   (1989) do, the method the paper cites.
//! - [`sphere()`]: for a line profiler, from profiles of a sphere of known radius taken at
//!   several robot poses: non-linear least squares (a small Levenberg–Marquardt of our own, module `lm`)
//!   over the 6-dof mount and the sphere centre, each point's residual being its distance
//!   to the sphere surface.
//!
//! The sensor frame: the laser line lies in its plane `y = 0`, `x` across the line, `z`
//! along the measuring depth (away from the sensor); a profile point `(x, z)` is the
//! sensor-frame point `(x, 0, z)`, in mm.
//!
//! Degenerate input is refused with a [`HandEyeError`] saying why: too few poses, robot
//! rotations all about one axis (the mount is then not determined along that axis), too few
//! points in a scan, a sphere that was never hit, a profile that is not an arc of the sphere.
//!
//! # Files
//!
//! `layerguard calibrate hand-eye` reads and writes JSON; poses are [`crate::pose::PoseRecord`]s
//! (`translation_mm`, `quaternion_wxyz`, w first as in RAPID). Unknown keys are errors.
//!
//! Tsai–Lenz input ([`TsaiInput`]): at least three stations; `tcp` is the TCP in any frame
//! fixed to the calibration target (robot base or world), `target_in_sensor` the target's
//! pose as the sensor measured it.
//!
//! ```json
//! { "pairs": [
//!     { "tcp": { "translation_mm": [1500, 0, 1200], "quaternion_wxyz": [1, 0, 0, 0] },
//!       "target_in_sensor": { "translation_mm": [2, -1, 150], "quaternion_wxyz": [0, 1, 0, 0] } }
//!   ],
//!   "params": { "min_rotation_deg": 5.0, "min_axis_spread_deg": 10.0 } }
//! ```
//!
//! Sphere input ([`SphereInput`]): the radius, a rough mount to start from (a drawing or a
//! ruler: within some 20 mm and 10°), and per scan the TCP pose (in a frame fixed to the
//! sphere) and the profile's `(x, z)` points, sphere points only (crop the stand and table).
//!
//! ```json
//! { "sphere_radius_mm": 12.7,
//!   "initial_sensor_in_tcp": { "translation_mm": [80, 0, -300], "quaternion_wxyz": [0, 1, 0, 0] },
//!   "scans": [
//!     { "tcp": { "translation_mm": [1500, 0, 1200], "quaternion_wxyz": [1, 0, 0, 0] },
//!       "profile": [[-3.1, 151.2], [-3.0, 151.1]] }
//!   ],
//!   "params": { "min_scans": 5, "min_points_per_scan": 20 } }
//! ```
//!
//! Output ([`Calibration`]): the mount and the residuals; `sphere_centre_mm` only for the
//! sphere method, in the frame of the TCP poses.
//!
//! ```json
//! { "method": "sphere",
//!   "sensor_in_tcp": { "translation_mm": [80.02, 0.01, -299.97], "quaternion_wxyz": [0.0, 1.0, 0.0, 0.0] },
//!   "residuals": { "kind": "sphere", "scans": 12, "points": 1800, "rms_mm": 0.011, "max_mm": 0.04, "iterations": 7 },
//!   "sphere_centre_mm": [1580.0, 10.0, 880.0] }
//! ```
//!
//! Tsai–Lenz residuals are `{ "kind": "motion", "motions", "rotation_rms_deg",
//! "rotation_max_deg", "translation_rms_mm", "translation_max_mm" }` over the station pairs
//! used: how far `AX` and `XB` disagree.
//!
//! Layout: this module (errors, files, the rotation-diversity check), [`tsai`], [`mod@sphere`],
//! `lm`.

pub(crate) mod lm;
pub mod sphere;
pub mod tsai;

use nalgebra::{Isometry3, Matrix3, Point3, SymmetricEigen, UnitQuaternion};
use serde::{Deserialize, Serialize};

pub use sphere::{SphereInput, SphereParams, SphereScan, ValidSphereParams, sphere};
pub use tsai::{PosePair, TsaiInput, TsaiParams, ValidTsaiParams, tsai_lenz};

/// Why a calibration was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum HandEyeError {
    /// A parameter is out of its range.
    #[error("parameter {name} = {value} is invalid: {why}")]
    InvalidParams {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
    /// Fewer poses than the method needs.
    #[error("{got} poses given, the calibration needs at least {need}")]
    TooFewPoses {
        /// Poses given.
        got: usize,
        /// Poses needed.
        need: usize,
    },
    /// The poses hardly rotate relative to each other.
    #[error(
        "only {usable} pairs of poses differ by at least {min_rotation_deg}° of rotation, at least 2 \
         are needed: rotate the tool between poses, translations alone do not determine the mount"
    )]
    TooFewMotions {
        /// Pose pairs with enough rotation.
        usable: usize,
        /// The threshold.
        min_rotation_deg: f64,
    },
    /// All relative rotations are about (nearly) one axis.
    #[error(
        "all rotations between poses are about one axis (their axes spread {spread_deg:.2}°, at least \
         {min_spread_deg}° is needed): the mount is not determined along that axis, rotate about a second one"
    )]
    SingleAxis {
        /// Spread of the rotation axes.
        spread_deg: f64,
        /// The threshold.
        min_spread_deg: f64,
    },
    /// A number in the input is NaN or infinite.
    #[error("{0} is not a finite number")]
    NotFinite(String),
    /// The sphere radius is not a positive length.
    #[error("sphere radius {0} mm is not a positive length")]
    InvalidRadius(f64),
    /// No scan has any point.
    #[error("the sphere was never hit: all {scans} scans have no points")]
    SphereNeverHit {
        /// Scans given.
        scans: usize,
    },
    /// A scan has too few points to fit its arc.
    #[error("scan {scan} has {points} points, at least {min} are needed")]
    TooFewPointsInScan {
        /// 0-based scan index.
        scan: usize,
        /// Points in it.
        points: usize,
        /// Points needed.
        min: usize,
    },
    /// A scan's points are not an arc of a sphere of the given radius.
    #[error(
        "scan {scan} is not an arc of the sphere: its points fit a circle of radius {fitted_radius_mm:.3} mm, \
         the sphere's radius is {sphere_radius_mm} mm (wrong radius, or table and stand points left in)"
    )]
    NotOnSphere {
        /// 0-based scan index.
        scan: usize,
        /// Radius of the circle through its points (NaN if they are on a line).
        fitted_radius_mm: f64,
        /// The sphere's radius.
        sphere_radius_mm: f64,
    },
    /// The least-squares fit did not settle.
    #[error("the fit did not converge in {iterations} iterations (rms residual {rms_mm:.4} mm)")]
    NoConvergence {
        /// Iterations run.
        iterations: usize,
        /// Root-mean-square residual where it stopped.
        rms_mm: f64,
    },
}

/// Which method produced a calibration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Tsai–Lenz from pose pairs.
    Tsai,
    /// Least squares on sphere scans.
    Sphere,
}

/// How well the calibration explains its input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Residuals {
    /// Disagreement of `AX` and `XB` over the station pairs used.
    Motion {
        /// Station pairs used.
        motions: usize,
        /// RMS of the rotation disagreement, degrees.
        rotation_rms_deg: f64,
        /// Largest rotation disagreement, degrees.
        rotation_max_deg: f64,
        /// RMS of the translation disagreement, mm.
        translation_rms_mm: f64,
        /// Largest translation disagreement, mm.
        translation_max_mm: f64,
    },
    /// Distances of the profile points to the fitted sphere.
    Sphere {
        /// Scans used.
        scans: usize,
        /// Points used.
        points: usize,
        /// RMS distance, mm.
        rms_mm: f64,
        /// Largest distance, mm.
        max_mm: f64,
        /// Levenberg–Marquardt iterations.
        iterations: usize,
    },
}

/// A hand-eye calibration: the output file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// The method used.
    pub method: Method,
    /// The sensor frame in the TCP frame, `T_S^T`.
    #[serde(with = "crate::pose::record")]
    pub sensor_in_tcp: Isometry3<f64>,
    /// How well it fits.
    pub residuals: Residuals,
    /// The fitted sphere centre, in the frame of the TCP poses (sphere method only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sphere_centre_mm: Option<Point3<f64>>,
}

/// Checks that relative rotations between `rotations` (all pairs) are large enough and
/// about at least two axes; returns the number of pairs rotating by at least
/// `min_rotation_deg`.
fn check_rotation_diversity(
    rotations: &[UnitQuaternion<f64>],
    min_rotation_deg: f64,
    min_axis_spread_deg: f64,
) -> Result<usize, HandEyeError> {
    let mut moments = Matrix3::zeros();
    let mut usable = 0;
    for (i, a) in rotations.iter().enumerate() {
        for b in &rotations[i + 1..] {
            let rel = a.inverse() * b;
            if let Some(axis) = rel.axis()
                && rel.angle().to_degrees() >= min_rotation_deg
            {
                moments += axis.into_inner() * axis.transpose();
                usable += 1;
            }
        }
    }
    if usable < 2 {
        return Err(HandEyeError::TooFewMotions {
            usable,
            min_rotation_deg,
        });
    }
    let mut ev: Vec<f64> = SymmetricEigen::new(moments)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    ev.sort_by(|a, b| b.total_cmp(a));
    // Two axes at an angle α give eigenvalues 1 ± cos α, a ratio of tan²(α/2): report the
    // spread as the angle that ratio corresponds to.
    let spread_deg = (2.0 * (ev[1].max(0.0) / ev[0]).sqrt().atan()).to_degrees();
    if spread_deg < min_axis_spread_deg {
        return Err(HandEyeError::SingleAxis {
            spread_deg,
            min_spread_deg: min_axis_spread_deg,
        });
    }
    Ok(usable)
}

/// Checks that a parameter is finite and within `(lo, hi)`.
fn check_range(
    name: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    why: &'static str,
) -> Result<(), HandEyeError> {
    if value.is_finite() && value > lo && value < hi {
        Ok(())
    } else {
        Err(HandEyeError::InvalidParams { name, value, why })
    }
}

fn rms_max(values: impl Iterator<Item = f64>) -> (f64, f64, usize) {
    let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0usize);
    for v in values {
        sum += v * v;
        max = max.max(v.abs());
        n += 1;
    }
    ((sum / n.max(1) as f64).sqrt(), max, n)
}

#[cfg(test)]
pub(crate) mod testutil {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    use rand::Rng;
    use rand_distr::{Distribution, Normal, UnitSphere};

    /// A random rotation of `angle` radians about a random axis.
    pub fn rotation(rng: &mut impl Rng, angle: f64) -> UnitQuaternion<f64> {
        let a: [f64; 3] = UnitSphere.sample(rng);
        UnitQuaternion::from_scaled_axis(Vector3::from(a) * angle)
    }

    /// `pose` disturbed by Gaussian noise: `sigma_mm` per axis on its position, `sigma_deg`
    /// per axis of rotation about its own origin.
    pub fn jitter(
        rng: &mut impl Rng,
        pose: &Isometry3<f64>,
        sigma_mm: f64,
        sigma_deg: f64,
    ) -> Isometry3<f64> {
        let t = Normal::new(0.0, sigma_mm).expect("sigma");
        let r = Normal::new(0.0, sigma_deg.to_radians()).expect("sigma");
        let dt = Vector3::new(t.sample(rng), t.sample(rng), t.sample(rng));
        let dr = Vector3::new(r.sample(rng), r.sample(rng), r.sample(rng));
        Translation3::from(dt) * pose * UnitQuaternion::from_scaled_axis(dr)
    }

    /// Translation and rotation distance of two poses, mm and degrees.
    pub fn distance(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
        (
            (a.translation.vector - b.translation.vector).norm(),
            a.rotation.angle_to(&b.rotation).to_degrees(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn diversity_check_measures_the_axis_spread() {
        let about = |axis: Vector3<f64>, deg: f64| {
            UnitQuaternion::from_scaled_axis(axis.normalize() * deg.to_radians())
        };
        let one_axis = [
            about(Vector3::z(), 0.0),
            about(Vector3::z(), 20.0),
            about(Vector3::z(), 45.0),
        ];
        assert!(matches!(
            check_rotation_diversity(&one_axis, 5.0, 10.0),
            Err(HandEyeError::SingleAxis { .. })
        ));
        let two_axes = [
            about(Vector3::z(), 0.0),
            about(Vector3::z(), 30.0),
            about(Vector3::x(), 30.0),
        ];
        assert_eq!(check_rotation_diversity(&two_axes, 5.0, 10.0), Ok(3));
        let tiny = [
            about(Vector3::z(), 0.0),
            about(Vector3::x(), 1.0),
            about(Vector3::y(), 1.0),
        ];
        assert!(matches!(
            check_rotation_diversity(&tiny, 5.0, 10.0),
            Err(HandEyeError::TooFewMotions { usable: 0, .. })
        ));
    }

    #[test]
    fn output_file_round_trips() {
        let cal = Calibration {
            method: Method::Tsai,
            sensor_in_tcp: Isometry3::translation(1.0, 2.0, 3.0),
            residuals: Residuals::Motion {
                motions: 3,
                rotation_rms_deg: 0.01,
                rotation_max_deg: 0.02,
                translation_rms_mm: 0.03,
                translation_max_mm: 0.04,
            },
            sphere_centre_mm: None,
        };
        let json = serde_json::to_string(&cal).expect("writes");
        assert!(
            json.contains(r#""kind":"motion""#) && !json.contains("sphere_centre"),
            "{json}"
        );
        let back: Calibration = serde_json::from_str(&json).expect("reads");
        assert_eq!(back, cal);
    }
}
