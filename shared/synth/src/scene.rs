//! The scene: substrate, part, top texture, defects and reflection streaks, compiled from a
//! [`SceneConfig`] into a height field that is cheap to evaluate.
//!
//! The surface over a point `(x, y)` of the scene frame is: over the part's footprint, the
//! part's top `layers x layer_thickness + deviation(u, v)`; over the rest of the plate (and
//! a ring's hole), the substrate's top `z = 0`; beyond the plate, nothing. The deviation of
//! the top sums the track scallops (one parabolic arc per track, mean zero; the tracks of a
//! ring are circles), bilinear value-noise roughness, the roll-off along the border, and the
//! defects, each culled by its bounding box. Walls are vertical. Everything is deterministic
//! for the config's seed.
//!
//! The scene frame is the workpiece frame turned by the scene's tilt
//! ([`Scene::scene_to_workpiece`]); the height field and its queries live in the scene frame,
//! the ground truth and [`Scene::reference_plane`] in the workpiece frame.

use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{PartConfig, PartShape, SceneConfig, TiltConfig, TopConfig};
use crate::defect::{Defect, DefectTruth};
use crate::error::{SynthError, check_finite, check_range};
use crate::footprint::Footprint;

/// Most cells a roughness grid may have (16 MB of `f32`).
const MAX_ROUGHNESS_CELLS: usize = 4_000_000;

/// A compiled scene. Build it with [`Scene::new`]; it is immutable and `Sync`, so one scene
/// can serve many scanning threads.
#[derive(Clone, Debug)]
pub struct Scene {
    pub(crate) substrate: Substrate,
    pub(crate) part: Option<Part>,
    pub(crate) streaks: Vec<Streak>,
    pub(crate) outlier_fraction: f64,
    pub(crate) mixed_pixels: f64,
    pub(crate) dropout_probability: f64,
    pub(crate) dropout_length: u32,
    /// The scene frame's pose, when the scene is tilted.
    pub(crate) tilt: Option<Tilt>,
    truth: Vec<DefectTruth>,
}

/// The pose of a tilted scene's frame: `T_F^W` and its inverse.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tilt {
    pub(crate) to_workpiece: Isometry3<f64>,
    pub(crate) to_scene: Isometry3<f64>,
}

/// The plate, centred on the workpiece origin, top face at z = 0.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Substrate {
    pub(crate) half_x: f64,
    pub(crate) half_y: f64,
    pub(crate) thickness: f64,
}

impl Substrate {
    #[inline]
    pub(crate) fn contains(&self, x: f64, y: f64) -> bool {
        x.abs() <= self.half_x && y.abs() <= self.half_y
    }
}

/// Where the part stands and how it was built: what a tool path and a label need.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartGeometry {
    /// Footprint shape.
    pub shape: PartShape,
    /// Centre of the footprint, workpiece frame, mm.
    pub centre: Point2<f64>,
    /// Direction of the tracks (part u axis) from workpiece x, radians.
    pub yaw: f64,
    /// Size along the tracks, mm (a cylinder's or ring's outer diameter).
    pub length: f64,
    /// Size across the tracks, mm (a cylinder's or ring's outer diameter).
    pub width: f64,
    /// Block and wall: radius of the footprint's corners, mm (0: square corners; absent in
    /// labels written before it existed).
    #[serde(default)]
    pub corner_radius: f64,
    /// Ring: radius of its hole, mm (0 for the other shapes).
    #[serde(default)]
    pub inner_radius: f64,
    /// Number of layers.
    pub layers: u32,
    /// Layer thickness, mm.
    pub layer_thickness: f64,
    /// Nominal height of the top, `layers x layer_thickness`, mm.
    pub top_z: f64,
    /// Distance between tracks, mm.
    pub track_pitch: f64,
}

impl PartGeometry {
    /// Unit vector of the track direction (part u) in the workpiece frame.
    pub fn track_direction(&self) -> Vector2<f64> {
        Vector2::new(self.yaw.cos(), self.yaw.sin())
    }

    /// Workpiece point of part coordinates `(u, v)`.
    pub fn to_workpiece(&self, u: f64, v: f64) -> Point2<f64> {
        let (s, c) = self.yaw.sin_cos();
        Point2::new(self.centre.x + c * u - s * v, self.centre.y + s * u + c * v)
    }

    /// Part coordinates `(u, v)` of a workpiece point.
    pub fn to_part(&self, p: &Point2<f64>) -> (f64, f64) {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (p.x - self.centre.x, p.y - self.centre.y);
        (c * dx + s * dy, c * dy - s * dx)
    }

    /// `v` of each track's centre line, in order: the tracks fill the width at the pitch and
    /// are centred on the part. (A ring's tracks are circles, [`PartGeometry::track_radii`];
    /// these straight lines over its outer diameter are what a raster scan follows.)
    pub fn track_centres(&self) -> Vec<f64> {
        let n = ((self.width / self.track_pitch).round() as usize).max(1);
        (0..n)
            .map(|k| (k as f64 - (n as f64 - 1.0) / 2.0) * self.track_pitch)
            .collect()
    }

