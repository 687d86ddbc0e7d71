//! Scene description files: TOML, every table optional, every field with a documented
//! default, unknown fields refused.
//!
//! Coordinates: the workpiece frame has z up and its origin at the centre of the substrate's
//! top face. Defects are placed in *part coordinates* `(u, v)`: millimetres from the centre of
//! the part's top, `u` along the deposition tracks, `v` across them; the part's `yaw_deg`
//! turns `u` away from the workpiece x axis.
//!
//! ```toml
//! seed = 7
//! [part]
//! shape = "block"            # block | wall | cylinder | ring
//! length = 40.0              # along the tracks
//! width = 25.0               # across the tracks
//! layers = 40
//! layer_thickness = 0.25
//! [tilt]                     # part and plate tilted in the workpiece frame (default level)
//! about_x_deg = 1.5
//! [[defects]]
//! kind = "blob"              # blob | flat_blob | ridge | pit | trench | collapsed_edge
//!                            # | ripple | mixed
//! u = 5.0
//! v = -3.0
//! length = 4.0
//! width = 3.0
//! height = 0.6
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::SynthError;

/// A whole scene file: the build, its surface texture and defects, the sensor nuisances, and
/// (for the emulators) the scanner and tool path to use on it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// Seed of everything random in the scene (roughness, streak spots). Default 0.
    #[serde(default)]
    pub seed: u64,
    /// The plate the part is built on. Default: 150 x 150 x 10 mm.
    #[serde(default)]
    pub substrate: SubstrateConfig,
    /// The part. Absent: a bare plate (the flat-plate scene).
    #[serde(default)]
    pub part: Option<PartConfig>,
    /// Texture of the defect-free top layer.
    #[serde(default)]
    pub top: TopConfig,
    /// Nuisances of the measurement that are not defects.
    #[serde(default)]
    pub nuisances: NuisanceConfig,
    /// Tilt of the part and its substrate in the workpiece frame (a fixture or calibration
    /// error). Default: none.
    #[serde(default)]
    pub tilt: TiltConfig,
    /// Surface defects on the top layer. Default: none.
    #[serde(default)]
    pub defects: Vec<DefectConfig>,
    /// The laser line profiler (defaults: scanCONTROL 2950-50).
    #[serde(default)]
    pub scanner: LineScannerParams,
    /// The raster tool path over the top (used by the robot emulator and the dataset).
    #[serde(default)]
    pub path: RasterParams,
}

impl SceneConfig {
    /// Parses a scene file's text. Values are range-checked later, by [`crate::Scene::new`].
    pub fn from_toml_str(text: &str) -> Result<Self, SynthError> {
        Ok(toml::from_str(text)?)
    }

    /// Reads and parses a scene file.
    pub fn load(path: &Path) -> Result<Self, SynthError> {
        let text = std::fs::read_to_string(path).map_err(|source| SynthError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text)
    }
}

/// The substrate: a rectangular plate centred on the workpiece origin, top face at z = 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SubstrateConfig {
    /// Size along workpiece x, mm, in [10, 2000]. Default 150.
    pub size_x: f64,
    /// Size along workpiece y, mm, in [10, 2000]. Default 150.
    pub size_y: f64,
    /// Thickness, mm, in [1, 200]. Default 10.
    pub thickness: f64,
}

impl Default for SubstrateConfig {
    fn default() -> Self {
        Self {
            size_x: 150.0,
            size_y: 150.0,
            thickness: 10.0,
        }
    }
}

/// The footprint of a part.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PartShape {
    /// Rectangular block: `length` x `width`.
    Block,
    /// Thin wall: a block one to a few tracks wide (`width` in [1, 12] mm).
    Wall,
    /// Cylinder (a disc) of `radius`.
    Cylinder,
    /// Ring: an annulus of outer `radius` and `inner_radius`, built in circular tracks.
    Ring,
}

impl PartShape {
    /// Lower-case name, as in scene files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Block => "block",
            Self::Wall => "wall",
            Self::Cylinder => "cylinder",
            Self::Ring => "ring",
        }
    }
}

