//! Labelled analysis windows: the training and evaluation data of the classifier.
//!
//! A window is what the pipeline's analysis stage gets: the points of about 1–2 s of
//! scanning at the print speed, ray-cast with the [`LineScanner`] over the top of a random
//! part and transformed into the workpiece frame, substrate, texture and nuisances in view.
//! Profiles are kept at a decimated rate (125 of the sensor's up to 2000 per second by
//! default, or a spacing drawn per window), and a window holds at most
//! [`Ranges::max_points`] points.
//!
//! Window `i` of a dataset is drawn from its own ChaCha8 stream `i` of the seed, so a window
//! depends only on `(seed, i, params)`: two runs give byte-identical files. Classes cycle
//! none, bulge, dent, wavy; the kinds of each class cycle too, in the order of the ranges'
//! `bulge_kinds`, `dent_kinds`, `wavy_kinds`.
//!
//! # The classes, as a person labelling a real scan would judge them
//!
//! The reference is the plane of the nominal top of the layer (fitted to the top; tilted if
//! the part is), and the thresholds are ±t/2, half the layer thickness (paper, section 2.4).
//! One judges the top of the part only, away from its border's own shape:
//! - **none (0)**: no region of the top lies beyond ±t/2, except the part's own roll-off
//!   along its border (the last track's rounded shoulder, whatever its width or depth).
//!   Track scallops, roughness, sensor noise, isolated outliers, reflection streaks, mixed
//!   pixels at the top edge, missing points and shadows are not defects.
//! - **bulge (1)**: one or more regions stand above +t/2 (extra material), and none sinks
//!   below -t/2: a blob, a flat-topped blob (a plateau, as a puddle or a lump of fused
//!   powder leaves), a ridge along a track.
//! - **dent (2)**: one or more regions sink below -t/2 (missing material), and none stands
//!   above +t/2: a pit, an under-filled trench along a track, a collapsed stretch of the top
//!   edge (deeper or wider than the roll-off, over a few mm of the border).
//! - **wavy (3)**: the same layer has both: regions above +t/2 and regions below -t/2, as
//!   ripples across or along the tracks, or a bulge beside a dent or trench (material pushed
//!   aside).
//!
//! Labels are unambiguous by construction: the defect-free texture of a top (scallops plus
//! roughness, away from the roll-off band) stays within `texture_fraction` (at most 0.65) of
//! t/2, noise aside; every defect peaks beyond t/2 (from `peak_layers`; `broad` starts at
//! 0.6 t); a bulge or dent window holds defects of its one class, a wavy window one defect
//! of both signs; and a window is kept only if every defect shows at least
//! [`Ranges::min_visible_points`] points beyond ±t/2 (a wavy one: half as many of each sign).
//!
//! # What a window varies (see [`Ranges`] for the ranges of each preset)
//!
//! - The part: block (any aspect ratio, square or rounded corners up to half its width),
//!   thin wall (rounded ends too), cylinder, ring (built in circular tracks); its yaw, its
//!   position, its height (layers x t), its track pitch.
//! - Scan geometry: speed; profile spacing along the travel; the sensor's standoff, trail,
//!   height in the measuring range and mount tilt; the tool's yaw; scanning along the tracks,
//!   across them, or round a circle on cylinders and rings (radial lines: a fan); the tool's
//!   yaw swinging during the window (a fan of non-parallel lines); either direction of travel
//!   (serpentine passes, or clockwise or not round a circle) and of the line (the sensor
//!   mounted the other way round); the part and substrate tilted in the workpiece frame
//!   (its reference plane is in the label).
//! - Sensor effects: depth noise, outliers, reflection streaks, mixed pixels at step edges,
//!   runs of missing points within profiles and of missing profiles, shadows behind steps
//!   (the ray caster's occlusion).
//! - The top: roll-off width and depth (narrow ones shallow), scallops, roughness.
//! - Defects: kind, peak, size (an area from a few mm² to a large share of the window, or
//!   the first generator's diameters), aspect ratio, orientation, position; sometimes a
//!   second defect of the same kind.
//!
//! # Group tags
//!
//! Every label carries tags for evaluation by group (leave one group out): `part` (block,
//! wall, cylinder, ring), `defect_shape` (the kind of its defects, or `none`), and
//! `nuisance_tags`, from [`NUISANCE_TAGS`] by the thresholds given there.
//!
//! Files in the output directory: `window_NNNNN.pcd` (binary PCD, x y z f32, workpiece frame),
//! `labels.jsonl` (one [`WindowLabel`] per line, in window order) and `dataset.json`
//! ([`DatasetInfo`]: the generator parameters and ranges).

mod draw;
mod ranges;

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use layerguard_cloud::PointCloud;
use layerguard_cloud::pcd::{self, Encoding};
use layerguard_wire::msg::DefectClass;

use crate::config::{
    NuisanceConfig, PartConfig, PartShape, SceneConfig, SubstrateConfig, TiltConfig, TopConfig,
};
use crate::defect::{DefectKind, DefectTruth};
use crate::error::SynthError;
use crate::path::{RasterParams, RasterPath, sensor_mount};
use crate::scanner::{LineScanner, LineScannerParams, Profile};
use crate::scene::{PartGeometry, Scene};

use draw::{Travel, border_margin, draw_defect, point_on_top};
pub use ranges::{Preset, Range, Ranges, RangesChoice};

/// Fewest points a defect must show beyond ±t/2 for its window to be kept, in the presets
/// ([`Ranges::min_visible_points`]).
pub const MIN_VISIBLE_POINTS: usize = 100;