    /// A ring's circular tracks: their radii, in order, filling its wall at the pitch and
    /// centred on it (empty for the other shapes).
    pub fn track_radii(&self) -> Vec<f64> {
        if self.shape != PartShape::Ring {
            return Vec::new();
        }
        let (r_in, r_out) = (self.inner_radius, self.length / 2.0);
        let n = (((r_out - r_in) / self.track_pitch).round() as usize).max(1);
        let mid = (r_in + r_out) / 2.0;
        (0..n)
            .map(|k| mid + (k as f64 - (n as f64 - 1.0) / 2.0) * self.track_pitch)
            .collect()
    }

    /// Half the length of the top along the track line at `v`, if that line crosses it.
    pub fn half_length_at(&self, v: f64) -> Option<f64> {
        self.footprint().half_u_at(v)
    }

    pub(crate) fn footprint(&self) -> Footprint {
        match self.shape {
            PartShape::Block | PartShape::Wall => Footprint::Rect {
                hu: self.length / 2.0,
                hv: self.width / 2.0,
                rc: self.corner_radius,
            },
            PartShape::Cylinder => Footprint::Disk {
                r: self.length / 2.0,
            },
            PartShape::Ring => Footprint::Annulus {
                r_in: self.inner_radius,
                r_out: self.length / 2.0,
            },
        }
    }
}

/// Bilinear value noise on a regular grid, in part coordinates.
#[derive(Clone, Debug)]
struct Roughness {
    amplitude: f64,
    u0: f64,
    v0: f64,
    inv_cell: f64,
    nu: usize,
    nv: usize,
    /// Values in [-1, 1], row-major in v.
    values: Vec<f32>,
}

impl Roughness {
    fn new(
        amplitude: f64,
        cell: f64,
        hu: f64,
        hv: f64,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self, SynthError> {
        if amplitude == 0.0 {
            return Ok(Self {
                amplitude,
                u0: 0.0,
                v0: 0.0,
                inv_cell: 0.0,
                nu: 0,
                nv: 0,
                values: Vec::new(),
            });
        }
        // Two cells of margin: ray iterations may look just past the border.
        let nu = (2.0 * hu / cell).ceil() as usize + 5;
        let nv = (2.0 * hv / cell).ceil() as usize + 5;
        if nu.saturating_mul(nv) > MAX_ROUGHNESS_CELLS {
            return Err(SynthError::invalid(
                "top.roughness_cell",
                format!("{cell} mm needs a {nu} x {nv} grid on this part; make the cell larger"),
            ));
        }
        let values = (0..nu * nv)
            .map(|_| rng.gen_range(-1.0_f32..=1.0))
            .collect();
        Ok(Self {
            amplitude,
            u0: -hu - 2.0 * cell,
            v0: -hv - 2.0 * cell,
            inv_cell: 1.0 / cell,
            nu,
            nv,
            values,
        })
    }

    #[inline]
    fn at(&self, u: f64, v: f64) -> f64 {
        if self.nu == 0 {
            return 0.0;
        }
        // Clamped so that every index below is in the grid (NaN casts to 0).
        let x = ((u - self.u0) * self.inv_cell).clamp(0.0, (self.nu - 2) as f64);
        let y = ((v - self.v0) * self.inv_cell).clamp(0.0, (self.nv - 2) as f64);
        let (i, j) = (x as usize, y as usize);
        let (fx, fy) = (x - i as f64, y - j as f64);
        let k = j * self.nu + i;
        let (a, b) = (f64::from(self.values[k]), f64::from(self.values[k + 1]));
        let (c, d) = (
            f64::from(self.values[k + self.nu]),
            f64::from(self.values[k + self.nu + 1]),
        );
        let lower = a + (b - a) * fx;
        let upper = c + (d - c) * fx;
        self.amplitude * (lower + (upper - lower) * fy)
    }

    /// Largest slope of the interpolated noise.
    fn slope(&self) -> f64 {
        2.0 * std::f64::consts::SQRT_2 * self.amplitude * self.inv_cell
    }
}

/// The compiled part.
#[derive(Clone, Debug)]
pub(crate) struct Part {
    pub(crate) geometry: PartGeometry,
    pub(crate) footprint: Footprint,
    cos: f64,
    sin: f64,
    /// `v` (or, for circular tracks, the radius) where a scallop period starts (half a pitch
    /// before the first track's crest).
    v_ref: f64,
    /// The tracks are circles about the centre (a ring).
    radial: bool,
    inv_pitch: f64,
    scallop_pv: f64,
    roughness: Roughness,
    rolloff_width: f64,
    rolloff_depth: f64,
    pub(crate) defects: Vec<Defect>,
    /// Bounds of the deviation over the top.
    pub(crate) dev_min: f64,
    pub(crate) dev_max: f64,
    /// Bound of the slope of the top.
    pub(crate) slope: f64,
}

impl Part {
    /// Part coordinates of a workpiece point.
    #[inline]
    pub(crate) fn to_local(&self, x: f64, y: f64) -> (f64, f64) {
        let (dx, dy) = (x - self.geometry.centre.x, y - self.geometry.centre.y);
        (self.cos * dx + self.sin * dy, self.cos * dy - self.sin * dx)
    }

