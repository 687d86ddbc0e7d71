//! The laser-line ray caster: a [`LineScanner`] turns a sensor pose over a [`Scene`] into a
//! [`Profile`], one `Option<(x, z)>` per point in the sensor frame.
//!
//! Sensor frame (as the scanCONTROL reports it): the laser plane is y = 0, x runs across the
//! line, z is the measuring depth away from the sensor. The measuring field is a trapezoid,
//! `width_near` wide at `z_near` and `width_far` at `z_far`; the rays are a fan from the
//! trapezoid's apex on the z axis, at equal steps of x. The camera sits at `(0,
//! camera_baseline, 0)` and sees the line from the triangulation angle.
//!
//! Defaults are the scanCONTROL 2950-50: 1280 points (160–1280 in steps of 160), depth 70–120
//! mm (mid 95 mm: in Micro-Epsilon's scanCONTROL Linux SDK, `get_scaling_and_offset_by_type`
//! gives the 29xx-50 a scale of 0.002 mm and an offset of 95 mm for
//! `z = (raw - 32768) · scale + offset`, and `check_resolution` takes 160–1280 points in steps
//! of 160 for the 29xx); line width 42 mm near and 58 mm
//! far (the 29xx-50 datasheet values this project was given; no public datasheet text was
//! found to confirm them). The 40 mm camera baseline (a triangulation angle of about 23° at
//! mid range) is an assumption, not a datasheet value.
//!
//! How a ray is cast, in the scene frame (a tilted scene turns the sensor's pose into it).
//! The top is a height field whose slope is bounded (scene [`Scene::slope_bound`]), and the
//! part and the plate are prisms, convex but for a ring's hole:
//! 1. the ray is clipped to the part's footprint and to the plate (slabs, corner arcs, or a
//!    quadratic for a cylinder; a ring's hole splits the span in two, taken in turn);
//! 2. on the plate the hit is a plane intersection; entering a prism below its top is a wall;
//! 3. on the top, `z = top + deviation(x(μ), y(μ))` is solved by fixed-point iteration from
//!    the nominal plane: a contraction, with a unique root, whenever slope x tan(ray tilt) <
//!    1 (used below 0.9; a sampled march with bisection takes the other cases and the rare
//!    ray that has not converged in 32 iterations);
//! 4. the camera sees a top point unless the surface can rise faster than the camera ray
//!    (slope bound >= the ray's rise), and a plate or wall point unless its camera ray enters
//!    the part below the top — one deviation evaluation; a sampled march again covers the
//!    steep cases.
//!
//! Then the nuisances of each point: streak displacement, outliers, Gaussian noise along the
//! ray, and the measuring-range check after noise; and of the whole profile: mixed pixels at
//! step edges (a point beside a depth jump of more than [`MIXED_PIXEL_STEP`] takes a depth
//! between its own and its neighbour's, along its own ray) and runs of missing points.

use nalgebra::{Isometry3, Point3, Vector3};
use rand::Rng;
use rand_distr::StandardNormal;

pub use crate::config::LineScannerParams;
use crate::config::MIXED_PIXEL_STEP;
use crate::error::{SynthError, check_range};
use crate::footprint::slab;
use crate::scene::{Part, Scene};

/// Fixed-point iterations before the caster falls back to marching.
const MAX_ITERATIONS: usize = 32;
/// Convergence of the fixed point, mm of height (the sensor resolves 2 µm).
const TOLERANCE: f64 = 1e-5;
/// Bound of the contraction factor below which the fixed point is used (below 1 the root is
/// unique; the real factor is far smaller almost everywhere).
const CONTRACTION_LIMIT: f64 = 0.9;
/// Largest move of a marching sample, mm.
const MARCH_STEP: f64 = 0.01;

