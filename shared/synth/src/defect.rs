//! Surface defects as height offsets of the top layer, and their ground truth.
//!
//! Every shape is built from one smooth bump `(1 - s²)²` (value 1 and slope 0 at its centre,
//! value and slope 0 at `|s| = 1`), so a defect has a compact support — an exact bounding
//! box for culling and for the labels — and its peak deviation is exactly the configured
//! height or depth. Shapes live in part coordinates `(u, v)` (u along the tracks):
//! - ellipses (blob, pit) and flat-topped ellipses (flat blob: a plateau, then the bump's
//!   falling half over the outer `flank` share of each semi-axis);
//! - tracks (ridge, trench): the bump across, a plateau along a straight track or along a
//!   circle about the part's centre (a ring's track);
//! - edges (collapsed edge): fully down on the outer half of the width, the bump's rise on
//!   the inner half, along a rectangle's side or a disk's or ring's rim;
//! - ripples: a sine in a plateau window, travelling along any direction;
//! - pairs (mixed): a bulge ellipse and a dent ellipse side by side, supports apart.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use layerguard_wire::msg::DefectClass;

use crate::config::DefectConfig;
use crate::error::{SynthError, check_range};
use crate::footprint::Footprint;

/// Largest slope of the bump `(1 - s²)²` per unit of `s`: `8 / (3√3)`.
pub(crate) const BUMP_MAX_SLOPE: f64 = 1.539_600_717_839_002;

/// Steepest defect flank allowed (rise over run). Keeps the top a height field the ray
/// caster can intersect with a contraction and the camera cannot be shadowed by.
pub const MAX_DEFECT_SLOPE: f64 = 1.0;

/// Most distance between two samples of a defect's outline, mm (the placement check).
const OUTLINE_STEP: f64 = 0.2;

/// `(1 - s²)²` for `s² < 1`, else 0.
#[inline]
pub(crate) fn bump(s2: f64) -> f64 {
    if s2 < 1.0 {
        let t = 1.0 - s2;
        t * t
    } else {
        0.0
    }
}

/// Bound of the slope of `amp * bump(y²) * e(x)` where `bump`'s argument is scaled by
/// `inv_across` across and `e` (at most 1) rises at most `along` per mm along: the largest
/// `sqrt(k(y)² along² + k'(y)² inv_across²)` over `y`, by a dense scan of the one-variable
/// function (smooth, so 1 % of margin covers the sampling).
fn product_slope(amp: f64, along: f64, inv_across: f64) -> f64 {
    let worst = (0..=2000)
        .map(|i| {
            let y = f64::from(i) / 2000.0;
            let q = 1.0 - y * y;
            let k = q * q;
            let dk = 4.0 * y * q;
            (k * along).powi(2) + (dk * inv_across).powi(2)
        })
        .fold(0.0, f64::max);
    amp.abs() * worst.sqrt() * 1.01
}

/// 1 on `|x| <= half - taper`, falling to 0 at `|x| = half` as a bump.
#[inline]
fn plateau(x: f64, half: f64, taper: f64) -> f64 {
    let q = (x.abs() - (half - taper)) / taper;
    if q <= 0.0 { 1.0 } else { bump(q * q) }
}

/// `a` wrapped into `(-π, π]`.
#[inline]
fn wrap(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

/// Exact bounding box `(umin, umax, vmin, vmax)` of the annular sector `r0 <= ρ <= r1`,
/// `th0 <= θ <= th1`: the extremes lie at the end angles or at the axis crossings.
fn sector_bbox(r0: f64, r1: f64, th0: f64, th1: f64) -> (f64, f64, f64, f64) {
    let mut angles = vec![th0, th1];
    let quarter = std::f64::consts::FRAC_PI_2;
    let mut k = (th0 / quarter).ceil();
    while k * quarter <= th1 {
        angles.push(k * quarter);
        k += 1.0;
    }
    let mut b = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &a in &angles {
        let (s, c) = a.sin_cos();
        for r in [r0, r1] {
            b.0 = b.0.min(r * c);
            b.1 = b.1.max(r * c);
            b.2 = b.2.min(r * s);
            b.3 = b.3.max(r * s);
        }
    }
    b
}

/// Points every [`OUTLINE_STEP`] or closer along the segment `a`–`b` (from `a`, without `b`).
fn segment(out: &mut Vec<(f64, f64)>, a: (f64, f64), b: (f64, f64)) {
    let n = ((b.0 - a.0).hypot(b.1 - a.1) / OUTLINE_STEP)
        .ceil()
        .max(1.0) as usize;
    for i in 0..n {
        let f = i as f64 / n as f64;
        out.push((a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1)));
    }
}

/// The shape of a defect, after the paper's classes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DefectKind {
    /// Bulge: a blob of extra material.
    Blob,
    /// Bulge: a flat-topped blob (a plateau with a smooth flank).
    FlatBlob,
    /// Bulge: a ridge along a track.
    Ridge,
    /// Dent: a pit.
    Pit,
    /// Dent: an under-filled trench along a track.
    Trench,
    /// Dent: a collapsed stretch of the top's border.
    CollapsedEdge,
    /// Wavy: ripples, bulges and dents together.
    Ripple,
    /// Wavy: a bulge next to a dent.
    Mixed,
}

impl DefectKind {
    /// Every kind, in label order of their classes.
    pub const ALL: [DefectKind; 8] = [
        Self::Blob,
        Self::FlatBlob,
        Self::Ridge,
        Self::Pit,
        Self::Trench,
        Self::CollapsedEdge,
        Self::Ripple,
        Self::Mixed,
    ];

    /// The paper's class of this kind.
    pub fn class(self) -> DefectClass {
        match self {
            Self::Blob | Self::FlatBlob | Self::Ridge => DefectClass::Bulge,
            Self::Pit | Self::Trench | Self::CollapsedEdge => DefectClass::Dent,
            Self::Ripple | Self::Mixed => DefectClass::Wavy,
        }
    }

    /// Lower-case name, as in scene files and labels.
    pub fn name(self) -> &'static str {
        match self {
            Self::Blob => "blob",
            Self::FlatBlob => "flat_blob",
            Self::Ridge => "ridge",
            Self::Pit => "pit",
            Self::Trench => "trench",
            Self::CollapsedEdge => "collapsed_edge",
            Self::Ripple => "ripple",
            Self::Mixed => "mixed",
        }
    }
}