    /// Turns a workpiece vector into part axes (z unchanged).
    #[inline]
    pub(crate) fn rotate_in(&self, x: f64, y: f64) -> (f64, f64) {
        (self.cos * x + self.sin * y, self.cos * y - self.sin * x)
    }

    /// Deviation of the top from its nominal height at `(u, v)`.
    #[inline]
    pub(crate) fn deviation(&self, u: f64, v: f64) -> f64 {
        let across = if self.radial {
            (u * u + v * v).sqrt()
        } else {
            v
        };
        // The fractional part without `floor` (a libm call on baseline x86-64).
        let x = (across - self.v_ref) * self.inv_pitch;
        let fraction = x - (x as i64) as f64;
        let f = if fraction < 0.0 {
            fraction + 0.5
        } else {
            fraction - 0.5
        };
        let mut d = self.scallop_pv * (1.0 / 3.0 - 4.0 * f * f);
        d += self.roughness.at(u, v);
        if self.rolloff_width > 0.0 {
            let inside = self.footprint.inward_distance(u, v);
            if inside < self.rolloff_width {
                let q = 1.0 - inside.max(0.0) / self.rolloff_width;
                d -= self.rolloff_depth * q * q;
            }
        }
        for defect in &self.defects {
            d += defect.eval(u, v);
        }
        d
    }

    /// Sum of the defects' offsets at `(u, v)`.
    #[inline]
    pub(crate) fn defect_deviation(&self, u: f64, v: f64) -> f64 {
        self.defects.iter().map(|d| d.eval(u, v)).sum()
    }
}

/// A glint on the surface: points measured inside it are, with some probability, displaced
/// along the laser ray (the camera saw a secondary reflection).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Streak {
    x: f64,
    y: f64,
    /// Direction of the spot's long axis.
    cos: f64,
    sin: f64,
    inv_half_len: f64,
    inv_half_wid: f64,
    pub(crate) probability: f64,
    /// Along the ray, mm (positive: behind the surface).
    pub(crate) offset: f64,
}

impl Streak {
    #[inline]
    pub(crate) fn contains(&self, x: f64, y: f64) -> bool {
        let (dx, dy) = (x - self.x, y - self.y);
        let a = (self.cos * dx + self.sin * dy) * self.inv_half_len;
        let b = (self.cos * dy - self.sin * dx) * self.inv_half_wid;
        a * a + b * b < 1.0
    }
}

impl Scene {
    /// Checks every value of `config` against its documented range and compiles the scene.
    pub fn new(config: &SceneConfig) -> Result<Self, SynthError> {
        let s = &config.substrate;
        check_range("substrate.size_x", s.size_x, 10.0, 2000.0)?;
        check_range("substrate.size_y", s.size_y, 10.0, 2000.0)?;
        check_range("substrate.thickness", s.thickness, 1.0, 200.0)?;
        let substrate = Substrate {
            half_x: s.size_x / 2.0,
            half_y: s.size_y / 2.0,
            thickness: s.thickness,
        };
        let n = &config.nuisances;
        check_range("nuisances.outlier_fraction", n.outlier_fraction, 0.0, 0.5)?;
        if n.streaks > 100 {
            return Err(SynthError::invalid(
                "nuisances.streaks",
                format!("{} is more than 100", n.streaks),
            ));
        }
        check_range("nuisances.streak_length", n.streak_length, 1e-3, 50.0)?;
        check_range("nuisances.streak_width", n.streak_width, 1e-3, 20.0)?;
        check_range(
            "nuisances.streak_probability",
            n.streak_probability,
            0.0,
            1.0,
        )?;
        check_range("nuisances.streak_offset", n.streak_offset, 0.0, 20.0)?;
        check_range("nuisances.mixed_pixels", n.mixed_pixels, 0.0, 1.0)?;
        check_range(
            "nuisances.dropout_probability",
            n.dropout_probability,
            0.0,
            1.0,
        )?;
        if !(1..=1280).contains(&n.dropout_length) {
            return Err(SynthError::invalid(
                "nuisances.dropout_length",
                format!("{} is outside [1, 1280]", n.dropout_length),
            ));
        }

        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let part = match &config.part {
            Some(p) => Some(compile_part(
                p,
                &config.top,
                &config.defects,
                &substrate,
                &mut rng,
            )?),
            None if !config.defects.is_empty() => {
                return Err(SynthError::invalid(
                    "defects",
                    "defects need a [part] to sit on",
                ));
            }
            None => None,
        };
        let streaks = (0..n.streaks)
            .map(|_| {
                place_streak(
                    part.as_ref(),
                    n.streak_length,
                    n.streak_width,
                    n.streak_probability,
                    n.streak_offset,
                    &mut rng,
                )
            })
            .collect();
        let tilt = compile_tilt(&config.tilt, part.as_ref())?;
        let truth = part
            .as_ref()
            .map(|p| truth_of(p, tilt.map(|t| t.to_workpiece)))
            .unwrap_or_default();
        Ok(Self {
            substrate,
            part,
            streaks,
            outlier_fraction: n.outlier_fraction,
            mixed_pixels: n.mixed_pixels,
            dropout_probability: n.dropout_probability,
            dropout_length: n.dropout_length,
            tilt,
            truth,
        })
    }