/// Scenes tried per window before giving up (a draw fails when a defect does not fit).
const ATTEMPTS: usize = 64;

/// Depth of the sensor's mid range, mm: the sensor is mounted so that the nominal top is at
/// this depth, plus the window's height offset.
const MID_RANGE: f64 = 95.0;

/// The nuisance tags of a window label, and when each is given:
/// - `tilt`: the part and substrate are tilted by 0.5° or more;
/// - `fan`: the lines are not parallel (the tool's yaw swings by 1°/s or more, or the scan
///   goes round a circle);
/// - `arc`: the scan goes round a circle about a cylinder's or ring's centre;
/// - `across`: the scan runs across the tracks;
/// - `flipped_line`: the sensor is mounted the other way round (x reversed);
/// - `reverse_travel`: the travel runs along -u (or clockwise round a circle);
/// - `high_noise`: depth noise of 0.015 mm or more;
/// - `outliers`: an outlier fraction of 0.5 % or more;
/// - `gaps`: profiles dropped, or runs of points missing within profiles;
/// - `mixed_pixels`: mixed pixels at step edges;
/// - `streaks`: reflection streak spots on the top;
/// - `narrow_rolloff`: a roll-off band narrower than 0.6 mm;
/// - `no_rolloff`: a roll-off shallower than t/2 (it does not cross the threshold);
/// - `fine_spacing`: profiles closer than 0.05 mm along the travel;
/// - `rounded_corners`: a block or wall with corners rounded by 0.5 mm or more.
pub const NUISANCE_TAGS: [&str; 15] = [
    "tilt",
    "fan",
    "arc",
    "across",
    "flipped_line",
    "reverse_travel",
    "high_noise",
    "outliers",
    "gaps",
    "mixed_pixels",
    "streaks",
    "narrow_rolloff",
    "no_rolloff",
    "fine_spacing",
    "rounded_corners",
];

/// Parameters of a dataset. Validate with [`DatasetParams::check`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetParams {
    /// Number of windows, in [1, 1 000 000].
    pub n: usize,
    /// Seed of everything.
    pub seed: u64,
    /// The ranges the windows are drawn from: a preset's name or a whole set. Default
    /// `standard` (`layerguard dataset` defaults to `broad`).
    #[serde(default)]
    pub ranges: RangesChoice,
    /// Points per profile: 160 to 1280 in steps of 160. Default 640.
    pub points_per_profile: u32,
    /// Profiles kept per second of scanning when the ranges draw no profile spacing, in
    /// [10, 2000]. Default 125 (0.2 mm apart at 25 mm/s).
    pub profile_rate: f64,
}

impl DatasetParams {
    /// `n` windows from `seed`, standard ranges, the default resolution.
    pub fn new(n: usize, seed: u64) -> Self {
        Self {
            n,
            seed,
            ranges: RangesChoice::default(),
            points_per_profile: 640,
            profile_rate: 125.0,
        }
    }

    /// Sets the wide ranges (`true`) or the standard ones.
    pub fn wide(self, wide: bool) -> Self {
        self.ranges(RangesChoice::Preset(if wide {
            Preset::Wide
        } else {
            Preset::Standard
        }))
    }

    /// Sets the ranges.
    pub fn ranges(mut self, ranges: RangesChoice) -> Self {
        self.ranges = ranges;
        self
    }

    /// Checks the parameters; the scanner the windows use.
    pub fn check(&self) -> Result<LineScanner, SynthError> {
        if !(1..=1_000_000).contains(&self.n) {
            return Err(SynthError::invalid(
                "n",
                format!("{} is outside [1, 1000000]", self.n),
            ));
        }
        crate::error::check_range("profile_rate", self.profile_rate, 10.0, 2000.0)?;
        self.ranges.ranges().check()?;
        LineScannerParams::default()
            .points(self.points_per_profile)
            .check()
    }

    /// The ranges the windows are drawn from.
    pub fn resolved_ranges(&self) -> Ranges {
        self.ranges.ranges()
    }
}

/// One defect region of a window's label.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegionLabel {
    /// `bulge`, `dent` or `wavy`.
    pub class: String,
    /// Its ground truth (kind, centre, peak, extent, bounding box, deviations).
    #[serde(flatten)]
    pub truth: DefectTruth,
    /// Points of the window over it that lie beyond ±t/2 of the defect-free top.
    pub visible_points: usize,
    /// Of those, the ones above +t/2 (0 in labels written before it existed).
    #[serde(default)]
    pub visible_above: usize,
    /// Of those, the ones below -t/2 (0 in labels written before it existed).
    #[serde(default)]
    pub visible_below: usize,
}

/// How a window was scanned. (Fields after `mount` are 0, false or empty in labels written
/// before they existed.)
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScanLabel {
    /// Start on the raster path, s (0 on a circle: its poses are the window's own).
    pub start_s: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// TCP speed, mm/s (on a circle: of the line's centre).
    pub speed: f64,
    /// Profiles kept per second.
    pub profile_rate: f64,
    /// Profiles in the window (dropped ones included).
    pub profiles: usize,
    /// The sensor mount `T_S^T` used.
    pub mount: Isometry3<f64>,
    /// `raster` or `arc`.
    #[serde(default)]
    pub path: String,
    /// Distance between profiles along the travel at the line's centre, mm.
    #[serde(default)]
    pub profile_spacing: f64,
    /// The raster runs across the tracks.
    #[serde(default)]
    pub across: bool,
    /// The sensor is mounted the other way round (its x reversed).
    #[serde(default)]
    pub flipped: bool,
    /// The travel runs along -u of the part (or clockwise round the circle).
    #[serde(default)]
    pub reverse: bool,
    /// Rate of the tool's yaw swing, degrees per second (0: none).
    #[serde(default)]
    pub yaw_rate_deg_s: f64,
    /// Radius of the circle the line's centre follows, mm (0 for a raster).
    #[serde(default)]
    pub arc_radius: f64,
    /// Profiles dropped (missing from the cloud).
    #[serde(default)]
    pub dropped_profiles: usize,
}