/// Ground truth of one defect, workpiece frame, millimetres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DefectTruth {
    /// Its shape.
    pub kind: DefectKind,
    /// Centre of its region on the top (of the rectangle `length` x `width` along
    /// `axis_angle` that holds it); z is the noise-free surface there.
    pub centre: Point3<f64>,
    /// Where its deviation is largest in magnitude; z is the noise-free surface there.
    pub peak: Point3<f64>,
    /// Size along its own axis (along the track for ridges and trenches, the arc length for
    /// those along a circle, along the waves' travel for ripples, along the border for a
    /// collapsed edge, from the dent to the bulge for a mixed pair).
    pub length: f64,
    /// Size across its own axis.
    pub width: f64,
    /// Direction of its own axis from workpiece x, radians.
    pub axis_angle: f64,
    /// Bounding box of its support: x and y exact, z from the nominal top plus
    /// `min_deviation` to the nominal top plus `max_deviation` (in a tilted scene, the
    /// workpiece-frame box of that box turned with the scene).
    pub bbox_min: Point3<f64>,
    /// See `bbox_min`.
    pub bbox_max: Point3<f64>,
    /// Signed deviation of largest magnitude from the defect-free top (positive: bulge).
    pub peak_deviation: f64,
    /// Largest deviation (0 for a dent).
    pub max_deviation: f64,
    /// Smallest deviation (0 for a bulge).
    pub min_deviation: f64,
}

/// Where a collapsed edge sits on the border.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Edge {
    /// On a rectangle's side: the inward distance is `h - sign * coord`, where `coord` is
    /// u (`along_v == true`, the side runs along v) or v; `t` runs along the side from `t0`.
    Side {
        along_v: bool,
        sign: f64,
        h: f64,
        t0: f64,
    },
    /// On a disk's or ring's outer rim at angle `theta0`; `t` is the arc length on the rim.
    Rim { r: f64, theta0: f64 },
    /// On a ring's inner rim at angle `theta0`; `t` is the arc length on the rim.
    InnerRim { r: f64, theta0: f64 },
}

/// An elliptical bump `amp * profile(x²/a² + y²/b²)` in its own axes, where the profile is
/// the bump, or for `flank < 1` a plateau out to `1 - flank` and the bump's falling half
/// beyond.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Ellipse {
    u0: f64,
    v0: f64,
    cos: f64,
    sin: f64,
    a: f64,
    b: f64,
    amp: f64,
    flank: f64,
}

impl Ellipse {
    #[inline]
    fn s2(&self, u: f64, v: f64) -> f64 {
        let (du, dv) = (u - self.u0, v - self.v0);
        let x = (self.cos * du + self.sin * dv) / self.a;
        let y = (self.cos * dv - self.sin * du) / self.b;
        x * x + y * y
    }

    #[inline]
    fn eval(&self, u: f64, v: f64) -> f64 {
        let s2 = self.s2(u, v);
        if self.flank >= 1.0 {
            return self.amp * bump(s2);
        }
        if s2 >= 1.0 {
            return 0.0;
        }
        let inner = 1.0 - self.flank;
        if s2 <= inner * inner {
            return self.amp;
        }
        let q = (s2.sqrt() - inner) / self.flank;
        self.amp * bump(q * q)
    }

    /// Half-extents of its box along u and v.
    fn half_extents(&self) -> (f64, f64) {
        (
            ((self.a * self.cos).powi(2) + (self.b * self.sin).powi(2)).sqrt(),
            ((self.a * self.sin).powi(2) + (self.b * self.cos).powi(2)).sqrt(),
        )
    }

    fn slope(&self) -> f64 {
        self.amp.abs() * BUMP_MAX_SLOPE / (self.flank.min(1.0) * self.a.min(self.b))
    }

    fn outline(&self, out: &mut Vec<(f64, f64)>) {
        let perimeter = std::f64::consts::TAU * self.a.max(self.b);
        let n = ((perimeter / OUTLINE_STEP).ceil() as usize).clamp(64, 8192);
        for i in 0..n {
            let (s, c) = (std::f64::consts::TAU * i as f64 / n as f64).sin_cos();
            let (x, y) = (self.a * c, self.b * s);
            out.push((
                self.u0 + self.cos * x - self.sin * y,
                self.v0 + self.sin * x + self.cos * y,
            ));
        }
    }
}

/// Where a track defect runs.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Course {
    /// Along u through `(u0, v0)`.
    Straight { u0: f64, v0: f64 },
    /// Along the circle of radius `rho0` about the part's centre, centred at angle `theta0`.
    Arc { rho0: f64, theta0: f64 },
}

impl Course {
    /// `(along, across)` of `(u, v)`: arc length on the course and signed distance off it.
    #[inline]
    fn coords(&self, u: f64, v: f64) -> (f64, f64) {
        match *self {
            Self::Straight { u0, v0 } => (u - u0, v - v0),
            Self::Arc { rho0, theta0 } => (
                rho0 * wrap(v.atan2(u) - theta0),
                (u * u + v * v).sqrt() - rho0,
            ),
        }
    }
}

/// The compiled shape of a defect.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Shape {
    /// Blob, flat blob or pit.
    Ellipse(Ellipse),
    /// Mixed: a bulge and a dent, supports apart.
    Pair(Ellipse, Ellipse),
    /// Ridge or trench: bump across, plateau along the course.
    Track {
        course: Course,
        half_len: f64,
        taper: f64,
        half_w: f64,
        amp: f64,
    },
    /// Collapsed edge: fully down on the outer half of `width`, rising as a bump on the inner
    /// half; plateau along the border.
    Edge {
        edge: Edge,
        half_len: f64,
        taper: f64,
        half_w: f64,
        amp: f64,
    },
    /// Ripple: `amp * sin(k x + phase)` in a plateau window, `x` along the waves' travel
    /// `(cos, sin)`, or along the arc of `course`.
    Ripple {
        course: Option<Course>,
        u0: f64,
        v0: f64,
        cos: f64,
        sin: f64,
        k: f64,
        phase: f64,
        half_u: f64,
        taper_u: f64,
        half_v: f64,
        taper_v: f64,
        amp: f64,
    },
}

/// A defect ready to evaluate: its shape, its support's bounding box (part coordinates),
/// and its ground truth in part coordinates.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Defect {
    pub(crate) kind: DefectKind,
    shape: Shape,
    pub(crate) umin: f64,
    pub(crate) umax: f64,
    pub(crate) vmin: f64,
    pub(crate) vmax: f64,
    /// Largest slope of the shape.
    pub(crate) slope: f64,
    /// Centre and peak location `(u, v)`.
    pub(crate) centre: (f64, f64),
    pub(crate) peak: (f64, f64),
    pub(crate) length: f64,
    pub(crate) width: f64,
    /// Its own axis from u, radians.
    pub(crate) axis: f64,
    pub(crate) max_dev: f64,
    pub(crate) min_dev: f64,
}