    /// `T_F^W`: the pose of the scene frame in the workpiece frame (the identity unless the
    /// scene is tilted).
    pub fn scene_to_workpiece(&self) -> Isometry3<f64> {
        self.tilt
            .map_or_else(Isometry3::identity, |t| t.to_workpiece)
    }

    /// A workpiece point in the scene frame, where [`Scene::surface_height`] and
    /// [`Scene::defect_deviation`] take their points.
    pub fn to_scene_frame(&self, p: &Point3<f64>) -> Point3<f64> {
        self.tilt.map_or(*p, |t| t.to_scene * p)
    }

    /// The plane of the nominal top in the workpiece frame, `[a, b, c, d]` with
    /// `a x + b y + c z + d = 0`, `(a, b, c)` the unit normal pointing up: `[0, 0, 1,
    /// -top_z]` unless the scene is tilted. It passes through the centre of the part's top
    /// at `top_z`.
    pub fn reference_plane(&self) -> [f64; 4] {
        let n = self.scene_to_workpiece().rotation * Vector3::z();
        let centre = self.part.as_ref().map_or_else(Point3::origin, |p| {
            Point3::new(p.geometry.centre.x, p.geometry.centre.y, p.geometry.top_z)
        });
        let p = self.scene_to_workpiece() * centre;
        [n.x, n.y, n.z, -(n.x * p.x + n.y * p.y + n.z * p.z)]
    }

    /// Height of the noise-free surface over point `p` of the scene frame (the workpiece frame
    /// unless the scene is tilted), or `None` beyond the plate.
    pub fn surface_height(&self, p: &Point2<f64>) -> Option<f64> {
        if let Some(part) = &self.part {
            let (u, v) = part.to_local(p.x, p.y);
            if part.footprint.contains(u, v) {
                return Some(part.geometry.top_z + part.deviation(u, v));
            }
        }
        self.substrate.contains(p.x, p.y).then_some(0.0)
    }

    /// Sum of the defects' height offsets at point `p` of the scene frame (0 off every
    /// defect).
    pub fn defect_deviation(&self, p: &Point2<f64>) -> f64 {
        self.part.as_ref().map_or(0.0, |part| {
            let (u, v) = part.to_local(p.x, p.y);
            part.defect_deviation(u, v)
        })
    }

    /// Height offset of defect `index` (config order) at point `p` of the scene frame (0 off
    /// it, or if there is no such defect).
    pub fn defect_deviation_of(&self, index: usize, p: &Point2<f64>) -> f64 {
        self.part
            .as_ref()
            .and_then(|part| {
                let d = part.defects.get(index)?;
                let (u, v) = part.to_local(p.x, p.y);
                Some(d.eval(u, v))
            })
            .unwrap_or(0.0)
    }

    /// The part, if the scene has one.
    pub fn part(&self) -> Option<&PartGeometry> {
        self.part.as_ref().map(|p| &p.geometry)
    }

    /// Nominal height of the top surface in the scene frame (the part's top, or the plate's
    /// for a bare plate).
    pub fn nominal_top_z(&self) -> f64 {
        self.part.as_ref().map_or(0.0, |p| p.geometry.top_z)
    }

    /// Ground truth of every defect, in config order, in the workpiece frame.
    pub fn ground_truth(&self) -> &[DefectTruth] {
        &self.truth
    }

    /// Largest `|deviation|` of the defect-free texture (scallops and roughness) away from
    /// the roll-off band: what a clean top can show, noise aside.
    pub fn texture_bound(&self) -> f64 {
        self.part
            .as_ref()
            .map_or(0.0, |p| 2.0 * p.scallop_pv / 3.0 + p.roughness.amplitude)
    }

    /// Bound of the top's slope (rise over run), defects included.
    pub fn slope_bound(&self) -> f64 {
        self.part.as_ref().map_or(0.0, |p| p.slope)
    }
}