/// A part built layer by layer: height = `layers` x `layer_thickness`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PartConfig {
    /// Footprint. Default `block`.
    pub shape: PartShape,
    /// Block and wall: size along the tracks, mm, in [2, 1000]. Default 40.
    pub length: Option<f64>,
    /// Block and wall: size across the tracks, mm (block [2, 1000], default 25; wall [1, 12],
    /// default 5).
    pub width: Option<f64>,
    /// Cylinder and ring: (outer) radius, mm, in [2, 500]. Default 15.
    pub radius: Option<f64>,
    /// Ring: inner radius, mm, in [1, radius - 1]. Default `radius` - 4.
    pub inner_radius: Option<f64>,
    /// Block and wall: radius of the footprint's corners, mm, in [0, half the smaller side]
    /// (half the width gives a wall round ends). Default 0.
    pub corner_radius: Option<f64>,
    /// Centre of the footprint on the substrate, workpiece x, mm. Default 0.
    pub center_x: f64,
    /// Centre of the footprint on the substrate, workpiece y, mm. Default 0.
    pub center_y: f64,
    /// Direction of the tracks (part u axis) from workpiece x, degrees. Default 0.
    pub yaw_deg: f64,
    /// Number of layers, in [1, 5000]. Default 40.
    pub layers: u32,
    /// Layer thickness, mm, in [0.05, 2]; the paper's process window is 0.2–0.3. Default 0.25.
    pub layer_thickness: f64,
    /// Distance between neighbouring tracks, mm, in [0.5, 10] (about the laser spot,
    /// 2–3 mm in the paper). Default 2.5.
    pub track_pitch: f64,
}

impl Default for PartConfig {
    fn default() -> Self {
        Self {
            shape: PartShape::Block,
            length: None,
            width: None,
            radius: None,
            inner_radius: None,
            corner_radius: None,
            center_x: 0.0,
            center_y: 0.0,
            yaw_deg: 0.0,
            layers: 40,
            layer_thickness: 0.25,
            track_pitch: 2.5,
        }
    }
}

/// Texture of a defect-free top layer; none of it is a defect.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TopConfig {
    /// Peak-to-valley height of the track scallops (one parabolic arc per track), mm, in
    /// [0, 1]. Default 0.03.
    pub scallop_height: f64,
    /// Amplitude of the low-amplitude roughness (bilinear value noise, |r| <= amplitude), mm,
    /// in [0, 0.5]. Default 0.01.
    pub roughness: f64,
    /// Correlation length (grid cell) of the roughness, mm, in [0.1, 10]. Default 0.5.
    pub roughness_cell: f64,
    /// Width of the band along the top's border that rolls off, mm, in [0, 10]. Default 1.
    pub rolloff_width: f64,
    /// How far the top drops at its very border, mm, in [0, 5]. Default 0.2.
    pub rolloff_depth: f64,
}

impl Default for TopConfig {
    fn default() -> Self {
        Self {
            scallop_height: 0.03,
            roughness: 0.01,
            roughness_cell: 0.5,
            rolloff_width: 1.0,
            rolloff_depth: 0.2,
        }
    }
}

/// The tilt of the part and its substrate in the workpiece frame: the scene is built level
/// in its own frame, then turned about workpiece x by `about_x_deg` and then about workpiece
/// y by `about_y_deg`, about the centre of the part's nominal top (the plate's centre for a
/// bare plate), so the part's centre keeps its place and its nominal height.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TiltConfig {
    /// About workpiece x, degrees, in [-10, 10]. Default 0.
    pub about_x_deg: f64,
    /// About workpiece y, degrees, in [-10, 10]. Default 0.
    pub about_y_deg: f64,
}