impl Defect {
    /// Compiles defect `index` of a scene on a top with this footprint.
    pub(crate) fn new(
        index: usize,
        config: &DefectConfig,
        footprint: &Footprint,
    ) -> Result<Self, SynthError> {
        let field = |name: &str| format!("defects[{index}].{name}");
        let size = |name: &str, x: f64| check_range(&field(name), x, 0.05, 1000.0);
        let amp_ok = |name: &str, x: f64| check_range(&field(name), x, 0.001, 10.0);
        let angle_ok = |name: &str, x: f64| check_range(&field(name), x, -360.0, 360.0);
        let position = |u: f64, v: f64| {
            check_range(&field("u"), u, -1e4, 1e4)?;
            check_range(&field("v"), v, -1e4, 1e4)
        };
        let defect = match *config {
            DefectConfig::Blob {
                u,
                v,
                length,
                width,
                angle_deg,
                height,
            }
            | DefectConfig::Pit {
                u,
                v,
                length,
                width,
                angle_deg,
                depth: height,
            }
            | DefectConfig::FlatBlob {
                u,
                v,
                length,
                width,
                angle_deg,
                height,
                ..
            } => {
                position(u, v)?;
                size("length", length)?;
                size("width", width)?;
                angle_ok("angle_deg", angle_deg)?;
                let (kind, amp, flank) = match *config {
                    DefectConfig::Blob { .. } => {
                        amp_ok("height", height)?;
                        (DefectKind::Blob, height, 1.0)
                    }
                    DefectConfig::FlatBlob { flank, .. } => {
                        amp_ok("height", height)?;
                        check_range(&field("flank"), flank, 0.05, 1.0)?;
                        (DefectKind::FlatBlob, height, flank)
                    }
                    _ => {
                        amp_ok("depth", height)?;
                        (DefectKind::Pit, -height, 1.0)
                    }
                };
                let axis = angle_deg.to_radians();
                let (sin, cos) = axis.sin_cos();
                let e = Ellipse {
                    u0: u,
                    v0: v,
                    cos,
                    sin,
                    a: length / 2.0,
                    b: width / 2.0,
                    amp,
                    flank,
                };
                let (eu, ev) = e.half_extents();
                Self {
                    kind,
                    shape: Shape::Ellipse(e),
                    umin: u - eu,
                    umax: u + eu,
                    vmin: v - ev,
                    vmax: v + ev,
                    slope: e.slope(),
                    centre: (u, v),
                    peak: (u, v),
                    length,
                    width,
                    axis,
                    max_dev: amp.max(0.0),
                    min_dev: amp.min(0.0),
                }
            }
            DefectConfig::Ridge {
                u,
                v,
                length,
                width,
                height,
                arc,
            }
            | DefectConfig::Trench {
                u,
                v,
                length,
                width,
                depth: height,
                arc,
            } => {
                position(u, v)?;
                size("length", length)?;
                size("width", width)?;
                if length < width {
                    return Err(SynthError::invalid(
                        field("length"),
                        "a ridge or trench is at least as long as it is wide",
                    ));
                }
                let (kind, amp) = match config {
                    DefectConfig::Ridge { .. } => {
                        amp_ok("height", height)?;
                        (DefectKind::Ridge, height)
                    }
                    _ => {
                        amp_ok("depth", height)?;
                        (DefectKind::Trench, -height)
                    }
                };
                let (half_len, w) = (length / 2.0, width / 2.0);
                // The ends round off over half the width: the caps are half blobs.
                let taper = w;
                let (course, bbox, axis, stretch) = if arc {
                    let rho0 = u.hypot(v);
                    if rho0 <= 2.0 * w {
                        return Err(SynthError::invalid(
                            field("u"),
                            "an arc track's circle must be wider than the track",
                        ));
                    }
                    if length > std::f64::consts::PI * rho0 {
                        return Err(SynthError::invalid(
                            field("length"),
                            "an arc track runs at most half way round its circle",
                        ));
                    }
                    let theta0 = v.atan2(u);
                    let half_angle = half_len / rho0;
                    (
                        Course::Arc { rho0, theta0 },
                        sector_bbox(rho0 - w, rho0 + w, theta0 - half_angle, theta0 + half_angle),
                        theta0 + std::f64::consts::FRAC_PI_2,
                        // Along the inner side the arc length on the course grows faster
                        // than the distance travelled.
                        rho0 / (rho0 - w),
                    )
                } else {
                    (
                        Course::Straight { u0: u, v0: v },
                        (u - half_len, u + half_len, v - w, v + w),
                        0.0,
                        1.0,
                    )
                };
                Self {
                    kind,
                    shape: Shape::Track {
                        course,
                        half_len,
                        taper,
                        half_w: w,
                        amp,
                    },
                    umin: bbox.0,
                    umax: bbox.1,
                    vmin: bbox.2,
                    vmax: bbox.3,
                    slope: product_slope(amp, stretch * BUMP_MAX_SLOPE / taper, 1.0 / w),
                    centre: (u, v),
                    peak: (u, v),
                    length,
                    width,
                    axis,
                    max_dev: amp.max(0.0),
                    min_dev: amp.min(0.0),
                }
            }
            DefectConfig::CollapsedEdge {
                angle_deg,
                length,
                width,
                depth,
                inner,
            } => {
                angle_ok("angle_deg", angle_deg)?;
                size("length", length)?;
                size("width", width)?;
                amp_ok("depth", depth)?;
                Self::collapsed_edge(
                    index,
                    footprint,
                    angle_deg.to_radians(),
                    length,
                    width,
                    -depth,
                    inner,
                )?
            }
            DefectConfig::Ripple {
                u,
                v,
                length,
                width,
                wavelength,
                amplitude,
                phase_deg,
                angle_deg,
                arc,
            } => {
                position(u, v)?;
                size("length", length)?;
                size("width", width)?;
                check_range(&field("wavelength"), wavelength, 0.5, 100.0)?;
                amp_ok("amplitude", amplitude)?;
                angle_ok("phase_deg", phase_deg)?;
                angle_ok("angle_deg", angle_deg)?;
                if length < 2.0 * wavelength {
                    return Err(SynthError::invalid(
                        field("length"),
                        "a ripple region holds at least two wavelengths",
                    ));
                }
                let k = std::f64::consts::TAU / wavelength;
                let phase = phase_deg.to_radians();
                let axis = angle_deg.to_radians();
                let (sin, cos) = axis.sin_cos();
                let (half_u, half_v) = (length / 2.0, width / 2.0);
                let taper_u = wavelength / 2.0;
                let taper_v = half_v.min(wavelength / 2.0);
                // The crest nearest the centre: k x + phase = π/2 (mod 2π), inside the plateau
                // because the region holds two wavelengths.
                let dx = wrap(std::f64::consts::FRAC_PI_2 - phase) / k;
                let (course, bbox, peak, axis, stretch) = if arc {
                    if angle_deg != 0.0 {
                        return Err(SynthError::invalid(
                            field("angle_deg"),
                            "ripples round a circle travel along it: the angle must be 0",
                        ));
                    }
                    let rho0 = u.hypot(v);
                    if rho0 <= 2.0 * half_v {
                        return Err(SynthError::invalid(
                            field("u"),
                            "an arc ripple's circle must be wider than the region",
                        ));
                    }
                    if length > std::f64::consts::PI * rho0 {
                        return Err(SynthError::invalid(
                            field("length"),
                            "an arc ripple runs at most half way round its circle",
                        ));
                    }
                    let theta0 = v.atan2(u);
                    let half_angle = half_u / rho0;
                    let peak_angle = theta0 + dx / rho0;
                    (
                        Some(Course::Arc { rho0, theta0 }),
                        sector_bbox(
                            rho0 - half_v,
                            rho0 + half_v,
                            theta0 - half_angle,
                            theta0 + half_angle,
                        ),
                        (rho0 * peak_angle.cos(), rho0 * peak_angle.sin()),
                        theta0 + std::f64::consts::FRAC_PI_2,
                        rho0 / (rho0 - half_v),
                    )
                } else {
                    let (eu, ev) = (
                        cos.abs() * half_u + sin.abs() * half_v,
                        sin.abs() * half_u + cos.abs() * half_v,
                    );
                    (
                        None,
                        (u - eu, u + eu, v - ev, v + ev),
                        (u + dx * cos, v + dx * sin),
                        axis,
                        1.0,
                    )
                };
                let su = stretch * amplitude * (k + BUMP_MAX_SLOPE / taper_u);
                let sv = amplitude * BUMP_MAX_SLOPE / taper_v;
                Self {
                    kind: DefectKind::Ripple,
                    shape: Shape::Ripple {
                        course,
                        u0: u,
                        v0: v,
                        cos,
                        sin,
                        k,
                        phase,
                        half_u,
                        taper_u,
                        half_v,
                        taper_v,
                        amp: amplitude,
                    },
                    umin: bbox.0,
                    umax: bbox.1,
                    vmin: bbox.2,
                    vmax: bbox.3,
                    slope: (su * su + sv * sv).sqrt(),
                    centre: (u, v),
                    peak,
                    length,
                    width,
                    axis,
                    max_dev: amplitude,
                    min_dev: -amplitude,
                }
            }
            DefectConfig::Mixed {
                u,
                v,
                angle_deg,
                separation,
                bulge_length,
                bulge_width,
                height,
                dent_length,
                dent_width,
                dent_angle_deg,
                depth,
            } => {
                position(u, v)?;
                angle_ok("angle_deg", angle_deg)?;
                angle_ok("dent_angle_deg", dent_angle_deg)?;
                size("separation", separation)?;
                size("bulge_length", bulge_length)?;
                size("bulge_width", bulge_width)?;
                size("dent_length", dent_length)?;
                size("dent_width", dent_width)?;
                amp_ok("height", height)?;
                amp_ok("depth", depth)?;
                let axis = angle_deg.to_radians();
                let (sin, cos) = axis.sin_cos();
                let beta = dent_angle_deg.to_radians();
                let (sb, cb) = beta.sin_cos();
                let (da, db) = (dent_length / 2.0, dent_width / 2.0);
                // Extents of each along the pair's direction and across it.
                let bulge_along = bulge_length / 2.0;
                let dent_along = ((da * cb).powi(2) + (db * sb).powi(2)).sqrt();
                let dent_across = ((da * sb).powi(2) + (db * cb).powi(2)).sqrt();
                if separation < bulge_along + dent_along - 1e-9 {
                    return Err(SynthError::invalid(
                        field("separation"),
                        format!(
                            "{separation} mm is less than the bulge's and the dent's reach along \
                             the pair, {:.3} mm: they would overlap",
                            bulge_along + dent_along
                        ),
                    ));
                }
                let half = separation / 2.0;
                let bulge = Ellipse {
                    u0: u + half * cos,
                    v0: v + half * sin,
                    cos,
                    sin,
                    a: bulge_along,
                    b: bulge_width / 2.0,
                    amp: height,
                    flank: 1.0,
                };
                let (sd, cd) = (axis + beta).sin_cos();
                let dent = Ellipse {
                    u0: u - half * cos,
                    v0: v - half * sin,
                    cos: cd,
                    sin: sd,
                    a: da,
                    b: db,
                    amp: -depth,
                    flank: 1.0,
                };
                let (bu, bv) = bulge.half_extents();
                let (du, dv) = dent.half_extents();
                // The rectangle along the pair that holds both.
                let shift = (bulge_along - dent_along) / 2.0;
                let peak = if height >= depth {
                    (bulge.u0, bulge.v0)
                } else {
                    (dent.u0, dent.v0)
                };
                Self {
                    kind: DefectKind::Mixed,
                    shape: Shape::Pair(bulge, dent),
                    umin: (bulge.u0 - bu).min(dent.u0 - du),
                    umax: (bulge.u0 + bu).max(dent.u0 + du),
                    vmin: (bulge.v0 - bv).min(dent.v0 - dv),
                    vmax: (bulge.v0 + bv).max(dent.v0 + dv),
                    slope: bulge.slope().max(dent.slope()),
                    centre: (u + shift * cos, v + shift * sin),
                    peak,
                    length: separation + bulge_along + dent_along,
                    width: 2.0 * (bulge_width / 2.0).max(dent_across),
                    axis,
                    max_dev: height,
                    min_dev: -depth,
                }
            }
        };
        if defect.slope > MAX_DEFECT_SLOPE {
            return Err(SynthError::invalid(
                format!("defects[{index}]"),
                format!(
                    "its flanks rise at slope {:.2}, steeper than {MAX_DEFECT_SLOPE}: make it wider or lower",
                    defect.slope
                ),
            ));
        }
        if defect.kind != DefectKind::CollapsedEdge && defect.clearance(footprint) < -1e-6 {
            return Err(SynthError::invalid(
                format!("defects[{index}]"),
                "it reaches beyond the part's top",
            ));
        }
        Ok(defect)
    }