fn compile_part(
    p: &PartConfig,
    top: &TopConfig,
    defects: &[crate::config::DefectConfig],
    substrate: &Substrate,
    rng: &mut ChaCha8Rng,
) -> Result<Part, SynthError> {
    let refuse = |name: &str| {
        SynthError::invalid(
            format!("part.{name}"),
            format!("a {} has no {name}", p.shape.name()),
        )
    };
    let mut corner_radius = 0.0;
    let mut inner_radius = 0.0;
    let (length, width) = match p.shape {
        PartShape::Block | PartShape::Wall => {
            if p.radius.is_some() {
                return Err(refuse("radius"));
            }
            if p.inner_radius.is_some() {
                return Err(refuse("inner_radius"));
            }
            let length = p.length.unwrap_or(40.0);
            let default_width = if p.shape == PartShape::Wall {
                5.0
            } else {
                25.0
            };
            let width = p.width.unwrap_or(default_width);
            check_range("part.length", length, 2.0, 1000.0)?;
            if p.shape == PartShape::Wall {
                check_range("part.width", width, 1.0, 12.0)?;
            } else {
                check_range("part.width", width, 2.0, 1000.0)?;
            }
            corner_radius = p.corner_radius.unwrap_or(0.0);
            check_range(
                "part.corner_radius",
                corner_radius,
                0.0,
                length.min(width) / 2.0,
            )?;
            (length, width)
        }
        PartShape::Cylinder | PartShape::Ring => {
            if p.length.is_some() {
                return Err(refuse("length"));
            }
            if p.width.is_some() {
                return Err(refuse("width"));
            }
            if p.corner_radius.is_some() {
                return Err(refuse("corner_radius"));
            }
            let r = p.radius.unwrap_or(15.0);
            check_range("part.radius", r, 2.0, 500.0)?;
            if p.shape == PartShape::Ring {
                inner_radius = p.inner_radius.unwrap_or(r - 4.0);
                check_range("part.inner_radius", inner_radius, 1.0, r - 1.0)?;
            } else if p.inner_radius.is_some() {
                return Err(refuse("inner_radius"));
            }
            (2.0 * r, 2.0 * r)
        }
    };
    check_finite("part.center_x", p.center_x)?;
    check_finite("part.center_y", p.center_y)?;
    check_range("part.yaw_deg", p.yaw_deg, -360.0, 360.0)?;
    if !(1..=5000).contains(&p.layers) {
        return Err(SynthError::invalid(
            "part.layers",
            format!("{} is outside [1, 5000]", p.layers),
        ));
    }
    check_range("part.layer_thickness", p.layer_thickness, 0.05, 2.0)?;
    check_range("part.track_pitch", p.track_pitch, 0.5, 10.0)?;
    check_range("top.scallop_height", top.scallop_height, 0.0, 1.0)?;
    check_range("top.roughness", top.roughness, 0.0, 0.5)?;
    check_range("top.roughness_cell", top.roughness_cell, 0.1, 10.0)?;
    check_range("top.rolloff_width", top.rolloff_width, 0.0, 10.0)?;
    check_range("top.rolloff_depth", top.rolloff_depth, 0.0, 5.0)?;

    let geometry = PartGeometry {
        shape: p.shape,
        centre: Point2::new(p.center_x, p.center_y),
        yaw: p.yaw_deg.to_radians(),
        length,
        width,
        corner_radius,
        inner_radius,
        layers: p.layers,
        layer_thickness: p.layer_thickness,
        top_z: f64::from(p.layers) * p.layer_thickness,
        track_pitch: p.track_pitch,
    };
    let footprint = geometry.footprint();
    let (hu, hv) = (length / 2.0, width / 2.0);
    let corners: Vec<Point2<f64>> = match footprint {
        Footprint::Rect { .. } => vec![
            geometry.to_workpiece(-hu, -hv),
            geometry.to_workpiece(-hu, hv),
            geometry.to_workpiece(hu, -hv),
            geometry.to_workpiece(hu, hv),
        ],
        Footprint::Disk { r } | Footprint::Annulus { r_out: r, .. } => {
            let c = geometry.centre;
            vec![Point2::new(c.x - r, c.y - r), Point2::new(c.x + r, c.y + r)]
        }
    };
    if corners.iter().any(|c| !substrate.contains(c.x, c.y)) {
        return Err(SynthError::invalid(
            "part",
            "its footprint reaches beyond the substrate",
        ));
    }
    let roughness = Roughness::new(top.roughness, top.roughness_cell, hu, hv, rng)?;
    let defects = defects
        .iter()
        .enumerate()
        .map(|(i, d)| Defect::new(i, d, &footprint))
        .collect::<Result<Vec<_>, _>>()?;
    let radial = p.shape == PartShape::Ring;
    let first_track = if radial {
        geometry.track_radii().first().copied().unwrap_or(0.0)
    } else {
        geometry.track_centres().first().copied().unwrap_or(0.0)
    };
    let scallop_pv = top.scallop_height;
    let rolloff_slope = if top.rolloff_width > 0.0 {
        2.0 * top.rolloff_depth / top.rolloff_width
    } else {
        0.0
    };
    // Only defects whose boxes overlap add up: every defect under a point overlaps the others
    // there, so the worst sum is a defect's slope plus those of the defects overlapping it.
    let overlaps = |a: &Defect, b: &Defect| {
        a.umin <= b.umax && b.umin <= a.umax && a.vmin <= b.vmax && b.vmin <= a.vmax
    };
    let defect_slope = defects
        .iter()
        .enumerate()
        .map(|(i, a)| {
            a.slope
                + defects
                    .iter()
                    .enumerate()
                    .filter(|&(j, b)| j != i && overlaps(a, b))
                    .map(|(_, b)| b.slope)
                    .sum::<f64>()
        })
        .fold(0.0, f64::max);
    let slope = 4.0 * scallop_pv / p.track_pitch + roughness.slope() + rolloff_slope + defect_slope;
    let dev_max = scallop_pv / 3.0 + top.roughness + defects.iter().map(|d| d.max_dev).sum::<f64>();
    let dev_min = -2.0 * scallop_pv / 3.0 - top.roughness - top.rolloff_depth
        + defects.iter().map(|d| d.min_dev).sum::<f64>();
    let (sin, cos) = geometry.yaw.sin_cos();
    Ok(Part {
        geometry,
        footprint,
        cos,
        sin,
        v_ref: first_track - p.track_pitch / 2.0,
        radial,
        inv_pitch: 1.0 / p.track_pitch,
        scallop_pv,
        roughness,
        rolloff_width: top.rolloff_width,
        rolloff_depth: top.rolloff_depth,
        defects,
        dev_min,
        dev_max,
        slope,
    })
}