impl LineScannerParams {
    /// Checks every parameter and builds the scanner.
    pub fn check(&self) -> Result<LineScanner, SynthError> {
        if !(160..=1280).contains(&self.points) || !self.points.is_multiple_of(160) {
            return Err(SynthError::invalid(
                "scanner.points",
                format!("{} is not one of 160, 320, ..., 1280", self.points),
            ));
        }
        check_range("scanner.z_near", self.z_near, 1.0, 10_000.0)?;
        check_range("scanner.z_far", self.z_far, self.z_near + 1e-3, 10_000.0)?;
        check_range("scanner.width_near", self.width_near, 1e-3, 10_000.0)?;
        check_range(
            "scanner.width_far",
            self.width_far,
            self.width_near + 1e-3,
            10_000.0,
        )?;
        check_range(
            "scanner.camera_baseline",
            self.camera_baseline.abs(),
            5.0,
            500.0,
        )?;
        check_range("scanner.noise_sigma", self.noise_sigma, 0.0, 1.0)?;
        let tan_half = (self.width_far - self.width_near) / 2.0 / (self.z_far - self.z_near);
        let z_apex = self.z_near - self.width_near / 2.0 / tan_half;
        let n = self.points as usize;
        let slopes = (0..n)
            .map(|i| tan_half * (2.0 * (i as f64 + 0.5) / n as f64 - 1.0))
            .collect();
        Ok(LineScanner {
            params: self.clone(),
            tan_half,
            z_apex,
            mu_near: self.z_near - z_apex,
            mu_far: self.z_far - z_apex,
            slopes,
            camera: Point3::new(0.0, self.camera_baseline, 0.0),
        })
    }
}

/// One profile: per point, across the line, `(x, z)` in the sensor frame (mm) or `None` for
/// no reflection (the ray missed, the camera was shadowed, the depth left the range, or the
/// point dropped out).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Profile {
    /// The points, in the order of the sensor's columns (x increasing).
    pub points: Vec<Option<(f64, f64)>>,
}

impl Profile {
    /// Number of points with a reflection.
    pub fn valid(&self) -> usize {
        self.points.iter().filter(|p| p.is_some()).count()
    }

    /// The valid points in another frame: `pose` is the sensor's pose in it (`T_S^W`).
    pub fn transformed<'a>(
        &'a self,
        pose: &'a Isometry3<f64>,
    ) -> impl Iterator<Item = Point3<f64>> + 'a {
        self.points
            .iter()
            .flatten()
            .map(move |&(x, z)| pose * Point3::new(x, 0.0, z))
    }
}

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Surface {
    Top,
    Wall,
    Plate,
    PlateSide,
}

/// A validated laser line profiler.
#[derive(Clone, Debug)]
pub struct LineScanner {
    params: LineScannerParams,
    /// Half-angle tangent of the fan.
    tan_half: f64,
    /// Depth of the fan's apex on the sensor z axis (negative: behind the sensor).
    z_apex: f64,
    /// Ray parameter μ = depth - `z_apex` at the ends of the measuring range.
    mu_near: f64,
    mu_far: f64,
    /// x per unit of μ of each ray.
    slopes: Vec<f64>,
    /// The camera, sensor frame.
    camera: Point3<f64>,
}

/// A profile's fan in the workpiece frame and in the part's axes.
struct Frame {
    apex_w: Point3<f64>,
    ex_w: Vector3<f64>,
    ez_w: Vector3<f64>,
    camera_w: Point3<f64>,
    apex_l: Point3<f64>,
    ex_l: Vector3<f64>,
    ez_l: Vector3<f64>,
    camera_l: Point3<f64>,
}

impl LineScanner {
    /// The parameters it was built from.
    pub fn params(&self) -> &LineScannerParams {
        &self.params
    }

    /// Points per profile.
    pub fn points(&self) -> usize {
        self.slopes.len()
    }

    /// Width of the line at depth `z`, mm.
    pub fn width_at(&self, z: f64) -> f64 {
        2.0 * self.tan_half * (z - self.z_apex)
    }

    /// The profile seen from `sensor_pose_in_workpiece` (`T_S^W`).
    pub fn scan<R: Rng + ?Sized>(
        &self,
        scene: &Scene,
        sensor_pose_in_workpiece: &Isometry3<f64>,
        rng: &mut R,
    ) -> Profile {
        let mut profile = Profile {
            points: Vec::with_capacity(self.slopes.len()),
        };
        self.scan_into(scene, sensor_pose_in_workpiece, rng, &mut profile);
        profile
    }