    /// The smallest distance from its support in to the footprint's border (negative when it
    /// reaches beyond the top), from its outline sampled every [`OUTLINE_STEP`]; `-∞` when
    /// the support covers a ring's hole. Not for collapsed edges (they sit on the border).
    pub(crate) fn clearance(&self, footprint: &Footprint) -> f64 {
        let mut outline = Vec::new();
        match self.shape {
            Shape::Ellipse(e) => e.outline(&mut outline),
            Shape::Pair(a, b) => {
                a.outline(&mut outline);
                b.outline(&mut outline);
            }
            Shape::Track {
                course: Course::Straight { u0, v0 },
                half_len,
                half_w,
                ..
            } => rectangle(&mut outline, (u0, v0), (1.0, 0.0), half_len, half_w),
            Shape::Track {
                course: Course::Arc { rho0, theta0 },
                half_len,
                half_w,
                ..
            }
            | Shape::Ripple {
                course: Some(Course::Arc { rho0, theta0 }),
                half_u: half_len,
                half_v: half_w,
                ..
            } => sector(&mut outline, rho0, theta0, half_len, half_w),
            Shape::Ripple {
                u0,
                v0,
                cos,
                sin,
                half_u,
                half_v,
                ..
            } => rectangle(&mut outline, (u0, v0), (cos, sin), half_u, half_v),
            Shape::Edge { .. } => return f64::INFINITY,
        }
        if let Footprint::Annulus { .. } = footprint
            && self.support_contains(0.0, 0.0)
        {
            return f64::NEG_INFINITY;
        }
        outline
            .iter()
            .map(|&(u, v)| footprint.inward_distance(u, v))
            .fold(f64::INFINITY, f64::min)
    }