fn place_streak(
    part: Option<&Part>,
    length: f64,
    width: f64,
    probability: f64,
    offset: f64,
    rng: &mut ChaCha8Rng,
) -> Streak {
    let (centre, axis) = match part {
        Some(part) => {
            let g = &part.geometry;
            let (hu, hv) = (g.length / 2.0, g.width / 2.0);
            // Rejection sampling on the footprint; the centre (a ring's wall at +u) always
            // qualifies.
            let (mut u, mut v) = match part.footprint {
                Footprint::Annulus { r_in, r_out } => ((r_in + r_out) / 2.0, 0.0),
                _ => (0.0, 0.0),
            };
            for _ in 0..64 {
                let (cu, cv) = (rng.gen_range(-hu..=hu), rng.gen_range(-hv..=hv));
                if part.footprint.contains(cu, cv) {
                    (u, v) = (cu, cv);
                    break;
                }
            }
            // Long axis across the tracks, as a glint on a bead crest lies.
            (g.to_workpiece(u, v), g.yaw + std::f64::consts::FRAC_PI_2)
        }
        None => (
            Point2::new(rng.gen_range(-30.0..=30.0), rng.gen_range(-30.0..=30.0)),
            std::f64::consts::FRAC_PI_2,
        ),
    };
    let magnitude = offset * rng.gen_range(0.5..=1.0);
    let offset = if rng.gen_bool(0.75) {
        magnitude
    } else {
        -magnitude
    };
    let (sin, cos) = axis.sin_cos();
    Streak {
        x: centre.x,
        y: centre.y,
        cos,
        sin,
        inv_half_len: 2.0 / length,
        inv_half_wid: 2.0 / width,
        probability,
        offset,
    }
}

/// `T_F^W` and its inverse: the turn about the centre of the part's nominal top.
fn compile_tilt(tilt: &TiltConfig, part: Option<&Part>) -> Result<Option<Tilt>, SynthError> {
    check_range("tilt.about_x_deg", tilt.about_x_deg, -10.0, 10.0)?;
    check_range("tilt.about_y_deg", tilt.about_y_deg, -10.0, 10.0)?;
    if tilt.about_x_deg == 0.0 && tilt.about_y_deg == 0.0 {
        return Ok(None);
    }
    let rotation =
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), tilt.about_y_deg.to_radians())
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt.about_x_deg.to_radians());
    let pivot = part.map_or_else(Vector3::zeros, |p| {
        Vector3::new(p.geometry.centre.x, p.geometry.centre.y, p.geometry.top_z)
    });
    let to_workpiece = Translation3::from(pivot)
        * Isometry3::from_parts(Translation3::identity(), rotation)
        * Translation3::from(-pivot);
    Ok(Some(Tilt {
        to_workpiece,
        to_scene: to_workpiece.inverse(),
    }))
}

