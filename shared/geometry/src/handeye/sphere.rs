//! Hand-eye calibration of a line profiler from scans of a sphere of known radius.
//!
//! Scan `i` is taken with the TCP at `G_i` (in a frame fixed to the sphere); its profile
//! points `p = (x, 0, z)` lie on the sphere: `|G_i·X·p − c| = r`. The mount `X = T_S^T` (6
//! dof) and the centre `c` (3) minimise the sum of squared distances to the surface,
//! `Σ (|G_i·X·p − c| − r)²`, by Levenberg–Marquardt with the rotation updated on the
//! manifold (`R ← R·exp(δ)`) and an analytic Jacobian.
//!
//! The start: the given rough mount, and a centre found from it. A profile of a sphere is
//! a circle arc in the laser plane; its circle (centre `(x₀, z₀)`, radius `ρ`) puts the
//! sphere centre at `(x₀, ±√(r² − ρ²), z₀)` in the sensor frame, on one side of the plane
//! or the other. Mapped through the rough mount, one of each scan's two candidates falls
//! near the true centre: the start is the mean of the candidates that agree.
//!
//! Taking the scans: move the sphere over the whole field of view (across the line and
//! through the depth range) — the mount's rotation is seen only through that spread —
//! tilt and turn the tool about two different axes, and cut the sphere a few mm off its
//! equator, on both sides: the distance of the laser plane from the centre is seen through
//! the arc's radius, which hardly changes near the equator.

use nalgebra::{
    Isometry3, Matrix3, Point2, Point3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3,
};
use serde::{Deserialize, Serialize};

use super::lm::{Problem, minimize};
use super::{
    Calibration, HandEyeError, Method, Residuals, check_range, check_rotation_diversity, rms_max,
};

/// One scan of the sphere: the TCP pose and the profile.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphereScan {
    /// The TCP in a frame fixed to the sphere, `G_i`.
    #[serde(with = "crate::pose::record")]
    pub tcp: Isometry3<f64>,
    /// Profile points `(x, z)`, mm: the sensor-frame points `(x, 0, z)`. Sphere points only.
    pub profile: Vec<Point2<f64>>,
}

/// Parameters of [`sphere`]; checked by [`SphereParams::check`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SphereParams {
    /// Fewest scans accepted. Default 5 (9 unknowns, each arc fixes about 3).
    pub min_scans: usize,
    /// Fewest points a scan may have. Default 20; at least 3 (a circle).
    pub min_points_per_scan: usize,
    /// Scan pairs whose TCP rotates by less than this (degrees) do not count towards the
    /// rotation diversity. Default 5.
    pub min_rotation_deg: f64,
    /// Refuse scans whose relative rotation axes spread less than this (degrees): about a
    /// single axis the mount's offset along it cannot be told from the centre. Default 10.
    pub min_axis_spread_deg: f64,
    /// A profile whose circle is larger than the sphere by more than this fraction of the
    /// radius is not on the sphere. Default 0.05.
    pub arc_radius_tolerance: f64,
    /// Levenberg–Marquardt iterations. Default 100.
    pub max_iterations: usize,
    /// Stop when a step lowers the cost by less than this fraction. Default 1e-12.
    pub tolerance: f64,
}

impl Default for SphereParams {
    fn default() -> Self {
        Self {
            min_scans: 5,
            min_points_per_scan: 20,
            min_rotation_deg: 5.0,
            min_axis_spread_deg: 10.0,
            arc_radius_tolerance: 0.05,
            max_iterations: 100,
            tolerance: 1e-12,
        }
    }
}

/// SphereParams that passed [`SphereParams::check`].
pub type ValidSphereParams = layerguard_params::Valid<SphereParams>;

impl SphereParams {
    /// Sets [`SphereParams::min_scans`].
    pub fn min_scans(mut self, n: usize) -> Self {
        self.min_scans = n;
        self
    }

    /// Sets [`SphereParams::min_points_per_scan`].
    pub fn min_points_per_scan(mut self, n: usize) -> Self {
        self.min_points_per_scan = n;
        self
    }