    /// True when `(u, v)` is inside its support (open).
    fn support_contains(&self, u: f64, v: f64) -> bool {
        match self.shape {
            Shape::Ellipse(e) => e.s2(u, v) < 1.0,
            Shape::Pair(a, b) => a.s2(u, v) < 1.0 || b.s2(u, v) < 1.0,
            Shape::Track {
                course,
                half_len,
                half_w,
                ..
            } => {
                let (t, y) = course.coords(u, v);
                t.abs() < half_len && y.abs() < half_w
            }
            Shape::Ripple {
                course: Some(course),
                half_u,
                half_v,
                ..
            } => {
                let (t, y) = course.coords(u, v);
                t.abs() < half_u && y.abs() < half_v
            }
            Shape::Ripple {
                u0,
                v0,
                cos,
                sin,
                half_u,
                half_v,
                ..
            } => {
                let (du, dv) = (u - u0, v - v0);
                (cos * du + sin * dv).abs() < half_u && (cos * dv - sin * du).abs() < half_v
            }
            Shape::Edge { .. } => false,
        }
    }

    fn collapsed_edge(
        index: usize,
        footprint: &Footprint,
        theta: f64,
        length: f64,
        width: f64,
        amp: f64,
        inner: bool,
    ) -> Result<Self, SynthError> {
        let field = format!("defects[{index}]");
        let (half_len, half_w) = (length / 2.0, width / 2.0);
        let taper = half_w.min(half_len);
        let (sin, cos) = theta.sin_cos();
        if inner && !matches!(footprint, Footprint::Annulus { .. }) {
            return Err(SynthError::invalid(
                format!("{field}.inner"),
                "only a ring has an inner rim",
            ));
        }
        let (edge, centre, peak, axis, bbox) = match *footprint {
            Footprint::Rect { hu, hv, rc } => {
                if width > hu.min(hv) {
                    return Err(SynthError::invalid(
                        field,
                        "it reaches in past the middle of the top",
                    ));
                }
                // The side the direction `theta` meets first.
                if cos.abs() * hv >= sin.abs() * hu {
                    let sign = cos.signum();
                    let t0 = sin * hu / cos.abs();
                    if t0.abs() + half_len > hv - rc {
                        return Err(SynthError::invalid(
                            field,
                            "it runs past the corner of its side",
                        ));
                    }
                    let (inner, outer) = (sign * (hu - width), sign * (hu + width));
                    let edge = Edge::Side {
                        along_v: true,
                        sign,
                        h: hu,
                        t0,
                    };
                    let centre = (sign * (hu - half_w), t0);
                    let peak = (sign * (hu - half_w / 2.0), t0);
                    (
                        edge,
                        centre,
                        peak,
                        std::f64::consts::FRAC_PI_2,
                        (
                            inner.min(outer),
                            inner.max(outer),
                            t0 - half_len,
                            t0 + half_len,
                        ),
                    )
                } else {
                    let sign = sin.signum();
                    let t0 = cos * hv / sin.abs();
                    if t0.abs() + half_len > hu - rc {
                        return Err(SynthError::invalid(
                            field,
                            "it runs past the corner of its side",
                        ));
                    }
                    let (inner, outer) = (sign * (hv - width), sign * (hv + width));
                    let edge = Edge::Side {
                        along_v: false,
                        sign,
                        h: hv,
                        t0,
                    };
                    let centre = (t0, sign * (hv - half_w));
                    let peak = (t0, sign * (hv - half_w / 2.0));
                    (
                        edge,
                        centre,
                        peak,
                        0.0,
                        (
                            t0 - half_len,
                            t0 + half_len,
                            inner.min(outer),
                            inner.max(outer),
                        ),
                    )
                }
            }
            Footprint::Disk { r } | Footprint::Annulus { r_out: r, .. } if !inner => {
                if width > footprint.half_thickness().min(r / 2.0)
                    || length > std::f64::consts::PI * r
                {
                    return Err(SynthError::invalid(field, "it is too large for the rim"));
                }
                let edge = Edge::Rim { r, theta0: theta };
                let centre = ((r - half_w) * cos, (r - half_w) * sin);
                let peak = ((r - half_w / 2.0) * cos, (r - half_w / 2.0) * sin);
                let half_angle = half_len / r;
                (
                    edge,
                    centre,
                    peak,
                    theta + std::f64::consts::FRAC_PI_2,
                    sector_bbox(r - width, r, theta - half_angle, theta + half_angle),
                )
            }
            Footprint::Disk { .. } => unreachable!("refused above"),
            Footprint::Annulus { r_in: r, .. } => {
                if width > footprint.half_thickness() || length > std::f64::consts::PI * r {
                    return Err(SynthError::invalid(
                        field,
                        "it is too large for the inner rim",
                    ));
                }
                let edge = Edge::InnerRim { r, theta0: theta };
                let centre = ((r + half_w) * cos, (r + half_w) * sin);
                let peak = ((r + half_w / 2.0) * cos, (r + half_w / 2.0) * sin);
                let half_angle = half_len / r;
                (
                    edge,
                    centre,
                    peak,
                    theta + std::f64::consts::FRAC_PI_2,
                    sector_bbox(r, r + width, theta - half_angle, theta + half_angle),
                )
            }
        };
        // On an outer rim the arc length grows faster than the distance inside the radius.
        let stretch = match edge {
            Edge::Rim { r, .. } => r / (r - width),
            Edge::Side { .. } | Edge::InnerRim { .. } => 1.0,
        };
        Ok(Self {
            kind: DefectKind::CollapsedEdge,
            shape: Shape::Edge {
                edge,
                half_len,
                taper,
                half_w,
                amp,
            },
            umin: bbox.0,
            umax: bbox.1,
            vmin: bbox.2,
            vmax: bbox.3,
            slope: product_slope(amp, stretch * BUMP_MAX_SLOPE / taper, 1.0 / half_w),
            centre,
            peak,
            length,
            width,
            axis,
            max_dev: 0.0,
            min_dev: amp,
        })
    }