/// Measurement nuisances of the scene's surface (the sensor's own noise is
/// [`LineScannerParams::noise_sigma`]); shadowing by the triangulation angle is always on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NuisanceConfig {
    /// Fraction of valid points replaced by a spurious depth anywhere in the measuring range,
    /// in [0, 0.5]. Default 0.0005.
    pub outlier_fraction: f64,
    /// Number of reflection-streak spots placed at random on the top (glints whose points are
    /// displaced along the laser ray), in [0, 100]. Default 1.
    pub streaks: u32,
    /// Length of a streak spot across the tracks (along the line), mm, in (0, 50]. Default 2.
    pub streak_length: f64,
    /// Width of a streak spot along the tracks, mm, in (0, 20]. Default 0.4.
    pub streak_width: f64,
    /// Probability that a point inside a streak spot is displaced, in [0, 1]. Default 0.5.
    pub streak_probability: f64,
    /// Displacement of streak points along the ray, mm, in [0, 20] (a spot draws its own
    /// value between half and all of it; three in four lie behind the surface). Default 3.
    pub streak_offset: f64,
    /// Probability, in [0, 1], that a point next to a step edge of its profile (a depth jump
    /// of more than [`MIXED_PIXEL_STEP`] to its neighbour, as at a wall's top edge) is a mixed
    /// pixel: the spot straddled both surfaces, and the depth lies at a random place between
    /// them. Default 0.
    pub mixed_pixels: f64,
    /// Probability, in [0, 1], that a profile loses a run of points (a dark or saturated
    /// stretch of the line). Default 0.
    pub dropout_probability: f64,
    /// Longest such run, points, in [1, 1280] (each run draws its length from 1 to this).
    /// Default 20.
    pub dropout_length: u32,
}

/// Depth jump between neighbouring points of a profile, mm, above which both are next to a
/// step edge and may be mixed pixels (see [`NuisanceConfig::mixed_pixels`]).
pub const MIXED_PIXEL_STEP: f64 = 0.3;

impl Default for NuisanceConfig {
    fn default() -> Self {
        Self {
            outlier_fraction: 0.0005,
            streaks: 1,
            streak_length: 2.0,
            streak_width: 0.4,
            streak_probability: 0.5,
            streak_offset: 3.0,
            mixed_pixels: 0.0,
            dropout_probability: 0.0,
            dropout_length: 20,
        }
    }
}