    /// Sets [`SphereParams::min_axis_spread_deg`].
    pub fn min_axis_spread_deg(mut self, deg: f64) -> Self {
        self.min_axis_spread_deg = deg;
        self
    }

    /// Sets [`SphereParams::max_iterations`].
    pub fn max_iterations(mut self, n: usize) -> Self {
        self.max_iterations = n;
        self
    }

    /// Checks the ranges.
    pub fn check(self) -> Result<ValidSphereParams, HandEyeError> {
        if self.min_scans < 3 {
            return Err(HandEyeError::InvalidParams {
                name: "min_scans",
                value: self.min_scans as f64,
                why: "at least 3 (9 unknowns)",
            });
        }
        if self.min_points_per_scan < 3 {
            return Err(HandEyeError::InvalidParams {
                name: "min_points_per_scan",
                value: self.min_points_per_scan as f64,
                why: "at least 3 (a circle)",
            });
        }
        if self.max_iterations == 0 {
            return Err(HandEyeError::InvalidParams {
                name: "max_iterations",
                value: 0.0,
                why: "at least 1",
            });
        }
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
        check_range(
            "arc_radius_tolerance",
            self.arc_radius_tolerance,
            0.0,
            1.0,
            "a fraction in (0, 1)",
        )?;
        check_range(
            "tolerance",
            self.tolerance,
            0.0,
            1.0,
            "a fraction in (0, 1)",
        )?;
        Ok(layerguard_params::Valid::checked(self))
    }
}

/// The sphere input file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphereInput {
    /// The sphere's radius, mm.
    pub sphere_radius_mm: f64,
    /// A rough mount to start from (within some 20 mm and 10°).
    #[serde(with = "crate::pose::record")]
    pub initial_sensor_in_tcp: Isometry3<f64>,
    /// The scans.
    pub scans: Vec<SphereScan>,
    /// Parameters (defaults if absent).
    #[serde(default)]
    pub params: SphereParams,
}

/// The sensor-frame point of a profile point.
fn lift(p: &Point2<f64>) -> Vector3<f64> {
    Vector3::new(p.x, 0.0, p.y)
}

/// Algebraic (Kåsa) circle fit of `x² + z² + D·x + E·z + F = 0`: centre and radius, or
/// `None` for points on a line.
fn fit_circle(points: &[Point2<f64>]) -> Option<(Point2<f64>, f64)> {
    // Centred coordinates keep the normal equations well conditioned far from the origin.
    let n = points.len() as f64;
    let mean = points
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + Vector3::new(p.x, p.y, 0.0))
        / n;
    let mut m = Matrix3::zeros();
    let mut v = Vector3::zeros();
    for p in points {
        let (x, z) = (p.x - mean.x, p.y - mean.y);
        let row = Vector3::new(x, z, 1.0);
        m += row * row.transpose();
        v -= row * (x * x + z * z);
    }
    let s = m.cholesky()?.solve(&v);
    let (cx, cz) = (-s.x / 2.0, -s.y / 2.0);
    let r2 = cx * cx + cz * cz - s.z;
    (r2.is_finite() && r2 > 0.0 && m.determinant().abs() > 1e-12 * m.norm().powi(3))
        .then(|| (Point2::new(cx + mean.x, cz + mean.y), r2.sqrt()))
}

struct SphereFit<'a> {
    scans: &'a [SphereScan],
    radius: f64,
}

#[derive(Clone)]
struct State {
    mount: Isometry3<f64>,
    centre: Vector3<f64>,
}

impl SphereFit<'_> {
    fn for_each_residual(
        &self,
        s: &State,
        mut f: impl FnMut(&SphereScan, &Vector3<f64>, &Vector3<f64>, f64),
    ) {
        for scan in self.scans {
            let g = scan.tcp * s.mount;
            for p in &scan.profile {
                let sp = lift(p);
                let d = g * Point3::from(sp) - Point3::from(s.centre);
                f(scan, &sp, &d, d.norm() - self.radius);
            }
        }
    }
}