    /// [`LineScanner::scan`] into an existing profile, reusing its allocation.
    pub fn scan_into<R: Rng + ?Sized>(
        &self,
        scene: &Scene,
        sensor_pose_in_workpiece: &Isometry3<f64>,
        rng: &mut R,
        out: &mut Profile,
    ) {
        let frame = self.frame(scene, sensor_pose_in_workpiece);
        out.points.clear();
        out.points.reserve(self.slopes.len());
        for &s in &self.slopes {
            let point = self.cast(scene, &frame, s).and_then(|(mu, surface)| {
                if !self.visible(scene, &frame, s, mu, surface) {
                    return None;
                }
                self.measure(scene, &frame, s, mu, rng)
            });
            out.points.push(point);
        }
        if scene.mixed_pixels > 0.0 {
            self.mix_edges(scene.mixed_pixels, out, rng);
        }
        if scene.dropout_probability > 0.0 && rng.gen_bool(scene.dropout_probability) {
            let n = out.points.len();
            let len = rng.gen_range(1..=scene.dropout_length as usize).min(n);
            let start = rng.gen_range(0..=n - len);
            out.points[start..start + len].fill(None);
        }
    }

    /// Mixed pixels: each point beside a step edge (a depth jump of more than
    /// [`MIXED_PIXEL_STEP`] to its valid neighbour) is, with `probability`, moved along its own
    /// ray to a random depth between its own and the neighbour's (the spot straddled both
    /// surfaces). Decided from the depths before any point moves.
    fn mix_edges<R: Rng + ?Sized>(&self, probability: f64, out: &mut Profile, rng: &mut R) {
        let depth = |p: Option<(f64, f64)>| p.map(|(_, z)| z);
        let n = out.points.len();
        let original: Vec<Option<f64>> = out.points.iter().map(|&p| depth(p)).collect();
        for i in 0..n {
            let Some(own) = original[i] else {
                continue;
            };
            // The neighbour across the larger jump, if any jump is a step.
            let jump = |j: Option<usize>| {
                j.and_then(|j| original.get(j).copied().flatten())
                    .filter(|z| (z - own).abs() > MIXED_PIXEL_STEP)
            };
            let other = match (jump(i.checked_sub(1)), jump(Some(i + 1))) {
                (Some(a), Some(b)) => Some(if (a - own).abs() >= (b - own).abs() {
                    a
                } else {
                    b
                }),
                (a, b) => a.or(b),
            };
            if let Some(other) = other
                && rng.gen_bool(probability)
            {
                let z = own + rng.gen_range(0.0..1.0) * (other - own);
                out.points[i] = Some((self.slopes[i] * (z - self.z_apex), z));
            }
        }
    }

    /// The sensor's frame at `pose` (`T_S^W`), in the scene frame (the workpiece frame
    /// unless the scene is tilted) and in the part's own frame: what every ray of one profile
    /// is cast from.
    fn frame(&self, scene: &Scene, pose: &Isometry3<f64>) -> Frame {
        // Everything below is in the scene frame (the workpiece frame unless tilted).
        let tilted;
        let pose = match &scene.tilt {
            Some(t) => {
                tilted = t.to_scene * pose;
                &tilted
            }
            None => pose,
        };
        let apex_w = pose * Point3::new(0.0, 0.0, self.z_apex);
        let ex_w = pose.rotation * Vector3::x();
        let ez_w = pose.rotation * Vector3::z();
        let camera_w = pose * self.camera;
        match &scene.part {
            Some(part) => {
                let point = |p: &Point3<f64>| {
                    let (u, v) = part.to_local(p.x, p.y);
                    Point3::new(u, v, p.z)
                };
                let vector = |d: &Vector3<f64>| {
                    let (u, v) = part.rotate_in(d.x, d.y);
                    Vector3::new(u, v, d.z)
                };
                Frame {
                    apex_l: point(&apex_w),
                    ex_l: vector(&ex_w),
                    ez_l: vector(&ez_w),
                    camera_l: point(&camera_w),
                    apex_w,
                    ex_w,
                    ez_w,
                    camera_w,
                }
            }
            None => Frame {
                apex_l: apex_w,
                ex_l: ex_w,
                ez_l: ez_w,
                camera_l: camera_w,
                apex_w,
                ex_w,
                ez_w,
                camera_w,
            },
        }
    }

    /// The nuisances of one seen point; its `(x, z)` or `None` if it left the range.
    #[inline]
    fn measure<R: Rng + ?Sized>(
        &self,
        scene: &Scene,
        f: &Frame,
        s: f64,
        mu: f64,
        rng: &mut R,
    ) -> Option<(f64, f64)> {
        let mut depth = mu + self.z_apex;
        if !scene.streaks.is_empty() {
            let p = f.apex_w + mu * (f.ez_w + s * f.ex_w);
            if let Some(streak) = scene.streaks.iter().find(|st| st.contains(p.x, p.y))
                && rng.gen_bool(streak.probability)
            {
                depth += streak.offset;
            }
        }
        if scene.outlier_fraction > 0.0 && rng.gen_bool(scene.outlier_fraction) {
            depth = rng.gen_range(self.params.z_near..self.params.z_far);
        }
        if self.params.noise_sigma > 0.0 {
            depth += self.params.noise_sigma * rng.sample::<f64, _>(StandardNormal);
        }
        (depth >= self.params.z_near && depth <= self.params.z_far)
            .then_some((s * (depth - self.z_apex), depth))
    }