/// The nuisances of a window's scene. (Fields after `streaks` are 0 in labels written
/// before they existed.)
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NuisanceLabel {
    /// Largest |deviation| of the defect-free texture away from the roll-off band, mm.
    pub texture_bound: f64,
    /// Roll-off band width and depth at the border, mm.
    pub rolloff_width: f64,
    /// See `rolloff_width`.
    pub rolloff_depth: f64,
    /// Depth noise, mm.
    pub noise_sigma: f64,
    /// Outlier fraction.
    pub outlier_fraction: f64,
    /// Streak spots on the top.
    pub streaks: u32,
    /// Tilt of the part and substrate about workpiece x, then y, degrees.
    #[serde(default)]
    pub tilt_about_x_deg: f64,
    /// See `tilt_about_x_deg`.
    #[serde(default)]
    pub tilt_about_y_deg: f64,
    /// Probability of a mixed pixel beside a step edge.
    #[serde(default)]
    pub mixed_pixels: f64,
    /// Probability of a run of missing points per profile, and the longest run.
    #[serde(default)]
    pub dropout_probability: f64,
    /// See `dropout_probability`.
    #[serde(default)]
    pub dropout_length: u32,
}

/// One line of `labels.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WindowLabel {
    /// The PCD file, relative to the dataset directory.
    pub file: String,
    /// The paper's label, 0–3.
    pub label: u8,
    /// `none`, `bulge`, `dent` or `wavy`.
    pub class: String,
    /// Layer thickness t, mm (the ±t/2 thresholds are relative to it).
    pub layer_thickness: f64,
    /// Layers built.
    pub layers: u32,
    /// Nominal height of the top at the part's centre, mm: the reference plane is z =
    /// `top_z` unless the part is tilted (then see `reference_plane`).
    pub top_z: f64,
    /// Group tag: `block`, `wall`, `cylinder` or `ring`.
    pub part: String,
    /// The part's geometry (in the scene frame: the workpiece frame unless tilted; the
    /// centre's x and y are the same in both).
    pub geometry: PartGeometry,
    /// Points in the PCD file.
    pub points: usize,
    /// Defect regions (empty for `none`).
    pub defects: Vec<RegionLabel>,
    /// How it was scanned.
    pub scan: ScanLabel,
    /// Its nuisances.
    pub nuisances: NuisanceLabel,
    /// The reference plane (the nominal top) in the workpiece frame, `[a, b, c, d]` with
    /// `a x + b y + c z + d = 0` and `(a, b, c)` the upward unit normal; through `(centre,
    /// top_z)`. Absent in labels written before it existed (then `[0, 0, 1, -top_z]`).
    #[serde(default)]
    pub reference_plane: Option<[f64; 4]>,
    /// Group tag: the kind of its defects (`blob`, `flat_blob`, `ridge`, `pit`, `trench`,
    /// `collapsed_edge`, `ripple`, `mixed`) or `none`; empty in labels written before it
    /// existed.
    #[serde(default)]
    pub defect_shape: String,
    /// Group tags: its nuisances, from [`NUISANCE_TAGS`], in that order.
    #[serde(default)]
    pub nuisance_tags: Vec<String>,
}

/// One generated window.
#[derive(Clone, Debug, PartialEq)]
pub struct Window {
    /// Raw points, workpiece frame, in acquisition order.
    pub cloud: PointCloud,
    /// Its label.
    pub label: WindowLabel,
    /// The scene it was scanned from.
    pub scene: SceneConfig,
}

/// `dataset.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    /// `layerguard-synth <version>`.
    pub generator: String,
    /// The parameters it was generated with.
    pub params: DatasetParams,
    /// The scanner (a scanCONTROL 2950-50 at `points_per_profile`; each window draws its own
    /// `noise_sigma`, given in its label).
    pub scanner: LineScannerParams,
    /// The ranges drawn from.
    pub ranges: Ranges,
    /// Class names by label.
    pub classes: Vec<String>,
    /// Windows per label.
    pub windows_per_class: [usize; 4],
    /// Points in all windows.
    pub points: usize,
    /// Windows per group tag: `part=ring`, `defect=mixed`, `tag=fan`, ...
    #[serde(default)]
    pub windows_per_group: BTreeMap<String, usize>,
}

const CLASSES: [DefectClass; 4] = [
    DefectClass::None,
    DefectClass::Bulge,
    DefectClass::Dent,
    DefectClass::Wavy,
];