impl Problem<9> for SphereFit<'_> {
    type State = State;

    fn cost(&self, s: &State) -> f64 {
        let mut cost = 0.0;
        self.for_each_residual(s, |_, _, _, e| cost += e * e);
        cost
    }

    fn normal_equations(&self, s: &State) -> (f64, SMatrix<f64, 9, 9>, SVector<f64, 9>) {
        let mut jtj = SMatrix::<f64, 9, 9>::zeros();
        let mut jtr = SVector::<f64, 9>::zeros();
        let mut cost = 0.0;
        let rx = s.mount.rotation;
        self.for_each_residual(s, |scan, p, d, e| {
            let Some(n) = d.try_normalize(1e-12) else {
                return;
            };
            // e = |R_i (R_x p + t_x) + t_i − c| − r, with R_x ← R_x·exp(δθ):
            // ∂e/∂δθ = (p × u)ᵀ with u = R_xᵀ R_iᵀ n, ∂e/∂t_x = nᵀ R_i, ∂e/∂c = −nᵀ.
            let ri_n = scan.tcp.rotation.inverse() * n;
            let u = rx.inverse() * ri_n;
            let dtheta = p.cross(&u);
            let mut row = SVector::<f64, 9>::zeros();
            row.fixed_rows_mut::<3>(0).copy_from(&dtheta);
            row.fixed_rows_mut::<3>(3).copy_from(&ri_n);
            row.fixed_rows_mut::<3>(6).copy_from(&-n);
            jtj.syger(1.0, &row, &row, 1.0);
            jtr += row * e;
            cost += e * e;
        });
        (cost, jtj, jtr)
    }

    fn retract(&self, s: &State, delta: &SVector<f64, 9>) -> State {
        let dtheta = delta.fixed_rows::<3>(0).into_owned();
        let dt = delta.fixed_rows::<3>(3).into_owned();
        let dc = delta.fixed_rows::<3>(6).into_owned();
        State {
            mount: Isometry3::from_parts(
                Translation3::from(s.mount.translation.vector + dt),
                s.mount.rotation * UnitQuaternion::from_scaled_axis(dtheta),
            ),
            centre: s.centre + dc,
        }
    }
}

/// Checks the scans and returns, per scan, the two candidate sphere centres in the
/// sensor frame (either side of the laser plane).
fn arc_centres(
    scans: &[SphereScan],
    radius: f64,
    params: &SphereParams,
) -> Result<Vec<[Vector3<f64>; 2]>, HandEyeError> {
    if scans.iter().all(|s| s.profile.is_empty()) {
        return Err(HandEyeError::SphereNeverHit { scans: scans.len() });
    }
    let mut out = Vec::with_capacity(scans.len());
    for (k, scan) in scans.iter().enumerate() {
        let finite_pose = scan
            .tcp
            .translation
            .vector
            .iter()
            .chain(scan.tcp.rotation.coords.iter())
            .all(|v| v.is_finite());
        if !finite_pose {
            return Err(HandEyeError::NotFinite(format!("scan {k} tcp")));
        }
        if let Some(i) = scan
            .profile
            .iter()
            .position(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(HandEyeError::NotFinite(format!("scan {k} point {i}")));
        }
        if scan.profile.len() < params.min_points_per_scan {
            return Err(HandEyeError::TooFewPointsInScan {
                scan: k,
                points: scan.profile.len(),
                min: params.min_points_per_scan,
            });
        }
        let not_on_sphere = |rho: f64| HandEyeError::NotOnSphere {
            scan: k,
            fitted_radius_mm: rho,
            sphere_radius_mm: radius,
        };
        let (centre, rho) = fit_circle(&scan.profile).ok_or_else(|| not_on_sphere(f64::NAN))?;
        if rho > radius * (1.0 + params.arc_radius_tolerance) {
            return Err(not_on_sphere(rho));
        }
        let off_plane = (radius * radius - rho * rho).max(0.0).sqrt();
        out.push([
            Vector3::new(centre.x, off_plane, centre.y),
            Vector3::new(centre.x, -off_plane, centre.y),
        ]);
    }
    Ok(out)
}