/// A surface defect on the top layer, in part coordinates (see the module docs). Shapes are
/// smooth bumps with compact support, so a defect's extent and peak are exact; a defect
/// must lie on the top and be no steeper than slope 1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DefectConfig {
    /// Bulge: an elliptical blob of extra material.
    Blob {
        /// Centre along the tracks, mm.
        u: f64,
        /// Centre across the tracks, mm.
        v: f64,
        /// Diameter along its own axis, mm.
        length: f64,
        /// Diameter across its own axis, mm.
        width: f64,
        /// Its axis from the track direction, degrees. Default 0.
        #[serde(default)]
        angle_deg: f64,
        /// Peak height above the defect-free top, mm.
        height: f64,
    },
    /// Bulge: a flat-topped blob, a plateau at `height` with a smooth flank (a puddle of
    /// extra material, a lump of fused powder).
    FlatBlob {
        /// Centre along the tracks, mm.
        u: f64,
        /// Centre across the tracks, mm.
        v: f64,
        /// Diameter along its own axis, mm.
        length: f64,
        /// Diameter across its own axis, mm.
        width: f64,
        /// Its axis from the track direction, degrees. Default 0.
        #[serde(default)]
        angle_deg: f64,
        /// Height of the plateau above the defect-free top, mm.
        height: f64,
        /// Share of each semi-axis taken by the flank, in [0.05, 1] (1: no plateau, the
        /// blob's shape). Default 0.3.
        #[serde(default = "default_flank")]
        flank: f64,
    },
    /// Bulge: a ridge of extra material along a track.
    Ridge {
        /// Centre along the tracks, mm.
        u: f64,
        /// Centre across the tracks, mm.
        v: f64,
        /// Length along the track, mm.
        length: f64,
        /// Width across the track, mm.
        width: f64,
        /// Crest height above the defect-free top, mm.
        height: f64,
        /// Follow the circle through `(u, v)` about the part's centre (a ring's circular
        /// track) instead of the straight track: `length` is then the arc length. Default
        /// false.
        #[serde(default)]
        arc: bool,
    },
    /// Dent: an elliptical pit.
    Pit {
        /// Centre along the tracks, mm.
        u: f64,
        /// Centre across the tracks, mm.
        v: f64,
        /// Diameter along its own axis, mm.
        length: f64,
        /// Diameter across its own axis, mm.
        width: f64,
        /// Its axis from the track direction, degrees. Default 0.
        #[serde(default)]
        angle_deg: f64,
        /// Depth below the defect-free top, mm.
        depth: f64,
    },
    /// Dent: an under-filled trench along a track.
    Trench {
        /// Centre along the tracks, mm.
        u: f64,
        /// Centre across the tracks, mm.
        v: f64,
        /// Length along the track, mm.
        length: f64,
        /// Width across the track, mm.
        width: f64,
        /// Depth below the defect-free top, mm.
        depth: f64,
        /// Follow the circle through `(u, v)` about the part's centre, as for a ridge.
        /// Default false.
        #[serde(default)]
        arc: bool,
    },
    /// Dent: a collapsed stretch of the top's border (deeper and wider than the roll-off).
    CollapsedEdge {
        /// Where on the border: the direction from the part's centre, degrees from +u.
        angle_deg: f64,
        /// Length along the border, mm.
        length: f64,
        /// How far it reaches in from the border, mm (the outer half is fully collapsed).
        width: f64,
        /// Depth below the defect-free top, mm.
        depth: f64,
        /// On a ring: the inner rim instead of the outer one. Default false.
        #[serde(default)]
        inner: bool,
    },
    /// Wavy: ripples, crests and troughs together; the waves run along the tracks unless
    /// `angle_deg` turns them.
    Ripple {
        /// Centre along the tracks, mm.
        u: f64,
        /// Centre across the tracks, mm.
        v: f64,
        /// Size of the rippled region along the waves' direction of travel, mm.
        length: f64,
        /// Size of the rippled region across it, mm.
        width: f64,
        /// Distance between crests, mm.
        wavelength: f64,
        /// Crest height = trough depth, mm.
        amplitude: f64,
        /// Phase of the wave at the region's centre, degrees. Default 0.
        #[serde(default)]
        phase_deg: f64,
        /// Direction the waves travel, from the track direction, degrees (0: crests across
        /// the tracks; 90: crests along them). Default 0.
        #[serde(default)]
        angle_deg: f64,
        /// The waves travel round the circle through `(u, v)` about the part's centre (along
        /// a ring's circular track; `length` is then the arc length and `angle_deg` must be
        /// 0). Default false.
        #[serde(default)]
        arc: bool,
    },
    /// Wavy: a bulge next to a dent (material pushed aside: a blob beside a pit, or beside a
    /// trench-like elongated dent). Both are elliptical bumps whose supports do not overlap.
    Mixed {
        /// Midpoint between the two centres along the tracks, mm.
        u: f64,
        /// Midpoint between the two centres across the tracks, mm.
        v: f64,
        /// Direction from the dent's centre to the bulge's, from the track direction,
        /// degrees.
        angle_deg: f64,
        /// Distance between the two centres, mm: at least the sum of their extents along
        /// that direction.
        separation: f64,
        /// The bulge's diameter along the pair's direction, mm.
        bulge_length: f64,
        /// The bulge's diameter across it, mm.
        bulge_width: f64,
        /// The bulge's peak height, mm.
        height: f64,
        /// The dent's diameter along its own axis, mm.
        dent_length: f64,
        /// The dent's diameter across its own axis, mm.
        dent_width: f64,
        /// The dent's axis from the pair's direction, degrees (90: a trench across the
        /// pair). Default 0.
        #[serde(default)]
        dent_angle_deg: f64,
        /// The dent's depth, mm.
        depth: f64,
    },
}

fn default_flank() -> f64 {
    0.3
}

/// Parameters of a raster path. Validated by [`crate::path::RasterPath::over_top`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RasterParams {
    /// Distance between passes, mm, in [0.2, 100]. Default: the part's track pitch (the
    /// robot prints and scans one track per pass).
    pub pitch: Option<f64>,
    /// TCP speed along a pass, mm/s, in [1, 500] (the paper prints at 20–30). Default 25.
    pub speed: f64,
    /// Height of the TCP above the nominal top, mm, in [0, 500]. Default 10.
    pub standoff: f64,
    /// Travel past the top at each end of a pass, mm, in [0, 500]. Default 40.
    pub overrun: f64,
    /// Rotation of the tool about its axis from the track direction, degrees, in
    /// [-360, 360]. Default 0.
    pub tool_yaw_deg: f64,
}