/// Writes `params.n` windows, `labels.jsonl` and `dataset.json` into `dir` (created if
/// missing; files of the same names are overwritten). `progress` is called after each window
/// with the number written.
pub fn write_dataset(
    dir: &Path,
    params: &DatasetParams,
    mut progress: impl FnMut(usize),
) -> Result<DatasetInfo, SynthError> {
    let scanner = params.check()?;
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| SynthError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let labels_path = dir.join("labels.jsonl");
    let mut labels =
        std::io::BufWriter::new(std::fs::File::create(&labels_path).map_err(io(&labels_path))?);
    let mut per_class = [0usize; 4];
    let mut per_group = BTreeMap::new();
    let mut points = 0;
    for i in 0..params.n {
        let window = generate_window(params, &scanner, i)?;
        let path = dir.join(&window.label.file);
        pcd::write(&path, &window.cloud, Encoding::Binary)
            .map_err(|source| SynthError::Pcd { path, source })?;
        serde_json::to_writer(&mut labels, &window.label)?;
        labels.write_all(b"\n").map_err(io(&labels_path))?;
        let l = &window.label;
        per_class[usize::from(l.label)] += 1;
        for group in std::iter::once(format!("part={}", l.part))
            .chain(std::iter::once(format!("defect={}", l.defect_shape)))
            .chain(l.nuisance_tags.iter().map(|t| format!("tag={t}")))
        {
            *per_group.entry(group).or_insert(0) += 1;
        }
        points += l.points;
        progress(i + 1);
    }
    labels.flush().map_err(io(&labels_path))?;
    let info = DatasetInfo {
        generator: format!("layerguard-synth {}", env!("CARGO_PKG_VERSION")),
        params: params.clone(),
        scanner: scanner.params().clone(),
        ranges: params.resolved_ranges(),
        classes: CLASSES.iter().map(|c| c.name().to_owned()).collect(),
        windows_per_class: per_class,
        points,
        windows_per_group: per_group,
    };
    let info_path = dir.join("dataset.json");
    let mut text = serde_json::to_string_pretty(&info)?;
    text.push('\n');
    std::fs::write(&info_path, text).map_err(io(&info_path))?;
    Ok(info)
}

/// The class of window `index`: none, bulge, dent, wavy in turn.
pub fn class_of(index: usize) -> DefectClass {
    CLASSES[index % 4]
}

/// Window `index` of the dataset `params` (scanned with `scanner`, from
/// [`DatasetParams::check`]).
pub fn generate_window(
    params: &DatasetParams,
    scanner: &LineScanner,
    index: usize,
) -> Result<Window, SynthError> {
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    rng.set_stream(index as u64);
    let ranges = params.resolved_ranges();
    let class = class_of(index);
    let round = index / 4;
    let cycle = |kinds: &[DefectKind]| kinds.get(round % kinds.len().max(1)).copied();
    let primary = match class {
        DefectClass::None => None,
        DefectClass::Bulge => cycle(&ranges.bulge_kinds),
        DefectClass::Dent => cycle(&ranges.dent_kinds),
        DefectClass::Wavy => cycle(&ranges.wavy_kinds),
    };
    for _ in 0..ATTEMPTS {
        if let Some(window) = attempt(params, scanner, &ranges, index, class, primary, &mut rng)? {
            return Ok(window);
        }
    }
    Err(SynthError::invalid(
        format!("window {index}"),
        format!("no scene in {ATTEMPTS} draws showed its defects; the ranges are too tight"),
    ))
}

pub(crate) fn uniform(rng: &mut ChaCha8Rng, [lo, hi]: Range) -> f64 {
    if hi > lo { rng.gen_range(lo..=hi) } else { lo }
}

/// Log-uniform in `[lo, hi]` (both positive).
pub(crate) fn log_uniform(rng: &mut ChaCha8Rng, [lo, hi]: Range) -> f64 {
    if hi > lo {
        (lo.ln() + rng.gen_range(0.0..=1.0) * (hi.ln() - lo.ln())).exp()
    } else {
        lo
    }
}

/// True with probability `p`; draws nothing when `p` is 0.
pub(crate) fn chance(rng: &mut ChaCha8Rng, p: f64) -> bool {
    p > 0.0 && rng.gen_bool(p.min(1.0))
}

fn count(rng: &mut ChaCha8Rng, [lo, hi]: [u32; 2]) -> u32 {
    rng.gen_range(lo..=hi.max(lo))
}

/// The part, turned a quarter: its v axis becomes u, so a raster over it runs across the
/// tracks. Part coordinates `(u, v)` are `(v, -u)` in it.
fn turned(g: &PartGeometry) -> PartGeometry {
    PartGeometry {
        yaw: g.yaw + std::f64::consts::FRAC_PI_2,
        length: g.width,
        width: g.length,
        ..*g
    }
}

/// Where the sensor's optical axis meets the nominal top, in the tool frame, for a tool
/// `standoff` above it (tool z points down).
fn line_centre_in_tool(mount: &Isometry3<f64>, standoff: f64) -> Option<(f64, f64)> {
    let o = mount.translation.vector;
    let a = mount.rotation * Vector3::z();
    if a.z <= 0.0 {
        return None;
    }
    let lambda = (standoff - o.z) / a.z;
    Some((o.x + lambda * a.x, o.y + lambda * a.y))
}

/// How a window's sensor poses are made.
enum Trajectory {
    /// Along a raster path from `start`, the tool's yaw swinging at `yaw_rate` (rad/s) about
    /// its value at `t_focus`.
    Raster {
        path: RasterPath,
        start: f64,
        t_focus: f64,
        yaw_rate: f64,
    },
    /// The line's centre round a circle of `radius` about the part's centre, at angle
    /// `phi_focus` (part frame) at `t_focus` and turning at `omega` (rad/s).
    Arc {
        radius: f64,
        phi_focus: f64,
        t_focus: f64,
        omega: f64,
    },
}