    /// First surface along ray `s` inside the measuring range: its μ and what it is.
    #[inline]
    fn cast(&self, scene: &Scene, f: &Frame, s: f64) -> Option<(f64, Surface)> {
        let (lo, hi) = (self.mu_near, self.mu_far);
        let mut best = None;
        if let Some(part) = &scene.part {
            let (a, d) = (f.apex_l, f.ez_l + s * f.ex_l);
            // A ring's hole splits the span: the ray may pass over the first part of the wall
            // and meet the second.
            for &(m0, m1) in part.footprint.spans(a.x, a.y, d.x, d.y, lo, hi).as_slice() {
                let p0 = a + m0 * d;
                let top = part.geometry.top_z;
                // Most rays enter far above the top: no need to evaluate it there.
                let under = p0.z < top + part.dev_min
                    || (p0.z <= top + part.dev_max && p0.z <= top + part.deviation(p0.x, p0.y));
                if under {
                    if m0 <= lo {
                        // The measuring range starts inside the part: too close to measure.
                        return None;
                    }
                    // Below z = 0 the ray met the plate first; the plate test below finds it.
                    if p0.z >= 0.0 {
                        best = Some((m0, Surface::Wall));
                    }
                    break;
                } else if let Some(m) = solve_top(part, &a, &d, m0, m1) {
                    best = Some((m, Surface::Top));
                    break;
                }
            }
        }
        let (a, d) = (f.apex_w, f.ez_w + s * f.ex_w);
        let plate = &scene.substrate;
        if let Some((m0, m1)) = slab(a.x, d.x, plate.half_x, lo, hi)
            .and_then(|(l, h)| slab(a.y, d.y, plate.half_y, l, h))
        {
            let z0 = a.z + m0 * d.z;
            let candidate = if z0 <= 0.0 {
                if z0 < -plate.thickness {
                    None
                } else if m0 <= lo {
                    return None;
                } else {
                    Some((m0, Surface::PlateSide))
                }
            } else if d.z < 0.0 {
                let m = -a.z / d.z;
                (m <= m1).then_some((m, Surface::Plate))
            } else {
                None
            };
            if let Some(c) = candidate
                && best.is_none_or(|b: (f64, Surface)| c.0 < b.0)
            {
                best = Some(c);
            }
        }
        best
    }

    /// True when the camera sees the point at `mu` on ray `s`.
    #[inline]
    fn visible(&self, scene: &Scene, f: &Frame, s: f64, mu: f64, surface: Surface) -> bool {
        if let Some(part) = &scene.part {
            let p = f.apex_l + mu * (f.ez_l + s * f.ex_l);
            let seg = f.camera_l - p;
            // The surface cannot catch up with the climbing camera ray if its slope bound is
            // below the ray's rise over run (compared squared: no square root per point).
            let steep = seg.z <= 0.0
                || part.slope * part.slope * (seg.x * seg.x + seg.y * seg.y) >= seg.z * seg.z;
            match surface {
                Surface::Top => {
                    if steep && shadowed(part, &p, &seg, 0.0) {
                        return false;
                    }
                }
                Surface::Wall | Surface::Plate | Surface::PlateSide => {
                    let spans = part.footprint.spans(p.x, p.y, seg.x, seg.y, 0.0, 1.0);
                    for &(s0, s1) in spans.as_slice() {
                        if s1 - s0 <= 1e-9 {
                            continue;
                        }
                        let q = p + s0 * seg;
                        if q.z < part.geometry.top_z + part.deviation(q.x, q.y) {
                            return false;
                        }
                    }
                    if steep
                        && let Some((s0, _)) = spans.first()
                        && shadowed(part, &p, &seg, s0)
                    {
                        return false;
                    }
                }
            }
        }
        if surface == Surface::PlateSide {
            let p = f.apex_w + mu * (f.ez_w + s * f.ex_w);
            let seg = f.camera_w - p;
            let plate = &scene.substrate;
            if let Some((s0, s1)) = slab(p.x, seg.x, plate.half_x, 0.0, 1.0)
                .and_then(|(l, h)| slab(p.y, seg.y, plate.half_y, l, h))
                && s1 - s0 > 1e-9
                && p.z + s0 * seg.z < 0.0
            {
                return false;
            }
        }
        true
    }
}