impl Default for RasterParams {
    fn default() -> Self {
        Self {
            pitch: None,
            speed: 25.0,
            standoff: 10.0,
            overrun: 40.0,
            tool_yaw_deg: 0.0,
        }
    }
}

/// Parameters of a laser line profiler; the defaults are a scanCONTROL 2950-50 (see
/// [`crate::scanner`]). Validate with [`LineScannerParams::check`] (in `scanner.rs`, beside
/// the scanner it builds).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LineScannerParams {
    /// Points per profile: 160 to 1280 in steps of 160. Default 1280.
    pub points: u32,
    /// Start of the measuring range, mm from the sensor, > 0. Default 70.
    pub z_near: f64,
    /// End of the measuring range, mm, > `z_near`. Default 120.
    pub z_far: f64,
    /// Line width at `z_near`, mm, > 0. Default 42.
    pub width_near: f64,
    /// Line width at `z_far`, mm, > `width_near`. Default 58.
    pub width_far: f64,
    /// Offset of the camera from the laser plane along sensor y, mm, |b| in [5, 500] (the
    /// sign picks the side). Default 40.
    pub camera_baseline: f64,
    /// Standard deviation of the depth noise, mm, in [0, 1]. Default 0.01.
    pub noise_sigma: f64,
}

impl Default for LineScannerParams {
    fn default() -> Self {
        Self {
            points: 1280,
            z_near: 70.0,
            z_far: 120.0,
            width_near: 42.0,
            width_far: 58.0,
            camera_baseline: 40.0,
            noise_sigma: 0.01,
        }
    }
}

impl LineScannerParams {
    /// Sets the points per profile.
    pub fn points(mut self, points: u32) -> Self {
        self.points = points;
        self
    }

    /// Sets the depth noise.
    pub fn noise_sigma(mut self, sigma: f64) -> Self {
        self.noise_sigma = sigma;
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_file_gives_the_documented_defaults() {
        let c = SceneConfig::from_toml_str("").expect("parse");
        assert_eq!(c, SceneConfig::default());
        assert!(c.part.is_none(), "no [part] is a bare plate");
        let c = SceneConfig::from_toml_str("[part]").expect("parse");
        let part = c.part.expect("a part");
        assert_eq!(part, PartConfig::default());
        assert_eq!((part.layers, part.layer_thickness), (40, 0.25));
    }

    #[test]
    fn unknown_fields_are_refused_everywhere() {
        for text in [
            "sed = 1",
            "[part]\nlayer_thicknes = 0.2",
            "[top]\nroughnes = 0.1",
            "[[defects]]\nkind = \"blob\"\nu = 0\nv = 0\nlength = 3\nwidth = 3\nheight = 0.5\ncolour = 1",
            "[scanner]\npoint = 640",
            "[path]\nsped = 20",
        ] {
            assert!(
                SceneConfig::from_toml_str(text).is_err(),
                "accepted: {text}"
            );
        }
    }

    #[test]
    fn defects_are_tagged_by_kind() {
        let c = SceneConfig::from_toml_str(
            "[[defects]]\nkind = \"collapsed_edge\"\nangle_deg = 90\nlength = 8\nwidth = 3\ndepth = 0.6\n\
             [[defects]]\nkind = \"pit\"\nu = 1\nv = 2\nlength = 3\nwidth = 2\ndepth = 0.5",
        )
        .expect("parse");
        assert_eq!(
            c.defects,
            vec![
                DefectConfig::CollapsedEdge {
                    angle_deg: 90.0,
                    length: 8.0,
                    width: 3.0,
                    depth: 0.6,
                    inner: false,
                },
                DefectConfig::Pit {
                    u: 1.0,
                    v: 2.0,
                    length: 3.0,
                    width: 2.0,
                    angle_deg: 0.0,
                    depth: 0.5
                },
            ]
        );
        assert!(SceneConfig::from_toml_str("[[defects]]\nkind = \"crack\"\nu = 0").is_err());
    }
}