/// One draw of a window's scene and scan; `None` if a defect did not fit or did not show.
fn attempt(
    params: &DatasetParams,
    scanner: &LineScanner,
    ranges: &Ranges,
    index: usize,
    class: DefectClass,
    primary: Option<DefectKind>,
    rng: &mut ChaCha8Rng,
) -> Result<Option<Window>, SynthError> {
    // The part.
    let t = uniform(rng, ranges.layer_thickness);
    let layers = match ranges.part_height {
        Some(h) => ((uniform(rng, h) / t).round() as u32).max(1),
        None => rng.gen_range(ranges.layers[0]..=ranges.layers[1]),
    };
    let shape = {
        let w = ranges.shape_weights;
        let mut x = rng.gen_range(0.0..w.iter().sum::<f64>());
        let mut shape = PartShape::Block;
        for (s, weight) in [
            PartShape::Block,
            PartShape::Wall,
            PartShape::Cylinder,
            PartShape::Ring,
        ]
        .into_iter()
        .zip(w)
        {
            if x < weight {
                shape = s;
                break;
            }
            x -= weight;
        }
        shape
    };
    let mut part = PartConfig {
        shape,
        layers,
        layer_thickness: t,
        ..PartConfig::default()
    };
    // Half the narrowest size of the top.
    let half_thin = match shape {
        PartShape::Block | PartShape::Wall => {
            let (l, w) = if shape == PartShape::Block {
                (
                    uniform(rng, ranges.block_length),
                    uniform(rng, ranges.block_width),
                )
            } else {
                (
                    uniform(rng, ranges.wall_length),
                    uniform(rng, ranges.wall_width),
                )
            };
            (part.length, part.width) = (Some(l), Some(w));
            if chance(rng, ranges.rounded_corners) {
                part.corner_radius = Some(uniform(rng, ranges.corner_share) * l.min(w) / 2.0);
            }
            l.min(w) / 2.0
        }
        PartShape::Cylinder => {
            let r = uniform(rng, ranges.cylinder_radius);
            part.radius = Some(r);
            r
        }
        PartShape::Ring => {
            let r = uniform(rng, ranges.ring_radius);
            let wall = uniform(rng, ranges.ring_wall).min(r - 1.5);
            if wall < 1.0 {
                return Ok(None);
            }
            (part.radius, part.inner_radius) = (Some(r), Some(r - wall));
            wall / 2.0
        }
    };
    part.center_x = uniform(rng, [-10.0, 10.0]);
    part.center_y = uniform(rng, [-10.0, 10.0]);
    part.yaw_deg = rng.gen_range(0.0..360.0);
    part.track_pitch = uniform(rng, ranges.track_pitch);

    // Texture: scallops and roughness share a budget of a fraction of t/2.
    let budget = uniform(rng, ranges.texture_fraction) * t / 2.0;
    let scallop_share = uniform(rng, [0.3, 0.7]);
    // The middle of a thin top keeps its height; narrow roll-offs are shallow.
    let rolloff_width = uniform(rng, ranges.rolloff_width).min(0.8 * half_thin);
    let rolloff_depth = (t * uniform(rng, ranges.rolloff_layers))
        .min(ranges.rolloff_max_slope * rolloff_width / 2.0);
    let top = TopConfig {
        scallop_height: 1.5 * scallop_share * budget,
        roughness: (1.0 - scallop_share) * budget,
        roughness_cell: uniform(rng, [0.4, 0.8]),
        rolloff_width,
        rolloff_depth,
    };
    let nuisances = NuisanceConfig {
        outlier_fraction: uniform(rng, ranges.outlier_fraction),
        streaks: count(rng, ranges.streaks),
        streak_length: uniform(rng, [1.0, 3.0]),
        streak_width: uniform(rng, [0.3, 0.6]),
        streak_probability: uniform(rng, [0.3, 0.7]),
        streak_offset: uniform(rng, [1.0, 5.0]),
        mixed_pixels: if chance(rng, ranges.mixed_pixel_chance) {
            uniform(rng, ranges.mixed_pixels)
        } else {
            0.0
        },
        dropout_probability: if chance(rng, ranges.dropout_chance) {
            uniform(rng, ranges.dropout_probability)
        } else {
            0.0
        },
        dropout_length: count(rng, ranges.dropout_length),
    };
    let (tilt, tilt_deg) = if ranges.tilt_deg[1] > 0.0 {
        let magnitude = uniform(rng, ranges.tilt_deg);
        let direction = rng.gen_range(0.0..std::f64::consts::TAU);
        (
            TiltConfig {
                about_x_deg: magnitude * direction.cos(),
                about_y_deg: magnitude * direction.sin(),
            },
            magnitude,
        )
    } else {
        (TiltConfig::default(), 0.0)
    };

    // The scan.
    let noise_sigma = uniform(rng, ranges.noise_sigma);
    let speed = uniform(rng, ranges.speed);
    let standoff = uniform(rng, ranges.standoff);
    let trail = uniform(rng, ranges.trail);
    let height = f64::from(layers) * t;
    // The substrate must stay in view: inside the measuring range with 3 mm to spare (and
    // what a tilt lifts it by over the view).
    let room =
        scanner.params().z_far - 3.0 - MID_RANGE - height - 40.0 * tilt_deg.to_radians().tan();
    let height_offset = if ranges.part_height.is_some() {
        let hi = ranges.height_offset[1].min(room);
        if hi < ranges.height_offset[0] {
            return Ok(None);
        }
        uniform(rng, [ranges.height_offset[0], hi])
    } else {
        let offset = uniform(rng, ranges.height_offset);
        if offset > room {
            return Ok(None);
        }
        offset
    };
    let flipped = chance(rng, ranges.flip_chance);
    let mut mount = sensor_mount(trail, MID_RANGE - standoff + height_offset)
        * Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_euler_angles(
                uniform(rng, ranges.mount_tilt_deg).to_radians(),
                uniform(rng, ranges.mount_tilt_deg).to_radians(),
                0.0,
            ),
        );
    if flipped {
        mount *= UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
    }
    let path_params = RasterParams {
        pitch: None,
        speed,
        standoff,
        overrun: trail + 15.0,
        tool_yaw_deg: uniform(rng, ranges.tool_yaw_deg),
    };
    let (rate, spacing) = match ranges.profile_spacing {
        Some(range) => {
            let rate = (speed / log_uniform(rng, range)).clamp(10.0, 2000.0);
            (rate, speed / rate)
        }
        None => (params.profile_rate, speed / params.profile_rate),
    };
    let points_per_profile = scanner.points() as f64;
    let duration =
        uniform(rng, ranges.window_s).min(ranges.max_points as f64 / (rate * points_per_profile));
    let round_part = matches!(shape, PartShape::Cylinder | PartShape::Ring);
    let mut arc = round_part && chance(rng, ranges.arc_chance);
    let across = !round_part && chance(rng, ranges.across_chance);
    let fan_rate = if !arc && chance(rng, ranges.fan_chance) {
        uniform(rng, ranges.fan_rate_deg_s)
    } else {
        0.0
    };
    let travel = if arc {
        Travel::Arc
    } else if across {
        Travel::AlongV
    } else {
        Travel::AlongU
    };

    let mut config = SceneConfig {
        seed: rng.r#gen(),
        substrate: SubstrateConfig::default(),
        part: Some(part),
        top,
        nuisances,
        tilt,
        defects: Vec::new(),
        scanner: scanner.params().clone().noise_sigma(noise_sigma),
        path: path_params,
    };
    let Ok(plain) = Scene::new(&config) else {
        return Ok(None);
    };
    let Some(&g) = plain.part() else {
        return Ok(None);
    };

    // Defects: the primary kind, and sometimes a second of the same kind elsewhere.
    let coverage = speed * duration;
    if let Some(kind) = primary {
        let Some(d) = draw_defect(rng, ranges, &g, &config.top, kind, travel, coverage) else {
            return Ok(None);
        };
        config.defects.push(d);
        if class != DefectClass::Wavy
            && chance(rng, ranges.second_defect)
            && let Some(d) = draw_defect(rng, ranges, &g, &config.top, kind, travel, coverage)
        {
            config.defects.push(d);
        }
    }
    let scene = match Scene::new(&config) {
        Ok(scene) => scene,
        Err(_) if config.defects.len() == 2 => {
            config.defects.pop();
            match Scene::new(&config) {
                Ok(scene) => scene,
                Err(_) => return Ok(None),
            }
        }
        Err(_) => return Ok(None),
    };
    let mut scene = scene;
    if scene
        .part
        .as_ref()
        .is_some_and(|p| match p.defects.as_slice() {
            // With 1 mm of clearance, in part coordinates.
            [a, b] => {
                a.umin - 1.0 <= b.umax
                    && b.umin - 1.0 <= a.umax
                    && a.vmin - 1.0 <= b.vmax
                    && b.vmin - 1.0 <= a.vmax
            }
            _ => false,
        })
    {
        config.defects.pop();
        let Ok(single) = Scene::new(&config) else {
            return Ok(None);
        };
        scene = single;
    }
    let Some(compiled) = scene.part.as_ref() else {
        return Ok(None);
    };
    let fp = g.footprint();

    // Before scanning: will every defect show enough points beyond ±t/2?
    let line_pitch = scanner.width_at(MID_RANGE + height_offset) / points_per_profile;
    let density = 1.0 / (line_pitch * spacing);
    let need = ranges.min_visible_points as f64;
    for d in &compiled.defects {
        let (above, below) = area_beyond(d, &fp, t / 2.0);
        let (above, below) = (above * density, below * density);
        let shows = if d.kind.class() == DefectClass::Wavy {
            above >= need / 2.0 && below >= need / 2.0
        } else {
            above + below >= need
        };
        if !shows {
            return Ok(None);
        }
    }

    // Where the window looks: the first defect, or anywhere on the top.
    let focus = match compiled.defects.first() {
        Some(d) => match travel {
            Travel::AlongU => (0.5 * (d.umin + d.umax), d.centre.1, 0.5 * (d.umax - d.umin)),
            Travel::AlongV => (d.centre.0, 0.5 * (d.vmin + d.vmax), 0.5 * (d.vmax - d.vmin)),
            Travel::Arc => (d.centre.0, d.centre.1, 0.5 * travel.extent(d)),
        },
        None => match point_on_top(rng, &fp, border_margin(&g, config.top.rolloff_width)) {
            Some((u, v)) => (u, v, 0.0),
            None => (0.0, 0.0, 0.0),
        },
    };
    let swept = speed * duration;
    let min_share = (focus.2 + 1.0) / swept;
    if min_share > 0.5 {
        return Ok(None);
    }
    let arc_radius = if arc {
        let r_out = g.length / 2.0;
        let radius = (focus.0.hypot(focus.1) + uniform(rng, [-3.0, 3.0]))
            .clamp(4.0_f64.min(r_out), r_out + 2.0);
        // Once round at most.
        if swept > 0.9 * std::f64::consts::TAU * radius {
            arc = false;
        }
        radius
    } else {
        0.0
    };
    let Some((hx, hy)) = line_centre_in_tool(&mount, standoff) else {
        return Ok(None);
    };
    let reverse;
    let trajectory = if arc {
        let dir = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
        reverse = dir < 0.0;
        let share = uniform(
            rng,
            [min_share.clamp(0.3, 0.5), (1.0 - min_share).clamp(0.5, 0.7)],
        );
        let phi_focus = if focus.0.hypot(focus.1) > 1e-6 {
            focus.1.atan2(focus.0)
        } else {
            rng.gen_range(0.0..std::f64::consts::TAU)
        };
        Trajectory::Arc {
            radius: arc_radius,
            phi_focus,
            t_focus: share * duration,
            omega: dir * speed / arc_radius,
        }
    } else {
        let scan_g = if across { turned(&g) } else { g };
        let f = if across {
            (focus.1, -focus.0, focus.2)
        } else {
            focus
        };
        let Ok(path) = RasterPath::over_top(&scan_g, &config.path) else {
            return Ok(None);
        };
        let Some((start, t_focus, backwards)) =
            window_start(rng, &scene, &scan_g, &path, &mount, f, duration)
        else {
            return Ok(None);
        };
        reverse = backwards;
        Trajectory::Raster {
            path,
            start,
            t_focus,
            yaw_rate: fan_rate.to_radians(),
        }
    };
    let sensor_at = |t: f64| -> Isometry3<f64> {
        match &trajectory {
            Trajectory::Raster {
                path,
                t_focus,
                yaw_rate,
                ..
            } => {
                let tool = path.pose_at(t);
                if *yaw_rate == 0.0 {
                    tool * mount
                } else {
                    tool * UnitQuaternion::from_axis_angle(
                        &Vector3::z_axis(),
                        yaw_rate * (t - t_focus),
                    ) * mount
                }
            }
            Trajectory::Arc {
                radius,
                phi_focus,
                t_focus,
                omega,
            } => {
                let phi = g.yaw + phi_focus + omega * (t - t_focus);
                let (s, c) = phi.sin_cos();
                let target = (g.centre.x + radius * c, g.centre.y + radius * s);
                // The tool's x follows the travel, turned by its yaw.
                let psi = phi
                    + omega.signum() * std::f64::consts::FRAC_PI_2
                    + config.path.tool_yaw_deg.to_radians();
                let (sp, cp) = psi.sin_cos();
                // Tool axes in the workpiece: x = (cos ψ, sin ψ), y = -(−sin ψ, cos ψ).
                let offset = (cp * hx + sp * hy, sp * hx - cp * hy);
                let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), psi)
                    * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
                Isometry3::from_parts(
                    Translation3::new(target.0 - offset.0, target.1 - offset.1, g.top_z + standoff),
                    rotation,
                ) * mount
            }
        }
    };
    let start = match &trajectory {
        Trajectory::Raster { start, .. } => *start,
        Trajectory::Arc { .. } => 0.0,
    };

    // Missing profiles.
    let profiles = (duration * rate).floor() as usize;
    let mut dropped = vec![false; profiles];
    if profiles > 0 && chance(rng, ranges.gap_chance) {
        for _ in 0..count(rng, ranges.gap_runs) {
            let len = count(rng, ranges.gap_length) as usize;
            let first = rng.gen_range(0..profiles);
            dropped[first..(first + len).min(profiles)].fill(true);
        }
    }
    let dropped_profiles = dropped.iter().filter(|&&d| d).count();

    // Scan at the decimated profile rate.
    let window_scanner = config.scanner.check()?;
    let mut profile = Profile::default();
    let mut points = Vec::with_capacity(profiles * scanner.points());
    for (j, &drop) in dropped.iter().enumerate() {
        if drop {
            continue;
        }
        let sensor = sensor_at(start + j as f64 / rate);
        window_scanner.scan_into(&scene, &sensor, rng, &mut profile);
        points.extend(
            profile
                .transformed(&sensor)
                .map(|p| Point3::new(p.x as f32, p.y as f32, p.z as f32)),
        );
    }

    // Every defect must show beyond ±t/2.
    let threshold = t / 2.0;
    let mut defects = Vec::with_capacity(scene.ground_truth().len());
    if !compiled.defects.is_empty() {
        let local: Vec<(f64, f64)> = points
            .iter()
            .map(|p| {
                let q = scene.to_scene_frame(&Point3::new(
                    f64::from(p.x),
                    f64::from(p.y),
                    f64::from(p.z),
                ));
                compiled.to_local(q.x, q.y)
            })
            .collect();
        for (d, truth) in compiled.defects.iter().zip(scene.ground_truth()) {
            let (mut above, mut below) = (0, 0);
            for &(u, v) in &local {
                let dev = d.eval(u, v);
                above += usize::from(dev > threshold);
                below += usize::from(dev < -threshold);
            }
            let min = ranges.min_visible_points;
            let shows = if d.kind.class() == DefectClass::Wavy {
                2 * above >= min && 2 * below >= min
            } else {
                above + below >= min
            };
            if !shows {
                return Ok(None);
            }
            defects.push(RegionLabel {
                class: truth.kind.class().name().to_owned(),
                truth: truth.clone(),
                visible_points: above + below,
                visible_above: above,
                visible_below: below,
            });
        }
    }

    let yaw_rate_deg_s = if arc { 0.0 } else { fan_rate };
    let nuisance_tags: Vec<String> = [
        ("tilt", tilt_deg >= 0.5),
        ("fan", arc || yaw_rate_deg_s.abs() >= 1.0),
        ("arc", arc),
        ("across", across && !arc),
        ("flipped_line", flipped),
        ("reverse_travel", reverse),
        ("high_noise", noise_sigma >= 0.015),
        ("outliers", config.nuisances.outlier_fraction >= 0.005),
        (
            "gaps",
            dropped_profiles > 0 || config.nuisances.dropout_probability > 0.0,
        ),
        ("mixed_pixels", config.nuisances.mixed_pixels > 0.0),
        ("streaks", config.nuisances.streaks > 0),
        ("narrow_rolloff", config.top.rolloff_width < 0.6),
        ("no_rolloff", config.top.rolloff_depth < t / 2.0),
        ("fine_spacing", spacing < 0.05),
        ("rounded_corners", g.corner_radius >= 0.5),
    ]
    .into_iter()
    .filter(|&(_, on)| on)
    .map(|(tag, _)| tag.to_owned())
    .collect();
    let label = WindowLabel {
        file: format!("window_{index:05}.pcd"),
        label: class.label(),
        class: class.name().to_owned(),
        layer_thickness: t,
        layers,
        top_z: g.top_z,
        part: shape.name().to_owned(),
        geometry: g,
        points: points.len(),
        defects,
        scan: ScanLabel {
            start_s: start,
            duration_s: duration,
            speed,
            profile_rate: rate,
            profiles,
            mount,
            path: if arc { "arc" } else { "raster" }.to_owned(),
            profile_spacing: spacing,
            across: across && !arc,
            flipped,
            reverse,
            yaw_rate_deg_s,
            arc_radius: if arc { arc_radius } else { 0.0 },
            dropped_profiles,
        },
        nuisances: NuisanceLabel {
            texture_bound: scene.texture_bound(),
            rolloff_width: config.top.rolloff_width,
            rolloff_depth: config.top.rolloff_depth,
            noise_sigma,
            outlier_fraction: config.nuisances.outlier_fraction,
            streaks: config.nuisances.streaks,
            tilt_about_x_deg: config.tilt.about_x_deg,
            tilt_about_y_deg: config.tilt.about_y_deg,
            mixed_pixels: config.nuisances.mixed_pixels,
            dropout_probability: config.nuisances.dropout_probability,
            dropout_length: config.nuisances.dropout_length,
        },
        reference_plane: Some(scene.reference_plane()),
        defect_shape: primary.map_or("none", DefectKind::name).to_owned(),
        nuisance_tags,
    };
    Ok(Some(Window {
        cloud: PointCloud::new(points),
        label,
        scene: config,
    }))
}