    /// Height offset at `(u, v)`; 0 outside the bounding box.
    #[inline]
    pub(crate) fn eval(&self, u: f64, v: f64) -> f64 {
        if u < self.umin || u > self.umax || v < self.vmin || v > self.vmax {
            return 0.0;
        }
        self.eval_unculled(u, v)
    }

    /// Height offset at `(u, v)` without the bounding-box test (the tests' oracle).
    pub(crate) fn eval_unculled(&self, u: f64, v: f64) -> f64 {
        match self.shape {
            Shape::Ellipse(e) => e.eval(u, v),
            Shape::Pair(a, b) => a.eval(u, v) + b.eval(u, v),
            Shape::Track {
                course,
                half_len,
                taper,
                half_w,
                amp,
            } => {
                let (t, y) = course.coords(u, v);
                let y = y / half_w;
                amp * bump(y * y) * plateau(t, half_len, taper)
            }
            Shape::Edge {
                edge,
                half_len,
                taper,
                half_w,
                amp,
            } => {
                let (n, t) = match edge {
                    Edge::Side {
                        along_v: true,
                        sign,
                        h,
                        t0,
                    } => (h - sign * u, v - t0),
                    Edge::Side {
                        along_v: false,
                        sign,
                        h,
                        t0,
                    } => (h - sign * v, u - t0),
                    Edge::Rim { r, theta0 } => {
                        (r - (u * u + v * v).sqrt(), r * wrap(v.atan2(u) - theta0))
                    }
                    Edge::InnerRim { r, theta0 } => {
                        ((u * u + v * v).sqrt() - r, r * wrap(v.atan2(u) - theta0))
                    }
                };
                let q = (n - half_w) / half_w;
                let across = if q <= 0.0 { 1.0 } else { bump(q * q) };
                amp * across * plateau(t, half_len, taper)
            }
            Shape::Ripple {
                course,
                u0,
                v0,
                cos,
                sin,
                k,
                phase,
                half_u,
                taper_u,
                half_v,
                taper_v,
                amp,
            } => {
                let (x, y) = match course {
                    Some(c) => c.coords(u, v),
                    None => {
                        let (du, dv) = (u - u0, v - v0);
                        (cos * du + sin * dv, cos * dv - sin * du)
                    }
                };
                amp * (k * x + phase).sin()
                    * plateau(x, half_u, taper_u)
                    * plateau(y, half_v, taper_v)
            }
        }
    }
}

/// The outline of the annular sector `rho0 ± half_w` by `half_len` of arc length on `rho0`
/// either way of angle `theta0`.
fn sector(out: &mut Vec<(f64, f64)>, rho0: f64, theta0: f64, half_len: f64, half_w: f64) {
    let half_angle = half_len / rho0;
    let n = ((half_len * (rho0 + half_w) / rho0 / OUTLINE_STEP).ceil() as usize).clamp(16, 8192);
    for r in [rho0 - half_w, rho0 + half_w] {
        for i in 0..=2 * n {
            let a = theta0 + half_angle * (i as f64 / n as f64 - 1.0);
            out.push((r * a.cos(), r * a.sin()));
        }
    }
    for a in [theta0 - half_angle, theta0 + half_angle] {
        let (s, c) = a.sin_cos();
        segment(
            out,
            ((rho0 - half_w) * c, (rho0 - half_w) * s),
            ((rho0 + half_w) * c, (rho0 + half_w) * s),
        );
    }
}

