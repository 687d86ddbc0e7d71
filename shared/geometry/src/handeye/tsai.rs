//! Tsai–Lenz hand-eye calibration from pose pairs: `AX = XB`.
//!
//! At station `k` the robot reports the TCP pose `G_k` (in a frame fixed to the target)
//! and the sensor measures the target pose `C_k`. The target does not move, so
//! `G_j X C_j = G_i X C_i`, i.e. `A X = X B` with `A = G_j⁻¹ G_i` (TCP motion) and
//! `B = C_j C_i⁻¹` (target motion seen by the sensor), for every pair of stations.
//!
//! Rotation first (Tsai & Lenz 1989, §III): with `P = 2 sin(θ/2)·axis` of each motion and
//! `g = tan(θ_X/2)·axis_X`, every pair gives `skew(P_A + P_B)·g = P_B − P_A`, solved for `g`
//! in least squares. Then the translation: `(R_A − I)·t_X = R_X·t_B − t_A`, in least
//! squares. `g` is infinite for a mount turned by half a turn — a common case, a sensor
//! looking down from a TCP whose z points up — so the rotation is solved four times, for
//! `X·Q⁻¹` with `Q` the identity and the half turns about x, y and z (one of them is at
//! most 120° from any rotation), and the one that best fits the motions is kept.

use std::f64::consts::PI;

use nalgebra::{Isometry3, Matrix3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::{
    Calibration, HandEyeError, Method, Residuals, check_range, check_rotation_diversity, rms_max,
};

/// One station: the TCP pose reported by the robot and the target pose seen by the sensor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PosePair {
    /// The TCP in a frame fixed to the target, `G_k`.
    #[serde(with = "crate::pose::record")]
    pub tcp: Isometry3<f64>,
    /// The calibration target in the sensor frame, `C_k`.
    #[serde(with = "crate::pose::record")]
    pub target_in_sensor: Isometry3<f64>,
}

/// Parameters of [`tsai_lenz`]; checked by [`TsaiParams::check`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TsaiParams {
    /// Station pairs whose TCP rotates by less than this (degrees) are not used: their
    /// rotation axis is lost in the noise. Default 5.
    pub min_rotation_deg: f64,
    /// Refuse input whose rotation axes spread less than this (degrees). Default 10.
    pub min_axis_spread_deg: f64,
}

impl Default for TsaiParams {
    fn default() -> Self {
        Self {
            min_rotation_deg: 5.0,
            min_axis_spread_deg: 10.0,
        }
    }
}

/// TsaiParams that passed [`TsaiParams::check`].
pub type ValidTsaiParams = layerguard_params::Valid<TsaiParams>;

impl TsaiParams {
    /// Sets [`TsaiParams::min_rotation_deg`].
    pub fn min_rotation_deg(mut self, deg: f64) -> Self {
        self.min_rotation_deg = deg;
        self
    }

    /// Sets [`TsaiParams::min_axis_spread_deg`].
    pub fn min_axis_spread_deg(mut self, deg: f64) -> Self {
        self.min_axis_spread_deg = deg;
        self
    }

    /// Checks the ranges: rotation in (0°, 180°), spread in (0°, 90°).
    pub fn check(self) -> Result<ValidTsaiParams, HandEyeError> {
        check_range(
            "min_rotation_deg",
            self.min_rotation_deg,
            0.0,
            180.0,
            "an angle in (0°, 180°)",
        )?;
        check_range(
            "min_axis_spread_deg",
            self.min_axis_spread_deg,
            0.0,
            90.0,
            "an angle in (0°, 90°)",
        )?;
        Ok(layerguard_params::Valid::checked(self))
    }
}

/// The Tsai–Lenz input file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TsaiInput {
    /// The stations, at least three.
    pub pairs: Vec<PosePair>,
    /// Parameters (defaults if absent).
    #[serde(default)]
    pub params: TsaiParams,
}

/// A motion between two stations.
struct Motion {
    a: Isometry3<f64>,
    b: Isometry3<f64>,
}

/// `2 sin(θ/2)·axis`: Tsai's rotation vector.
fn tsai_vector(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    // The imaginary part of a unit quaternion is sin(θ/2)·axis; w ≥ 0 keeps θ ≤ π.
    let s = if q.w < 0.0 { -2.0 } else { 2.0 };
    q.imag() * s
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    v.cross_matrix()
}

/// Least-squares rotation of `X = Y·Q` for the motions, with `Q` given; `None` if the
/// system is singular (Y is near a half turn).
fn solve_rotation(motions: &[Motion], q: &UnitQuaternion<f64>) -> Option<UnitQuaternion<f64>> {
    let mut m = Matrix3::zeros();
    let mut v = Vector3::zeros();
    for mo in motions {
        let pa = tsai_vector(&mo.a.rotation);
        // A Y Q = Y Q B  ⇔  A Y = Y (Q B Q⁻¹).
        let pb = tsai_vector(&(q * mo.b.rotation * q.inverse()));
        let s = skew(&(pa + pb));
        m += s.transpose() * s;
        v += s.transpose() * (pb - pa);
    }
    let g = m.cholesky()?.solve(&v);
    g.iter()
        .all(|c| c.is_finite())
        .then(|| UnitQuaternion::from_quaternion(Quaternion::new(1.0, g.x, g.y, g.z)) * q)
}