/// Height of ray point `a + m d` above the top.
#[inline]
fn above_top(part: &Part, a: &Point3<f64>, d: &Vector3<f64>, m: f64) -> f64 {
    a.z + m * d.z - part.geometry.top_z - part.deviation(a.x + m * d.x, a.y + m * d.y)
}

/// Where the ray `a + m d`, above the top at `m0`, meets the top in `(m0, m1]`.
#[inline]
fn solve_top(part: &Part, a: &Point3<f64>, d: &Vector3<f64>, m0: f64, m1: f64) -> Option<f64> {
    let (slope, limit) = (part.slope, CONTRACTION_LIMIT);
    if d.z < 0.0 && slope * slope * (d.x * d.x + d.y * d.y) < d.z * d.z * limit * limit {
        let top = part.geometry.top_z;
        let mut m = ((top - a.z) / d.z).max(m0);
        for _ in 0..MAX_ITERATIONS {
            let next = (top + part.deviation(a.x + m * d.x, a.y + m * d.y) - a.z) / d.z;
            let moved = (next - m).abs() * -d.z;
            m = next;
            if moved < TOLERANCE {
                if m <= m1 {
                    return Some(m.max(m0));
                }
                // Past the footprint: right unless the ray is already under the top there
                // (then an iterate left the footprint across a discontinuity).
                if above_top(part, a, d, m1) > 0.0 {
                    return None;
                }
                break;
            }
        }
    }
    march_top(part, a, d, m0, m1)
}

/// Robust root finding by sampling and bisection, for rays the fixed point cannot take.
fn march_top(part: &Part, a: &Point3<f64>, d: &Vector3<f64>, m0: f64, m1: f64) -> Option<f64> {
    let top = part.geometry.top_z;
    // Only the slab between the deviation bounds can hold the root.
    let (mut lo, mut hi) = (m0, m1);
    if d.z != 0.0 {
        let (za, zb) = (
            (top + part.dev_max - a.z) / d.z,
            (top + part.dev_min - a.z) / d.z,
        );
        let (za, zb) = if za < zb { (za, zb) } else { (zb, za) };
        lo = lo.max(za);
        hi = hi.min(zb);
    }
    if lo > hi || lo.is_nan() || hi.is_nan() {
        return None;
    }
    let step = MARCH_STEP / (d.x * d.x + d.y * d.y).sqrt().max(d.z.abs()).max(1e-12);
    let mut prev = lo;
    if above_top(part, a, d, prev) <= 0.0 {
        return Some(prev);
    }
    loop {
        let next = (prev + step).min(hi);
        if above_top(part, a, d, next) <= 0.0 {
            let (mut l, mut h) = (prev, next);
            for _ in 0..40 {
                let mid = 0.5 * (l + h);
                if above_top(part, a, d, mid) > 0.0 {
                    l = mid
                } else {
                    h = mid
                }
            }
            return Some(h);
        }
        if next >= hi {
            return None;
        }
        prev = next;
    }
}

/// True when the segment `p + s seg`, `s` in `(s0, 1]`, passes under the top: the sampled
/// check for surfaces steeper than the camera ray.
fn shadowed(part: &Part, p: &Point3<f64>, seg: &Vector3<f64>, s0: f64) -> bool {
    let top = part.geometry.top_z;
    // Above the highest possible top the segment is clear for good (it climbs).
    let s_clear = if seg.z > 0.0 {
        (top + part.dev_max - p.z) / seg.z
    } else {
        1.0
    };
    let step = MARCH_STEP
        / (seg.x * seg.x + seg.y * seg.y)
            .sqrt()
            .max(seg.z.abs())
            .max(1e-12);
    for &(a, b) in part
        .footprint
        .spans(p.x, p.y, seg.x, seg.y, s0, 1.0)
        .as_slice()
    {
        let end = b.min(s_clear);
        let mut s = a.max(s0 + step);
        while s <= end {
            let q = p + s * seg;
            if q.z < top + part.deviation(q.x, q.y) - 1e-9 {
                return true;
            }
            s += step;
        }
    }
    false
}

#[cfg(test)]
mod tests;