/// The outline of the rectangle centred at `c`, `half_a` along the unit direction `(cos,
/// sin)` and `half_b` across it.
fn rectangle(
    out: &mut Vec<(f64, f64)>,
    c: (f64, f64),
    (cos, sin): (f64, f64),
    half_a: f64,
    half_b: f64,
) {
    let corner = |x: f64, y: f64| (c.0 + cos * x - sin * y, c.1 + sin * x + cos * y);
    let corners = [
        corner(-half_a, -half_b),
        corner(half_a, -half_b),
        corner(half_a, half_b),
        corner(-half_a, half_b),
    ];
    for i in 0..4 {
        segment(out, corners[i], corners[(i + 1) % 4]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect() -> Footprint {
        Footprint::Rect {
            hu: 20.0,
            hv: 12.0,
            rc: 0.0,
        }
    }

    fn ring() -> Footprint {
        Footprint::Annulus {
            r_in: 10.0,
            r_out: 16.0,
        }
    }

    fn every_kind() -> Vec<(DefectConfig, Footprint)> {
        vec![
            (
                DefectConfig::Blob {
                    u: 2.0,
                    v: -3.0,
                    length: 5.0,
                    width: 3.0,
                    angle_deg: 30.0,
                    height: 0.6,
                },
                rect(),
            ),
            (
                DefectConfig::FlatBlob {
                    u: -6.0,
                    v: 3.0,
                    length: 8.0,
                    width: 5.0,
                    angle_deg: -20.0,
                    height: 0.5,
                    flank: 0.4,
                },
                rect(),
            ),
            (
                DefectConfig::Ridge {
                    u: -4.0,
                    v: 1.0,
                    length: 12.0,
                    width: 2.5,
                    height: 0.5,
                    arc: false,
                },
                rect(),
            ),
            (
                DefectConfig::Ridge {
                    u: -9.0,
                    v: 9.0,
                    length: 14.0,
                    width: 3.0,
                    height: 0.5,
                    arc: true,
                },
                ring(),
            ),
            (
                DefectConfig::Pit {
                    u: 5.0,
                    v: 4.0,
                    length: 3.0,
                    width: 4.0,
                    angle_deg: -10.0,
                    depth: 0.5,
                },
                rect(),
            ),
            (
                DefectConfig::Trench {
                    u: 0.0,
                    v: -6.0,
                    length: 15.0,
                    width: 3.0,
                    depth: 0.7,
                    arc: false,
                },
                rect(),
            ),
            (
                DefectConfig::Trench {
                    u: 0.0,
                    v: -13.0,
                    length: 20.0,
                    width: 3.5,
                    depth: 0.6,
                    arc: true,
                },
                ring(),
            ),
            (
                DefectConfig::CollapsedEdge {
                    angle_deg: 80.0,
                    length: 10.0,
                    width: 4.0,
                    depth: 0.6,
                    inner: false,
                },
                rect(),
            ),
            (
                DefectConfig::CollapsedEdge {
                    angle_deg: 10.0,
                    length: 8.0,
                    width: 3.0,
                    depth: 0.6,
                    inner: false,
                },
                rect(),
            ),
            (
                DefectConfig::CollapsedEdge {
                    angle_deg: 5.0,
                    length: 8.0,
                    width: 3.0,
                    depth: 0.6,
                    inner: false,
                },
                Footprint::Rect {
                    hu: 20.0,
                    hv: 12.0,
                    rc: 6.0,
                },
            ),
            (
                DefectConfig::CollapsedEdge {
                    angle_deg: 200.0,
                    length: 10.0,
                    width: 4.0,
                    depth: 0.6,
                    inner: false,
                },
                Footprint::Disk { r: 15.0 },
            ),
            (
                DefectConfig::CollapsedEdge {
                    angle_deg: 120.0,
                    length: 9.0,
                    width: 2.8,
                    depth: 0.5,
                    inner: false,
                },
                ring(),
            ),
            (
                DefectConfig::CollapsedEdge {
                    angle_deg: -60.0,
                    length: 8.0,
                    width: 2.8,
                    depth: 0.5,
                    inner: true,
                },
                ring(),
            ),
            (
                DefectConfig::Ripple {
                    u: 0.0,
                    v: 0.0,
                    length: 24.0,
                    width: 12.0,
                    wavelength: 6.0,
                    amplitude: 0.5,
                    phase_deg: 40.0,
                    angle_deg: 0.0,
                    arc: false,
                },
                rect(),
            ),
            (
                DefectConfig::Ripple {
                    u: 3.0,
                    v: 1.0,
                    length: 18.0,
                    width: 10.0,
                    wavelength: 6.0,
                    amplitude: 0.4,
                    phase_deg: -70.0,
                    angle_deg: 90.0,
                    arc: false,
                },
                rect(),
            ),
            (
                DefectConfig::Ripple {
                    u: -10.0,
                    v: -8.0,
                    length: 20.0,
                    width: 3.5,
                    wavelength: 5.0,
                    amplitude: 0.3,
                    phase_deg: 15.0,
                    angle_deg: 0.0,
                    arc: true,
                },
                ring(),
            ),
            (
                DefectConfig::Mixed {
                    u: 1.0,
                    v: -2.0,
                    angle_deg: 35.0,
                    separation: 7.5,
                    bulge_length: 6.0,
                    bulge_width: 4.0,
                    height: 0.5,
                    dent_length: 8.0,
                    dent_width: 3.0,
                    dent_angle_deg: 90.0,
                    depth: 0.6,
                },
                rect(),
            ),
        ]
    }

    /// Samples the unculled shape on a fine grid well past its bounding box.
    fn sample(d: &Defect, step: f64) -> Vec<(f64, f64, f64)> {
        let mut out = Vec::new();
        let (mu, mv) = ((d.umax - d.umin) * 0.3 + 1.0, (d.vmax - d.vmin) * 0.3 + 1.0);
        let mut u = d.umin - mu;
        while u <= d.umax + mu {
            let mut v = d.vmin - mv;
            while v <= d.vmax + mv {
                out.push((u, v, d.eval_unculled(u, v)));
                v += step;
            }
            u += step;
        }
        out
    }

    #[test]
    fn culling_loses_nothing_and_peaks_match_the_truth() {
        for (i, (config, footprint)) in every_kind().iter().enumerate() {
            let d = Defect::new(i, config, footprint).expect("valid defect");
            let samples = sample(&d, 0.05);
            let (mut max, mut min) = (0.0_f64, 0.0_f64);
            for &(u, v, h) in &samples {
                // Culling by the box is exact: nothing is lost on the top.
                if footprint.contains(u, v) {
                    assert_eq!(d.eval(u, v), h, "{:?} at ({u}, {v})", d.kind);
                    max = max.max(h);
                    min = min.min(h);
                }
            }
            assert!(
                (max - d.max_dev).abs() < 0.01 && (min - d.min_dev).abs() < 0.01,
                "{:?}: {min}..{max}",
                d.kind
            );
            let peak = d.eval(d.peak.0, d.peak.1);
            let expected = if d.max_dev >= -d.min_dev {
                d.max_dev
            } else {
                d.min_dev
            };
            assert!(
                (peak - expected).abs() < 1e-9,
                "{:?}: {peak} at the peak, expected {expected}",
                d.kind
            );
            assert!(footprint.contains(d.peak.0, d.peak.1), "{:?}", d.kind);
        }
    }

    #[test]
    fn the_slope_bound_holds() {
        for (i, (config, footprint)) in every_kind().iter().enumerate() {
            let d = Defect::new(i, config, footprint).expect("valid defect");
            let h = 1e-4;
            let mut steepest = 0.0_f64;
            for (u, v, z) in sample(&d, 0.1) {
                if !footprint.contains(u, v) {
                    continue;
                }
                let du = (d.eval_unculled(u + h, v) - z) / h;
                let dv = (d.eval_unculled(u, v + h) - z) / h;
                steepest = steepest.max((du * du + dv * dv).sqrt());
            }
            assert!(
                steepest <= d.slope * 1.001,
                "{:?}: {steepest} > bound {}",
                d.kind,
                d.slope
            );
            assert!(
                steepest > 0.5 * d.slope,
                "{:?}: bound {} is far too loose ({steepest})",
                d.kind,
                d.slope
            );
        }
    }

    #[test]
    fn a_flat_blob_is_flat_on_top_and_ends_at_its_ellipse() {
        let config = DefectConfig::FlatBlob {
            u: 1.0,
            v: 2.0,
            length: 10.0,
            width: 6.0,
            angle_deg: 0.0,
            height: 0.6,
            flank: 0.4,
        };
        let d = Defect::new(0, &config, &rect()).expect("valid");
        assert_eq!((d.max_dev, d.min_dev), (0.6, 0.0));
        assert_eq!((d.umin, d.umax, d.vmin, d.vmax), (-4.0, 6.0, -1.0, 5.0));
        // The plateau reaches 60 % of each semi-axis; the flank falls to zero at the ellipse.
        for (u, v) in [(1.0, 2.0), (1.0 + 2.99, 2.0), (1.0, 2.0 + 1.79)] {
            assert_eq!(d.eval(u, v), 0.6, "at ({u}, {v})");
        }
        assert!(d.eval(1.0 + 4.0, 2.0) > 0.0 && d.eval(1.0 + 4.0, 2.0) < 0.6);
        assert_eq!(d.eval(1.0 + 5.0, 2.0), 0.0);
        assert_eq!(d.eval(1.0, 2.0 + 3.01), 0.0);
        // Its plateau's area is that of the inner ellipse.
        let step = 0.02;
        let flat = sample(&d, step)
            .iter()
            .filter(|&&(_, _, h)| h == 0.6)
            .count() as f64
            * step
            * step;
        let expected = std::f64::consts::PI * 3.0 * 1.8;
        assert!((flat - expected).abs() < 0.03 * expected, "{flat} mm²");
        // Flank 1 is the blob.
        let blob = Defect::new(
            0,
            &DefectConfig::FlatBlob {
                u: 1.0,
                v: 2.0,
                length: 10.0,
                width: 6.0,
                angle_deg: 0.0,
                height: 0.6,
                flank: 1.0,
            },
            &rect(),
        )
        .expect("valid");
        let same = Defect::new(
            0,
            &DefectConfig::Blob {
                u: 1.0,
                v: 2.0,
                length: 10.0,
                width: 6.0,
                angle_deg: 0.0,
                height: 0.6,
            },
            &rect(),
        )
        .expect("valid");
        for (u, v, h) in sample(&same, 0.3) {
            assert_eq!(blob.eval(u, v), h);
        }
    }

    #[test]
    fn a_mixed_pair_has_both_signs_apart() {
        let (config, fp) = every_kind().pop().expect("the mixed pair");
        let d = Defect::new(0, &config, &fp).expect("valid");
        assert_eq!(d.kind.class(), DefectClass::Wavy);
        assert_eq!((d.max_dev, d.min_dev), (0.5, -0.6));
        // Nowhere do the two add: every sample is one or the other.
        let samples = sample(&d, 0.05);
        assert!(samples.iter().any(|s| s.2 > 0.45) && samples.iter().any(|s| s.2 < -0.55));
        // The truth rectangle holds the support.
        let (s, c) = d.axis.sin_cos();
        for &(u, v, h) in &samples {
            if h != 0.0 {
                let (du, dv) = (u - d.centre.0, v - d.centre.1);
                assert!((c * du + s * dv).abs() <= d.length / 2.0 + 1e-9);
                assert!((c * dv - s * du).abs() <= d.width / 2.0 + 1e-9);
            }
        }
        // Closer than their reach, they would overlap: refused.
        let close = DefectConfig::Mixed {
            u: 1.0,
            v: -2.0,
            angle_deg: 35.0,
            separation: 4.0,
            bulge_length: 6.0,
            bulge_width: 4.0,
            height: 0.5,
            dent_length: 8.0,
            dent_width: 3.0,
            dent_angle_deg: 90.0,
            depth: 0.6,
        };
        let err = Defect::new(2, &close, &fp)
            .expect_err("overlap")
            .to_string();
        assert!(err.contains("overlap"), "{err}");
    }

    #[test]
    fn arcs_and_rims_follow_the_ring() {
        let fp = ring();
        let arc = Defect::new(
            0,
            &DefectConfig::Ridge {
                u: 0.0,
                v: 13.0,
                length: 10.0,
                width: 3.0,
                height: 0.5,
                arc: true,
            },
            &fp,
        )
        .expect("valid");
        // Along the circle of radius 13 the crest is on its plateau, 3 mm of arc either way.
        for a in [-3.0_f64 / 13.0, 0.0, 3.0 / 13.0] {
            let (s, c) = (std::f64::consts::FRAC_PI_2 + a).sin_cos();
            assert!(
                (arc.eval(13.0 * c, 13.0 * s) - 0.5).abs() < 1e-12,
                "angle {a}"
            );
        }
        assert_eq!(arc.eval(0.0, 14.5), 0.0);
        // Off the ring: too wide, or a blob over the hole.
        for bad in [
            DefectConfig::Ridge {
                u: 0.0,
                v: 13.0,
                length: 10.0,
                width: 7.0,
                height: 0.5,
                arc: true,
            },
            DefectConfig::Blob {
                u: 0.0,
                v: 0.0,
                length: 36.0,
                width: 36.0,
                angle_deg: 0.0,
                height: 0.5,
            },
            DefectConfig::Pit {
                u: 0.0,
                v: 11.0,
                length: 3.0,
                width: 3.0,
                angle_deg: 0.0,
                depth: 0.3,
            },
        ] {
            let err = Defect::new(1, &bad, &fp)
                .expect_err("off the ring")
                .to_string();
            assert!(err.contains("beyond"), "{err}");
        }
        // A pit narrower than the ring's wall fits.
        Defect::new(
            1,
            &DefectConfig::Pit {
                u: 0.0,
                v: -13.0,
                length: 5.0,
                width: 2.5,
                angle_deg: 0.0,
                depth: 0.3,
            },
            &fp,
        )
        .expect("a pit on the ring");
        // The inner rim's collapse is down at the hole's edge.
        let rim = Defect::new(
            2,
            &DefectConfig::CollapsedEdge {
                angle_deg: 90.0,
                length: 6.0,
                width: 2.0,
                depth: 0.4,
                inner: true,
            },
            &fp,
        )
        .expect("valid");
        assert!((rim.eval(0.0, 10.2) + 0.4).abs() < 1e-12);
        assert_eq!(rim.eval(0.0, 12.5), 0.0);
        assert_eq!(rim.eval(0.0, 15.9), 0.0);
        assert!(
            Defect::new(
                3,
                &DefectConfig::CollapsedEdge {
                    angle_deg: 90.0,
                    length: 6.0,
                    width: 2.0,
                    depth: 0.4,
                    inner: true,
                },
                &rect(),
            )
            .is_err(),
            "a block has no inner rim"
        );
    }

    #[test]
    fn bad_defects_are_refused_with_their_field() {
        let steep = DefectConfig::Blob {
            u: 0.0,
            v: 0.0,
            length: 1.0,
            width: 1.0,
            angle_deg: 0.0,
            height: 1.0,
        };
        let off_top = DefectConfig::Pit {
            u: 19.0,
            v: 0.0,
            length: 4.0,
            width: 4.0,
            angle_deg: 0.0,
            depth: 0.5,
        };
        let nan = DefectConfig::Trench {
            u: f64::NAN,
            v: 0.0,
            length: 8.0,
            width: 3.0,
            depth: 0.5,
            arc: false,
        };
        let past_corner = DefectConfig::CollapsedEdge {
            angle_deg: 0.0,
            length: 30.0,
            width: 3.0,
            depth: 0.5,
            inner: false,
        };
        let bad_flank = DefectConfig::FlatBlob {
            u: 0.0,
            v: 0.0,
            length: 6.0,
            width: 6.0,
            angle_deg: 0.0,
            height: 0.5,
            flank: 0.0,
        };
        for (config, needle) in [
            (steep, "steeper"),
            (off_top, "beyond"),
            (nan, "defects[3].u"),
            (past_corner, "corner"),
            (bad_flank, "defects[3].flank"),
        ] {
            let err = Defect::new(3, &config, &rect())
                .expect_err("refused")
                .to_string();
            assert!(err.contains(needle), "{err}");
        }
    }
}