fn rotation_misfit(motions: &[Motion], rx: &UnitQuaternion<f64>) -> f64 {
    motions
        .iter()
        .map(|m| (m.a.rotation * rx).angle_to(&(rx * m.b.rotation)).powi(2))
        .sum()
}

/// `T_S^T` from pose pairs by Tsai–Lenz, with the residuals of `AX = XB` over the station
/// pairs used.
pub fn tsai_lenz(
    pairs: &[PosePair],
    params: &ValidTsaiParams,
) -> Result<Calibration, HandEyeError> {
    if pairs.len() < 3 {
        return Err(HandEyeError::TooFewPoses {
            got: pairs.len(),
            need: 3,
        });
    }
    for (k, p) in pairs.iter().enumerate() {
        for (name, pose) in [("tcp", &p.tcp), ("target_in_sensor", &p.target_in_sensor)] {
            let finite = pose
                .translation
                .vector
                .iter()
                .chain(pose.rotation.coords.iter())
                .all(|v| v.is_finite());
            if !finite {
                return Err(HandEyeError::NotFinite(format!("pair {k} {name}")));
            }
        }
    }
    let rotations: Vec<_> = pairs.iter().map(|p| p.tcp.rotation).collect();
    check_rotation_diversity(
        &rotations,
        params.min_rotation_deg,
        params.min_axis_spread_deg,
    )?;

    let min_rotation = params.min_rotation_deg.to_radians();
    let mut motions = Vec::new();
    for (i, pi) in pairs.iter().enumerate() {
        for pj in &pairs[i + 1..] {
            let a = pj.tcp.inverse() * pi.tcp;
            if a.rotation.angle() >= min_rotation {
                motions.push(Motion {
                    a,
                    b: pj.target_in_sensor * pi.target_in_sensor.inverse(),
                });
            }
        }
    }

    let candidates = [
        Vector3::zeros(),
        Vector3::x() * PI,
        Vector3::y() * PI,
        Vector3::z() * PI,
    ];
    let rx = candidates
        .iter()
        .filter_map(|axis| solve_rotation(&motions, &UnitQuaternion::from_scaled_axis(*axis)))
        .min_by(|a, b| rotation_misfit(&motions, a).total_cmp(&rotation_misfit(&motions, b)))
        .ok_or(HandEyeError::SingleAxis {
            spread_deg: 0.0,
            min_spread_deg: params.min_axis_spread_deg,
        })?;

    let mut m = Matrix3::zeros();
    let mut v = Vector3::zeros();
    for mo in &motions {
        let c = mo.a.rotation.to_rotation_matrix().into_inner() - Matrix3::identity();
        let d = rx * mo.b.translation.vector - mo.a.translation.vector;
        m += c.transpose() * c;
        v += c.transpose() * d;
    }
    let t = m
        .cholesky()
        .map(|c| c.solve(&v))
        .ok_or(HandEyeError::SingleAxis {
            spread_deg: 0.0,
            min_spread_deg: params.min_axis_spread_deg,
        })?;
    let x = Isometry3::from_parts(Translation3::from(t), rx);

    let (rotation_rms, rotation_max, n) = rms_max(motions.iter().map(|m| {
        (m.a.rotation * rx)
            .angle_to(&(rx * m.b.rotation))
            .to_degrees()
    }));
    let (translation_rms, translation_max, _) = rms_max(
        motions
            .iter()
            .map(|m| ((m.a * x).translation.vector - (x * m.b).translation.vector).norm()),
    );
    Ok(Calibration {
        method: Method::Tsai,
        sensor_in_tcp: x,
        residuals: Residuals::Motion {
            motions: n,
            rotation_rms_deg: rotation_rms,
            rotation_max_deg: rotation_max,
            translation_rms_mm: translation_rms,
            translation_max_mm: translation_max,
        },
        sphere_centre_mm: None,
    })
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{distance, jitter, rotation};
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Stations looking at a fixed target from above it, the TCP rotated 15° to 40° about random axes.
    fn stations(
        rng: &mut ChaCha8Rng,
        x: &Isometry3<f64>,
        n: usize,
        noise: (f64, f64),
    ) -> Vec<PosePair> {
        let target =
            Isometry3::from_parts(Translation3::new(1600.0, 50.0, 900.0), rotation(rng, 0.4));
        (0..n)
            .map(|_| {
                let angle = rng.gen_range(15f64..40.0).to_radians();
                let offset = Vector3::new(
                    rng.gen_range(-80.0..80.0),
                    rng.gen_range(-80.0..80.0),
                    rng.gen_range(250.0..400.0),
                );
                let tcp = Isometry3::from_parts(
                    Translation3::from(target.translation.vector + offset),
                    rotation(rng, angle),
                );
                let seen = x.inverse() * tcp.inverse() * target;
                PosePair {
                    tcp: jitter(rng, &tcp, noise.0, noise.1),
                    target_in_sensor: jitter(rng, &seen, noise.0, noise.1),
                }
            })
            .collect()
    }

    #[test]
    fn recovers_mounts_with_noise_including_half_turns() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mounts = [
            Isometry3::from_parts(
                Translation3::new(80.0, -30.0, -250.0),
                UnitQuaternion::from_euler_angles(PI, 0.05, 0.3),
            ),
            Isometry3::from_parts(
                Translation3::new(-40.0, 60.0, 120.0),
                UnitQuaternion::from_euler_angles(0.2, -0.4, 1.0),
            ),
            Isometry3::from_parts(
                Translation3::new(10.0, 5.0, 90.0),
                UnitQuaternion::from_scaled_axis(Vector3::y() * PI),
            ),
        ];
        for x in mounts {
            // Noise: 0.01 mm and 0.003° on each robot pose, 0.01 mm and 0.003° on each measured target pose.
            let pairs = stations(&mut rng, &x, 20, (0.01, 0.003));
            let cal = tsai_lenz(&pairs, &TsaiParams::default().check().expect("params"))
                .expect("calibrates");
            let (dt, dr) = distance(&cal.sensor_in_tcp, &x);
            assert!(dt < 0.1 && dr < 0.05, "error {dt:.4} mm {dr:.4}° for {x:?}");
            let Residuals::Motion {
                motions,
                rotation_rms_deg,
                translation_rms_mm,
                ..
            } = cal.residuals
            else {
                panic!("motion residuals expected");
            };
            assert!(motions > 150 && motions <= 20 * 19 / 2, "{motions}");
            assert!(
                rotation_rms_deg < 0.05 && translation_rms_mm < 0.5,
                "{rotation_rms_deg} {translation_rms_mm}"
            );
        }
    }

    #[test]
    fn noise_free_input_is_solved_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let x = Isometry3::from_parts(
            Translation3::new(55.0, -12.0, 140.0),
            UnitQuaternion::from_euler_angles(2.9, 0.1, -0.7),
        );
        let pairs = stations(&mut rng, &x, 4, (0.0, 0.0));
        let cal =
            tsai_lenz(&pairs, &TsaiParams::default().check().expect("params")).expect("calibrates");
        let (dt, dr) = distance(&cal.sensor_in_tcp, &x);
        assert!(dt < 1e-6 && dr < 1e-7, "{dt} {dr}");
    }

    #[test]
    fn degenerate_input_is_refused_with_the_reason() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let x = Isometry3::translation(50.0, 0.0, 100.0);
        let pairs = stations(&mut rng, &x, 6, (0.0, 0.0));
        assert_eq!(
            tsai_lenz(&pairs[..2], &TsaiParams::default().check().expect("params")),
            Err(HandEyeError::TooFewPoses { got: 2, need: 3 })
        );

        // All TCP rotations about the tool z axis.
        let target = Isometry3::translation(1600.0, 0.0, 900.0);
        let about_z: Vec<PosePair> = (0..6)
            .map(|k| {
                let tcp = Isometry3::from_parts(
                    Translation3::new(1600.0, 0.0, 1200.0),
                    UnitQuaternion::from_scaled_axis(Vector3::z() * (0.2 * f64::from(k))),
                );
                PosePair {
                    tcp,
                    target_in_sensor: x.inverse() * tcp.inverse() * target,
                }
            })
            .collect();
        let err = tsai_lenz(&about_z, &TsaiParams::default().check().expect("params")).unwrap_err();
        assert!(matches!(err, HandEyeError::SingleAxis { .. }), "{err}");
        assert!(err.to_string().contains("one axis"));

        // Translations only.
        let shifted: Vec<PosePair> = (0..5)
            .map(|k| {
                let tcp = Isometry3::translation(1500.0 + 10.0 * f64::from(k), 0.0, 1200.0);
                PosePair {
                    tcp,
                    target_in_sensor: x.inverse() * tcp.inverse() * target,
                }
            })
            .collect();
        assert!(matches!(
            tsai_lenz(&shifted, &TsaiParams::default().check().expect("params")),
            Err(HandEyeError::TooFewMotions { .. })
        ));

        let bad = TsaiParams::default().min_axis_spread_deg(f64::NAN).check();
        assert!(matches!(bad, Err(HandEyeError::InvalidParams { .. })));
    }

    #[test]
    fn input_file_parses_with_default_params() {
        let json = r#"{"pairs":[{"tcp":{"translation_mm":[1,2,3],"quaternion_wxyz":[1,0,0,0]},
            "target_in_sensor":{"translation_mm":[0,0,150],"quaternion_wxyz":[0,1,0,0]}}]}"#;
        let input: TsaiInput = serde_json::from_str(json).expect("parses");
        assert_eq!(input.pairs.len(), 1);
        assert_eq!(input.params, TsaiParams::default());
        assert!(serde_json::from_str::<TsaiInput>(r#"{"pairs":[],"param":{}}"#).is_err());
    }
}