/// Areas (mm²) of a defect's support on the top where it rises above `threshold` and where
/// it sinks below `-threshold`, from a 64 x 64 grid over its box.
fn area_beyond(
    d: &crate::defect::Defect,
    fp: &crate::footprint::Footprint,
    threshold: f64,
) -> (f64, f64) {
    const N: usize = 64;
    let (du, dv) = ((d.umax - d.umin) / N as f64, (d.vmax - d.vmin) / N as f64);
    let (mut above, mut below) = (0usize, 0usize);
    for i in 0..N {
        let u = d.umin + (i as f64 + 0.5) * du;
        for j in 0..N {
            let v = d.vmin + (j as f64 + 0.5) * dv;
            if !fp.contains(u, v) {
                continue;
            }
            let h = d.eval(u, v);
            above += usize::from(h > threshold);
            below += usize::from(h < -threshold);
        }
    }
    (above as f64 * du * dv, below as f64 * du * dv)
}

/// The start of a window of `duration` s that sweeps the laser line over part coordinates
/// `focus = (u, v, half_u)` on a pass near it, the time the line is over the focus, and
/// whether that pass runs along -u; `None` if no pass covers it.
fn window_start(
    rng: &mut ChaCha8Rng,
    scene: &Scene,
    g: &PartGeometry,
    path: &RasterPath,
    mount: &Isometry3<f64>,
    (u, v, half_u): (f64, f64, f64),
    duration: f64,
) -> Option<(f64, f64, bool)> {
    // Where the middle of the line meets the top, relative to the TCP (constant: the tool
    // keeps its orientation along the path).
    let tool = path.pose_at(0.0);
    let sensor = tool * mount;
    let axis = sensor.rotation * Vector3::z();
    if axis.z >= 0.0 {
        return None;
    }
    let depth = (scene.nominal_top_z() - sensor.translation.z) / axis.z;
    let hit = sensor.translation.vector + depth * axis;
    let (hu, hv) = g.to_part(&Point2::new(hit.x, hit.y));
    let (tu, tv) = g.to_part(&Point2::new(tool.translation.x, tool.translation.y));
    let (du, dv) = (hu - tu, hv - tv);
    let passes: Vec<_> = path
        .passes()
        .iter()
        .filter(|p| (p.v + dv - v).abs() <= 10.0)
        .collect();
    let pass = passes.get(rng.gen_range(0..passes.len().max(1)))?;
    // When the line is over the focus on this pass.
    let along = pass.u_end - pass.u_start;
    let f = (u - du - pass.u_start) / along;
    if !(0.0..=1.0).contains(&f) {
        return None;
    }
    let t_focus = pass.start + f * (pass.end - pass.start);
    let swept = path.speed() * duration;
    let min_share = (half_u + 1.0) / swept;
    if min_share > 0.5 {
        return None;
    }
    let share = uniform(
        rng,
        [min_share.clamp(0.3, 0.5), (1.0 - min_share).clamp(0.5, 0.7)],
    );
    let start = (t_focus - share * duration).clamp(0.0, (path.duration() - duration).max(0.0));
    Some((start, t_focus, along < 0.0))
}

#[cfg(test)]
mod tests;