fn truth_of(part: &Part, tilt: Option<Isometry3<f64>>) -> Vec<DefectTruth> {
    let g = &part.geometry;
    let tf = |p: Point3<f64>| tilt.map_or(p, |t| t * p);
    let on_top = |(u, v): (f64, f64)| {
        let p = g.to_workpiece(u, v);
        tf(Point3::new(p.x, p.y, g.top_z + part.deviation(u, v)))
    };
    part.defects
        .iter()
        .map(|d| {
            let corners: Vec<Point3<f64>> = [
                (d.umin, d.vmin),
                (d.umin, d.vmax),
                (d.umax, d.vmin),
                (d.umax, d.vmax),
            ]
            .iter()
            .flat_map(|&(u, v)| {
                let p = g.to_workpiece(u, v);
                [g.top_z + d.min_dev, g.top_z + d.max_dev].map(|z| tf(Point3::new(p.x, p.y, z)))
            })
            .collect();
            let fold = |f: fn(f64, f64) -> f64, axis: fn(&Point3<f64>) -> f64| {
                corners.iter().map(axis).reduce(f).unwrap_or(0.0)
            };
            let axis_angle = match tilt {
                Some(t) => {
                    let (s, c) = (g.yaw + d.axis).sin_cos();
                    let a = t.rotation * Vector3::new(c, s, 0.0);
                    a.y.atan2(a.x)
                }
                None => g.yaw + d.axis,
            };
            let peak_deviation = if d.max_dev >= -d.min_dev {
                d.max_dev
            } else {
                d.min_dev
            };
            DefectTruth {
                kind: d.kind,
                centre: on_top(d.centre),
                peak: on_top(d.peak),
                length: d.length,
                width: d.width,
                axis_angle,
                bbox_min: Point3::new(
                    fold(f64::min, |p| p.x),
                    fold(f64::min, |p| p.y),
                    fold(f64::min, |p| p.z),
                ),
                bbox_max: Point3::new(
                    fold(f64::max, |p| p.x),
                    fold(f64::max, |p| p.y),
                    fold(f64::max, |p| p.z),
                ),
                peak_deviation,
                max_deviation: d.max_dev,
                min_deviation: d.min_dev,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::DefectConfig;

    fn block_scene(defects: Vec<DefectConfig>) -> Scene {
        let config = SceneConfig {
            seed: 3,
            part: Some(PartConfig {
                yaw_deg: 30.0,
                center_x: 5.0,
                center_y: -4.0,
                ..PartConfig::default()
            }),
            defects,
            ..SceneConfig::default()
        };
        Scene::new(&config).expect("valid scene")
    }

    #[test]
    fn a_clean_top_stays_inside_its_texture_bound() {
        let scene = block_scene(vec![]);
        let g = *scene.part().expect("part");
        let bound = scene.texture_bound();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        // Interior only: the roll-off band (1 mm by default) is not texture.
        for i in 0..=200 {
            for j in 0..=200 {
                let u = -18.5 + 37.0 * f64::from(i) / 200.0;
                let v = -11.0 + 22.0 * f64::from(j) / 200.0;
                let z = scene
                    .surface_height(&g.to_workpiece(u, v))
                    .expect("on the top")
                    - g.top_z;
                lo = lo.min(z);
                hi = hi.max(z);
            }
        }
        assert!(
            lo >= -bound - 1e-12 && hi <= bound + 1e-12,
            "{lo}..{hi} outside ±{bound}"
        );
        // The texture is really there: scallops of 0.03 mm and roughness of 0.01 mm.
        assert!(hi - lo > 0.03, "{lo}..{hi}");
    }

    #[test]
    fn the_top_rolls_off_at_its_border_and_walls_drop_to_the_plate() {
        let scene = block_scene(vec![]);
        let g = *scene.part().expect("part");
        let at = |u: f64, v: f64| {
            scene
                .surface_height(&g.to_workpiece(u, v))
                .expect("on the plate")
        };
        assert!((at(0.0, 12.5) - (g.top_z - 0.2)).abs() <= scene.texture_bound() + 1e-9);
        assert_eq!(at(0.0, 12.6), 0.0);
        assert_eq!(at(20.1, 0.0), 0.0);
        assert_eq!(scene.surface_height(&Point2::new(80.0, 0.0)), None);
    }

    #[test]
    fn scallop_crests_sit_on_the_track_centres() {
        let config = SceneConfig {
            part: Some(PartConfig::default()),
            top: TopConfig {
                roughness: 0.0,
                rolloff_width: 0.0,
                ..TopConfig::default()
            },
            ..SceneConfig::default()
        };
        let scene = Scene::new(&config).expect("scene");
        let g = *scene.part().expect("part");
        let tracks = g.track_centres();
        assert_eq!(tracks.len(), 10, "25 mm at 2.5 mm pitch");
        for v in tracks {
            let crest = scene.surface_height(&g.to_workpiece(0.0, v)).expect("top") - g.top_z;
            assert!((crest - 0.01).abs() < 1e-12, "crest {crest} at v = {v}");
            let valley = scene
                .surface_height(&g.to_workpiece(0.0, v + 1.25))
                .expect("top")
                - g.top_z;
            assert!((valley + 0.02).abs() < 1e-9, "valley {valley}");
        }
    }

    #[test]
    fn ground_truth_is_in_the_workpiece_frame() {
        let scene = block_scene(vec![DefectConfig::Blob {
            u: 6.0,
            v: -4.0,
            length: 4.0,
            width: 3.0,
            angle_deg: 0.0,
            height: 0.7,
        }]);
        let g = *scene.part().expect("part");
        let t = &scene.ground_truth()[0];
        let expected = g.to_workpiece(6.0, -4.0);
        assert!((t.peak.x - expected.x).abs() < 1e-12 && (t.peak.y - expected.y).abs() < 1e-12);
        assert_eq!(t.peak_deviation, 0.7);
        assert!((scene.defect_deviation(&expected) - 0.7).abs() < 1e-12);
        // The surface there is the nominal top, the texture, and the blob.
        assert!((t.peak.z - g.top_z - 0.7).abs() <= scene.texture_bound());
        assert!(t.bbox_min.x < expected.x && expected.x < t.bbox_max.x);
        assert_eq!(t.bbox_max.z, g.top_z + 0.7);
    }

    #[test]
    fn a_ring_has_circular_tracks_and_a_hole_onto_the_plate() {
        let config = SceneConfig {
            part: Some(PartConfig {
                shape: PartShape::Ring,
                radius: Some(14.0),
                inner_radius: Some(9.0),
                track_pitch: 2.5,
                center_x: 3.0,
                ..PartConfig::default()
            }),
            top: TopConfig {
                roughness: 0.0,
                rolloff_width: 0.0,
                ..TopConfig::default()
            },
            ..SceneConfig::default()
        };
        let scene = Scene::new(&config).expect("scene");
        let g = *scene.part().expect("part");
        assert_eq!((g.length, g.inner_radius), (28.0, 9.0));
        assert_eq!(g.track_radii(), vec![10.25, 12.75]);
        // The same height all round a track: crests on the track circles, valleys between.
        for a in [0.0_f64, 1.0, 2.5, 4.0] {
            let at = |r: f64| {
                scene
                    .surface_height(&g.to_workpiece(r * a.cos(), r * a.sin()))
                    .expect("on the plate")
                    - g.top_z
            };
            assert!((at(10.25) - 0.01).abs() < 1e-12 && (at(12.75) - 0.01).abs() < 1e-12);
            assert!((at(11.5) + 0.02).abs() < 1e-9);
            // The hole and the outside are the plate.
            assert_eq!(at(8.9), -g.top_z);
            assert_eq!(at(14.1), -g.top_z);
        }
        // A defect must stay on the ring's wall.
        let over_hole = SceneConfig {
            defects: vec![crate::config::DefectConfig::Blob {
                u: 0.0,
                v: 0.0,
                length: 6.0,
                width: 6.0,
                angle_deg: 0.0,
                height: 0.5,
            }],
            ..config
        };
        assert!(Scene::new(&over_hole).is_err());
    }

    #[test]
    fn rounded_corners_drop_to_the_plate_and_tilt_keeps_the_truth_on_the_surface() {
        let part = PartConfig {
            corner_radius: Some(6.0),
            ..PartConfig::default()
        };
        let config = SceneConfig {
            part: Some(part),
            defects: vec![crate::config::DefectConfig::FlatBlob {
                u: 4.0,
                v: 3.0,
                length: 8.0,
                width: 6.0,
                angle_deg: 10.0,
                height: 0.5,
                flank: 0.5,
            }],
            ..SceneConfig::default()
        };
        let scene = Scene::new(&config).expect("scene");
        let g = *scene.part().expect("part");
        // 40 x 25 mm: the square corner is gone, the middle of its arc is on the border.
        assert_eq!(scene.surface_height(&g.to_workpiece(19.8, 12.3)), Some(0.0));
        assert!(
            scene
                .surface_height(&g.to_workpiece(14.0, 12.4))
                .expect("top")
                > 9.0
        );
        assert_eq!(scene.reference_plane(), [0.0, 0.0, 1.0, -10.0]);
        // Tilted, the truth turns with the part and stays on its surface.
        let tilted = Scene::new(&SceneConfig {
            tilt: TiltConfig {
                about_x_deg: 2.0,
                about_y_deg: 1.0,
            },
            ..config
        })
        .expect("tilted");
        let level = &scene.ground_truth()[0];
        let truth = &tilted.ground_truth()[0];
        let back = tilted.to_scene_frame(&truth.peak);
        assert!(
            (back - level.peak).norm() < 1e-9,
            "{back} vs {}",
            level.peak
        );
        let [a, b, c, d] = tilted.reference_plane();
        let height = a * truth.peak.x + b * truth.peak.y + c * truth.peak.z + d;
        assert!(
            (height - 0.5).abs() <= scene.texture_bound() + 1e-9,
            "{height}"
        );
        assert!((c - 2f64.to_radians().cos() * 1f64.to_radians().cos()).abs() < 1e-12);
        // The part's centre stays where it was, at top_z.
        assert!((a * g.centre.x + b * g.centre.y + c * g.top_z + d).abs() < 1e-12);
        assert!(truth.bbox_min.z < truth.peak.z && truth.peak.z < truth.bbox_max.z);
    }

    #[test]
    fn bad_scenes_are_refused() {
        let mut c = SceneConfig {
            part: Some(PartConfig::default()),
            ..SceneConfig::default()
        };
        if let Some(p) = c.part.as_mut() {
            p.layer_thickness = f64::NAN;
        }
        assert!(
            Scene::new(&c)
                .expect_err("NaN")
                .to_string()
                .contains("part.layer_thickness")
        );
        let c = SceneConfig {
            part: Some(PartConfig {
                center_x: 60.0,
                ..PartConfig::default()
            }),
            ..SceneConfig::default()
        };
        assert!(
            Scene::new(&c)
                .expect_err("off the plate")
                .to_string()
                .contains("beyond the substrate")
        );
        let c = SceneConfig {
            part: Some(PartConfig {
                shape: PartShape::Cylinder,
                length: Some(3.0),
                ..PartConfig::default()
            }),
            ..SceneConfig::default()
        };
        assert!(
            Scene::new(&c)
                .expect_err("cylinder length")
                .to_string()
                .contains("no length")
        );
        let c = SceneConfig {
            defects: vec![DefectConfig::Pit {
                u: 0.0,
                v: 0.0,
                length: 3.0,
                width: 3.0,
                angle_deg: 0.0,
                depth: 0.5,
            }],
            ..SceneConfig::default()
        };
        assert!(Scene::new(&c).is_err(), "a defect without a part");
    }
}