/// The starting centre: the mean of each scan's candidate nearest to a common point,
/// trying both candidates of the first scan as that point and keeping the tighter cluster.
fn initial_centre(
    scans: &[SphereScan],
    candidates: &[[Vector3<f64>; 2]],
    mount: &Isometry3<f64>,
) -> Vector3<f64> {
    let in_world: Vec<[Vector3<f64>; 2]> = scans
        .iter()
        .zip(candidates)
        .map(|(s, c)| c.map(|v| (s.tcp * mount * Point3::from(v)).coords))
        .collect();
    let cluster = |anchor: Vector3<f64>| {
        let chosen: Vec<Vector3<f64>> = in_world
            .iter()
            .map(|[a, b]| {
                if (a - anchor).norm() <= (b - anchor).norm() {
                    *a
                } else {
                    *b
                }
            })
            .collect();
        let mean = chosen.iter().sum::<Vector3<f64>>() / chosen.len() as f64;
        let spread: f64 = chosen.iter().map(|c| (c - mean).norm_squared()).sum();
        (mean, spread)
    };
    let (a, b) = (cluster(in_world[0][0]), cluster(in_world[0][1]));
    if a.1 <= b.1 { a.0 } else { b.0 }
}

/// `T_S^T` of a line profiler from scans of a sphere of radius `radius_mm`, starting from
/// the rough mount `initial`. Residuals are the points' distances to the fitted sphere.
pub fn sphere(
    scans: &[SphereScan],
    radius_mm: f64,
    initial: &Isometry3<f64>,
    params: &ValidSphereParams,
) -> Result<Calibration, HandEyeError> {
    if !(radius_mm.is_finite() && radius_mm > 0.0) {
        return Err(HandEyeError::InvalidRadius(radius_mm));
    }
    if scans.len() < params.min_scans {
        return Err(HandEyeError::TooFewPoses {
            got: scans.len(),
            need: params.min_scans,
        });
    }
    let candidates = arc_centres(scans, radius_mm, params)?;
    let rotations: Vec<_> = scans.iter().map(|s| s.tcp.rotation).collect();
    check_rotation_diversity(
        &rotations,
        params.min_rotation_deg,
        params.min_axis_spread_deg,
    )?;

    let problem = SphereFit {
        scans,
        radius: radius_mm,
    };
    let start = State {
        mount: *initial,
        centre: initial_centre(scans, &candidates, initial),
    };
    let outcome = minimize(&problem, start, params.max_iterations, params.tolerance);
    let points: usize = scans.iter().map(|s| s.profile.len()).sum();
    let rms = (outcome.cost / points as f64).sqrt();
    if !outcome.converged {
        return Err(HandEyeError::NoConvergence {
            iterations: outcome.iterations,
            rms_mm: rms,
        });
    }
    let mut distances = Vec::with_capacity(points);
    problem.for_each_residual(&outcome.state, |_, _, _, e| distances.push(e));
    let (rms_mm, max_mm, points) = rms_max(distances.into_iter());
    Ok(Calibration {
        method: Method::Sphere,
        sensor_in_tcp: outcome.state.mount,
        residuals: Residuals::Sphere {
            scans: scans.len(),
            points,
            rms_mm,
            max_mm,
            iterations: outcome.iterations,
        },
        sphere_centre_mm: Some(Point3::from(outcome.state.centre)),
    })
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{distance, jitter, rotation};
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};
    use std::f64::consts::PI;

    const RADIUS: f64 = 12.7;

    /// A sensor mounted beside the laser head, looking down while the TCP z points up.
    fn mount() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(85.0, -20.0, -320.0),
            UnitQuaternion::from_euler_angles(PI, 0.08, 0.15),
        )
    }

    /// Scans of a sphere at `centre` from sensor poses tilted up to 30°, the sphere placed
    /// over the field of view (x ±15 mm, depth 125–175 mm: the mount's rotation is seen
    /// through that spread) and cut 3 to 10 mm off its equator, 150 points per arc.
    fn scans(
        rng: &mut ChaCha8Rng,
        x: &Isometry3<f64>,
        n: usize,
        noise: (f64, f64, f64),
    ) -> Vec<SphereScan> {
        let centre = Point3::new(1580.0, 10.0, 880.0);
        let z_noise = Normal::new(0.0, noise.2.max(1e-300)).expect("sigma");
        (0..n)
            .map(|_| {
                // Sensor orientation: looking down (sensor z = world −z), then tilted.
                let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
                let tilt_angle = rng.gen_range(5f64..30.0).to_radians();
                let tilt = rotation(rng, tilt_angle);
                let spin =
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.gen_range(-PI..PI));
                let r_s = tilt * spin * down;
                let side = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
                let in_sensor = Vector3::new(
                    rng.gen_range(-15.0..15.0),
                    side * rng.gen_range(3.0..10.0),
                    rng.gen_range(125.0..175.0),
                );
                let sensor =
                    Isometry3::from_parts(Translation3::from(centre.coords - r_s * in_sensor), r_s);
                let tcp = sensor * x.inverse();
                let rho = (RADIUS * RADIUS - in_sensor.y * in_sensor.y).sqrt();
                let profile = (0..150)
                    .map(|k| {
                        let phi = (-70.0 + 140.0 * f64::from(k) / 149.0f64).to_radians();
                        let z = in_sensor.z - rho * phi.cos()
                            + if noise.2 > 0.0 {
                                z_noise.sample(rng)
                            } else {
                                0.0
                            };
                        Point2::new(in_sensor.x + rho * phi.sin(), z)
                    })
                    .collect();
                SphereScan {
                    tcp: jitter(rng, &tcp, noise.0, noise.1),
                    profile,
                }
            })
            .collect()
    }

    fn rough(x: &Isometry3<f64>) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(x.translation.vector + Vector3::new(12.0, -9.0, 15.0)),
            x.rotation * UnitQuaternion::from_euler_angles(0.08, -0.1, 0.12),
        )
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let x = mount();
        let data = scans(&mut rng, &x, 3, (0.0, 0.0, 0.0));
        let problem = SphereFit {
            scans: &data,
            radius: RADIUS,
        };
        let s = State {
            mount: rough(&x),
            centre: Vector3::new(1575.0, 12.0, 884.0),
        };
        let (_, _, jtr) = problem.normal_equations(&s);
        // Jᵀr is half the gradient of the cost.
        for i in 0..9 {
            let h = 1e-6;
            let mut d = SVector::<f64, 9>::zeros();
            d[i] = h;
            let plus = problem.cost(&problem.retract(&s, &d));
            d[i] = -h;
            let minus = problem.cost(&problem.retract(&s, &d));
            let numeric = (plus - minus) / (4.0 * h);
            assert!(
                (numeric - jtr[i]).abs() < 1e-4 * (1.0 + jtr[i].abs()),
                "parameter {i}: {numeric} vs {}",
                jtr[i]
            );
        }
    }

    #[test]
    fn recovers_the_mount_from_noisy_scans() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let x = mount();
        // Noise: robot 0.01 mm and 0.002° per axis, profile depth 0.01 mm.
        let data = scans(&mut rng, &x, 24, (0.01, 0.002, 0.01));
        let cal = sphere(
            &data,
            RADIUS,
            &rough(&x),
            &SphereParams::default().check().expect("params"),
        )
        .expect("calibrates");
        let (dt, dr) = distance(&cal.sensor_in_tcp, &x);
        assert!(dt < 0.1 && dr < 0.05, "error {dt:.4} mm {dr:.4}°");
        let centre = cal.sphere_centre_mm.expect("centre");
        assert!(
            (centre - Point3::new(1580.0, 10.0, 880.0)).norm() < 0.1,
            "{centre}"
        );
        let Residuals::Sphere { points, rms_mm, .. } = cal.residuals else {
            panic!("sphere residuals expected")
        };
        assert_eq!(points, 24 * 150);
        assert!(rms_mm < 0.05, "{rms_mm}");
    }

    #[test]
    fn noise_free_scans_give_the_mount_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let x = mount();
        let data = scans(&mut rng, &x, 8, (0.0, 0.0, 0.0));
        let cal = sphere(
            &data,
            RADIUS,
            &rough(&x),
            &SphereParams::default().check().expect("params"),
        )
        .expect("calibrates");
        let (dt, dr) = distance(&cal.sensor_in_tcp, &x);
        assert!(dt < 1e-8 && dr < 1e-8, "{dt} {dr}");
    }

    #[test]
    fn circle_fit_is_exact_on_an_arc() {
        let arc: Vec<Point2<f64>> = (0..20)
            .map(|k| {
                let a = 0.1 * f64::from(k);
                Point2::new(3.0 + 7.0 * a.cos(), 150.0 + 7.0 * a.sin())
            })
            .collect();
        let (c, r) = fit_circle(&arc).expect("circle");
        assert!((c - Point2::new(3.0, 150.0)).norm() < 1e-9 && (r - 7.0).abs() < 1e-9);
        let line: Vec<Point2<f64>> = (0..20).map(|k| Point2::new(f64::from(k), 100.0)).collect();
        assert!(fit_circle(&line).is_none());
    }

    #[test]
    fn degenerate_input_is_refused_with_the_reason() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let x = mount();
        let p = SphereParams::default().check().expect("params");
        let data = scans(&mut rng, &x, 8, (0.0, 0.0, 0.0));
        assert_eq!(
            sphere(&data[..3], RADIUS, &x, &p),
            Err(HandEyeError::TooFewPoses { got: 3, need: 5 })
        );

        let mut few = data.clone();
        few[2].profile.truncate(5);
        assert_eq!(
            sphere(&few, RADIUS, &x, &p),
            Err(HandEyeError::TooFewPointsInScan {
                scan: 2,
                points: 5,
                min: 20
            })
        );

        let mut missed = data.clone();
        missed.iter_mut().for_each(|s| s.profile.clear());
        assert_eq!(
            sphere(&missed, RADIUS, &x, &p),
            Err(HandEyeError::SphereNeverHit { scans: 8 })
        );

        let err = sphere(&data, 5.0, &x, &p).unwrap_err();
        assert!(matches!(err, HandEyeError::NotOnSphere { .. }), "{err}");
        assert_eq!(
            sphere(&data, -1.0, &x, &p),
            Err(HandEyeError::InvalidRadius(-1.0))
        );

        // Every scan with the same TCP rotation up to a turn about the tool z axis.
        let mut one_axis = data.clone();
        for (k, s) in one_axis.iter_mut().enumerate() {
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3 * k as f64);
            s.tcp = Isometry3::from_parts(s.tcp.translation, r);
        }
        let err = sphere(&one_axis, RADIUS, &x, &p).unwrap_err();
        assert!(matches!(err, HandEyeError::SingleAxis { .. }), "{err}");

        let mut nan = data.clone();
        nan[1].profile[3].x = f64::NAN;
        assert!(matches!(
            sphere(&nan, RADIUS, &x, &p),
            Err(HandEyeError::NotFinite(_))
        ));
        assert!(matches!(
            SphereParams::default().min_points_per_scan(2).check(),
            Err(HandEyeError::InvalidParams { .. })
        ));
    }

    #[test]
    fn input_file_parses() {
        let json = r#"{"sphere_radius_mm": 12.7,
            "initial_sensor_in_tcp": {"translation_mm": [80, 0, -300], "quaternion_wxyz": [0, 1, 0, 0]},
            "scans": [{"tcp": {"translation_mm": [1, 2, 3], "quaternion_wxyz": [1, 0, 0, 0]},
                       "profile": [[-3.1, 151.2], [-3.0, 151.1]]}],
            "params": {"min_scans": 6}}"#;
        let input: SphereInput = serde_json::from_str(json).expect("parses");
        assert_eq!(input.scans[0].profile[1], Point2::new(-3.0, 151.1));
        assert_eq!(input.params.min_scans, 6);
        assert_eq!(input.params.min_points_per_scan, 20);
    }
}
