//! The generator configuration: the ranges every window's parameters are drawn from. Three
//! presets ([`Ranges::standard`], [`Ranges::wide`], [`Ranges::broad`]) and JSON files of
//! [`Ranges`] ([`Ranges::from_json_str`]), picked by a [`RangesChoice`].

use std::path::Path;

use serde::{Deserialize, Serialize};

use layerguard_wire::msg::DefectClass;

use crate::defect::DefectKind;
use crate::error::SynthError;

/// Inclusive range `[lo, hi]` of a randomised parameter (drawn uniformly unless its field
/// says otherwise; `lo == hi` fixes it).
pub type Range = [f64; 2];

/// The ranges every window's parameters are drawn from.
///
/// In a JSON file every field is optional: a missing field takes the value of the preset
/// named by the file's `"base"` (`"standard"`, `"wide"` or `"broad"`; default `"standard"`),
/// and an unknown field is an error. "Chance" fields are probabilities per window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ranges {
    /// Layer thickness t, mm (paper Table 2).
    pub layer_thickness: Range,
    /// Number of layers, when `part_height` is not set. Draws whose substrate would leave
    /// the measuring range are redrawn.
    pub layers: [u32; 2],
    /// Height of the part, mm: when set, a window draws the height and builds
    /// `round(height / t)` layers (at least one) instead of drawing `layers`; the sensor's
    /// height is then drawn so that the substrate stays in the measuring range.
    pub part_height: Option<Range>,
    /// Print and scan speed, mm/s (paper Table 2: 20–30).
    pub speed: Range,
    /// Track pitch, mm (about the laser spot, paper Table 2: 2–3).
    pub track_pitch: Range,
    /// Relative weights of the part shapes: block, wall, cylinder, ring.
    pub shape_weights: [f64; 4],
    /// Block length (along the tracks) and width, mm; drawn independently, so any aspect
    /// ratio the two ranges allow occurs.
    pub block_length: Range,
    /// See `block_length`.
    pub block_width: Range,
    /// Thin wall length and width, mm.
    pub wall_length: Range,
    /// See `wall_length`.
    pub wall_width: Range,
    /// Cylinder radius, mm.
    pub cylinder_radius: Range,
    /// Ring outer radius, mm.
    pub ring_radius: Range,
    /// Ring wall (outer minus inner radius), mm; the hole keeps a radius of 1.5 mm or more.
    pub ring_wall: Range,
    /// Chance that a block or wall has rounded corners.
    pub rounded_corners: f64,
    /// Corner radius as a share of half the smaller side (1: a wall with round ends).
    pub corner_share: Range,
    /// Largest texture deviation (scallops plus roughness), as a fraction of t/2.
    pub texture_fraction: Range,
    /// Roll-off depth at the border, in layers (capped by `rolloff_max_slope`).
    pub rolloff_layers: Range,
    /// Roll-off band width, mm (capped at 0.8 x half the narrowest size of the top, so the
    /// middle of a thin wall or ring keeps its nominal height).
    pub rolloff_width: Range,
    /// Steepest mean roll-off, `2 x depth / width`: narrow roll-offs are shallow.
    pub rolloff_max_slope: f64,
    /// Depth noise, mm.
    pub noise_sigma: Range,
    /// Outlier fraction.
    pub outlier_fraction: Range,
    /// Streak spots on the top.
    pub streaks: [u32; 2],
    /// Chance of mixed pixels at step edges, and their probability per edge point.
    pub mixed_pixel_chance: f64,
    /// See `mixed_pixel_chance`.
    pub mixed_pixels: Range,
    /// Chance of runs of missing points within profiles, the probability per profile of a
    /// run, and the longest run (points).
    pub dropout_chance: f64,
    /// See `dropout_chance`.
    pub dropout_probability: Range,
    /// See `dropout_chance`.
    pub dropout_length: [u32; 2],
    /// Chance of missing profiles: runs of dropped profiles, how many runs, and how many
    /// profiles each.
    pub gap_chance: f64,
    /// See `gap_chance`.
    pub gap_runs: [u32; 2],
    /// See `gap_chance`.
    pub gap_length: [u32; 2],
    /// Window duration, s (shortened so that a window holds at most `max_points`).
    pub window_s: Range,
    /// Most points a window may hold (profiles x points per profile).
    pub max_points: usize,
    /// Distance between profiles along the travel at the line's centre, mm, drawn
    /// log-uniformly: the profile rate is `speed / spacing` (at most 2000/s). Not set: every
    /// window keeps the dataset's `profile_rate`.
    pub profile_spacing: Option<Range>,
    /// TCP standoff, mm.
    pub standoff: Range,
    /// Distance of the laser line behind the TCP, mm.
    pub trail: Range,
    /// Deviation of the sensor's height from mid range, mm.
    pub height_offset: Range,
    /// Tilt of the sensor mount about each horizontal axis, degrees.
    pub mount_tilt_deg: Range,
    /// Tool yaw from square across the track, degrees.
    pub tool_yaw_deg: Range,
    /// Tilt of the part and substrate in the workpiece frame (the reference plane's tilt),
    /// degrees, about a horizontal axis of random direction.
    pub tilt_deg: Range,
    /// Chance that the tool's yaw swings during the window (a fan of non-parallel lines),
    /// and its rate, degrees per second.
    pub fan_chance: f64,
    /// See `fan_chance`.
    pub fan_rate_deg_s: Range,
    /// Chance that a cylinder or ring is scanned along a circle about its centre (lines
    /// radial: a fan) instead of a raster.
    pub arc_chance: f64,
    /// Chance that a block or wall is scanned across its tracks instead of along them.
    pub across_chance: f64,
    /// Chance that the sensor is mounted the other way round (its x reversed, the camera on
    /// the other side of the line).
    pub flip_chance: f64,
    /// Defect kinds of bulge windows, cycled in order.
    pub bulge_kinds: Vec<DefectKind>,
    /// Defect kinds of dent windows, cycled in order.
    pub dent_kinds: Vec<DefectKind>,
    /// Defect kinds of wavy windows, cycled in order.
    pub wavy_kinds: Vec<DefectKind>,
    /// Peak deviation of bulges and dents (and of each half of a mixed pair), in layers.
    pub peak_layers: Range,
    /// Amplitude of ripples, in layers.
    pub ripple_layers: Range,
    /// Area of the support of blobs, flat blobs and pits (the whole of a mixed pair), mm²,
    /// drawn log-uniformly, then widened where the slope limit needs it and shrunk to fit.
    /// Not set: the diameters of the first generator (3.5 x peak, or 2 mm, to 5 mm more).
    pub defect_area: Option<Range>,
    /// Length over width of blobs, flat blobs and pits, with `defect_area`.
    pub aspect: Range,
    /// Share of each semi-axis taken by a flat blob's flank.
    pub flat_flank: Range,
    /// Chance that ripples travel across the tracks (crests along them) instead of along.
    pub ripple_across: f64,
    /// Probability of a second defect, of the same kind, in a bulge or dent window.
    pub second_defect: f64,
    /// Fewest points a defect must show beyond ±t/2 (each sign of a wavy one: half) for its
    /// window to be kept.
    pub min_visible_points: usize,
}

impl Default for Ranges {
    fn default() -> Self {
        Self::standard()
    }
}

impl Ranges {
    /// The ranges of the first training set: inside the paper's process window.
    pub fn standard() -> Self {
        Self {
            layer_thickness: [0.2, 0.3],
            layers: [8, 60],
            part_height: None,
            speed: [20.0, 30.0],
            track_pitch: [2.0, 3.0],
            shape_weights: [2.0, 1.0, 1.0, 0.0],
            block_length: [25.0, 60.0],
            block_width: [15.0, 40.0],
            wall_length: [30.0, 70.0],
            wall_width: [4.0, 8.0],
            cylinder_radius: [10.0, 22.0],
            ring_radius: [10.0, 22.0],
            ring_wall: [3.0, 6.0],
            rounded_corners: 0.0,
            corner_share: [0.0, 1.0],
            texture_fraction: [0.25, 0.5],
            rolloff_layers: [0.6, 1.4],
            rolloff_width: [0.8, 1.5],
            rolloff_max_slope: 10.0,
            noise_sigma: [0.004, 0.012],
            outlier_fraction: [0.0, 0.001],
            streaks: [0, 2],
            mixed_pixel_chance: 0.0,
            mixed_pixels: [0.0, 0.0],
            dropout_chance: 0.0,
            dropout_probability: [0.0, 0.0],
            dropout_length: [1, 20],
            gap_chance: 0.0,
            gap_runs: [0, 0],
            gap_length: [1, 1],
            window_s: [1.0, 2.0],
            max_points: 400_000,
            profile_spacing: None,
            standoff: [8.0, 12.0],
            trail: [20.0, 40.0],
            height_offset: [-5.0, 5.0],
            mount_tilt_deg: [-2.0, 2.0],
            tool_yaw_deg: [0.0, 0.0],
            tilt_deg: [0.0, 0.0],
            fan_chance: 0.0,
            fan_rate_deg_s: [0.0, 0.0],
            arc_chance: 0.0,
            across_chance: 0.0,
            flip_chance: 0.0,
            bulge_kinds: vec![DefectKind::Blob, DefectKind::Ridge],
            dent_kinds: vec![
                DefectKind::Pit,
                DefectKind::Trench,
                DefectKind::CollapsedEdge,
            ],
            wavy_kinds: vec![DefectKind::Ripple],
            peak_layers: [1.5, 4.0],
            ripple_layers: [1.5, 2.5],
            defect_area: None,
            aspect: [1.0, 2.0],
            flat_flank: [0.2, 0.5],
            ripple_across: 0.0,
            second_defect: 0.3,
            min_visible_points: 100,
        }
    }

    /// Wider ranges of the first held-out set: same layer thickness and kinds, wider
    /// everything else.
    pub fn wide() -> Self {
        Self {
            layers: [4, 100],
            speed: [15.0, 35.0],
            block_length: [15.0, 80.0],
            block_width: [10.0, 50.0],
            wall_length: [20.0, 90.0],
            wall_width: [3.5, 10.0],
            cylinder_radius: [8.0, 30.0],
            peak_layers: [1.2, 6.0],
            ripple_layers: [1.2, 3.5],
            texture_fraction: [0.15, 0.65],
            rolloff_layers: [0.4, 2.0],
            rolloff_width: [0.5, 2.5],
            noise_sigma: [0.002, 0.02],
            outlier_fraction: [0.0, 0.003],
            streaks: [0, 4],
            window_s: [0.8, 2.5],
            height_offset: [-10.0, 10.0],
            mount_tilt_deg: [-5.0, 5.0],
            tool_yaw_deg: [-5.0, 5.0],
            second_defect: 0.4,
            ..Self::standard()
        }
    }

    /// The training ranges: wider than any one cell, every part, scan geometry, sensor
    /// effect and defect shape the generator has (see the module docs of
    /// [`crate::dataset`]).
    pub fn broad() -> Self {
        Self {
            layer_thickness: [0.15, 0.5],
            layers: [4, 100],
            part_height: Some([3.0, 20.0]),
            speed: [10.0, 40.0],
            track_pitch: [1.5, 3.5],
            shape_weights: [3.0, 3.0, 2.0, 2.0],
            block_length: [6.0, 70.0],
            block_width: [6.0, 45.0],
            wall_length: [12.0, 80.0],
            wall_width: [2.0, 8.0],
            cylinder_radius: [5.0, 28.0],
            ring_radius: [6.0, 28.0],
            ring_wall: [2.0, 8.0],
            rounded_corners: 0.5,
            corner_share: [0.0, 1.0],
            texture_fraction: [0.1, 0.6],
            rolloff_layers: [0.0, 2.0],
            rolloff_width: [0.2, 2.5],
            rolloff_max_slope: 0.8,
            noise_sigma: [0.005, 0.03],
            outlier_fraction: [0.0, 0.03],
            streaks: [0, 4],
            mixed_pixel_chance: 0.5,
            mixed_pixels: [0.2, 1.0],
            dropout_chance: 0.3,
            dropout_probability: [0.02, 0.3],
            dropout_length: [2, 60],
            gap_chance: 0.3,
            gap_runs: [1, 4],
            gap_length: [2, 30],
            window_s: [0.8, 2.5],
            max_points: 400_000,
            profile_spacing: Some([0.02, 0.2]),
            standoff: [6.0, 14.0],
            trail: [15.0, 45.0],
            height_offset: [-8.0, 8.0],
            mount_tilt_deg: [-4.0, 4.0],
            tool_yaw_deg: [-8.0, 8.0],
            tilt_deg: [0.0, 3.0],
            fan_chance: 0.25,
            fan_rate_deg_s: [-8.0, 8.0],
            arc_chance: 0.5,
            across_chance: 0.25,
            flip_chance: 0.5,
            bulge_kinds: vec![DefectKind::Blob, DefectKind::FlatBlob, DefectKind::Ridge],
            dent_kinds: vec![
                DefectKind::Pit,
                DefectKind::Trench,
                DefectKind::CollapsedEdge,
            ],
            wavy_kinds: vec![DefectKind::Ripple, DefectKind::Mixed],
            peak_layers: [0.6, 6.0],
            ripple_layers: [0.6, 3.5],
            defect_area: Some([3.0, 600.0]),
            aspect: [1.0, 3.0],
            flat_flank: [0.15, 0.6],
            ripple_across: 0.4,
            second_defect: 0.3,
            min_visible_points: 100,
        }
    }

    /// The preset of this name.
    pub fn preset(preset: Preset) -> Self {
        match preset {
            Preset::Standard => Self::standard(),
            Preset::Wide => Self::wide(),
            Preset::Broad => Self::broad(),
        }
    }

    /// Parses a ranges file (see the type's docs) and checks it.
    pub fn from_json_str(text: &str) -> Result<Self, SynthError> {
        let mut value: serde_json::Value = serde_json::from_str(text)?;
        let Some(object) = value.as_object_mut() else {
            return Err(SynthError::invalid(
                "ranges",
                "a ranges file is a JSON object",
            ));
        };
        let base = match object.remove("base") {
            None => Preset::Standard,
            Some(name) => serde_json::from_value(name).map_err(|_| {
                SynthError::invalid("base", "it names none of standard, wide, broad")
            })?,
        };
        let mut merged = serde_json::to_value(Self::preset(base))?;
        if let Some(target) = merged.as_object_mut() {
            for (key, v) in std::mem::take(object) {
                target.insert(key, v);
            }
        }
        let ranges: Self = serde_json::from_value(merged)?;
        ranges.check()?;
        Ok(ranges)
    }

    /// Reads, parses and checks a ranges file.
    pub fn load(path: &Path) -> Result<Self, SynthError> {
        let text = std::fs::read_to_string(path).map_err(|source| SynthError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_json_str(&text)
    }

    /// Checks that every range is ordered and inside what a scene accepts.
    pub fn check(&self) -> Result<(), SynthError> {
        let range = |field: &str, [lo, hi]: Range, min: f64, max: f64| {
            if !(lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max) {
                return Err(SynthError::invalid(
                    field,
                    format!("[{lo}, {hi}] is not an ordered range inside [{min}, {max}]"),
                ));
            }
            Ok(())
        };
        let count = |field: &str, [lo, hi]: [u32; 2], min: u32, max: u32| {
            if !(min <= lo && lo <= hi && hi <= max) {
                return Err(SynthError::invalid(
                    field,
                    format!("[{lo}, {hi}] is not an ordered range inside [{min}, {max}]"),
                ));
            }
            Ok(())
        };
        let chance = |field: &str, p: f64| range(field, [p, p], 0.0, 1.0);
        range("layer_thickness", self.layer_thickness, 0.05, 2.0)?;
        count("layers", self.layers, 1, 5000)?;
        if let Some(h) = self.part_height {
            range("part_height", h, 0.05, 40.0)?;
        }
        range("speed", self.speed, 1.0, 500.0)?;
        range("track_pitch", self.track_pitch, 0.5, 10.0)?;
        if self
            .shape_weights
            .iter()
            .any(|w| !(w.is_finite() && *w >= 0.0))
            || self.shape_weights.iter().sum::<f64>() <= 0.0
        {
            return Err(SynthError::invalid(
                "shape_weights",
                "weights are finite, not negative, and not all zero",
            ));
        }
        range("block_length", self.block_length, 2.0, 120.0)?;
        range("block_width", self.block_width, 2.0, 120.0)?;
        range("wall_length", self.wall_length, 2.0, 120.0)?;
        range("wall_width", self.wall_width, 1.0, 12.0)?;
        range("cylinder_radius", self.cylinder_radius, 2.0, 60.0)?;
        range("ring_radius", self.ring_radius, 3.5, 60.0)?;
        range("ring_wall", self.ring_wall, 1.0, 58.0)?;
        chance("rounded_corners", self.rounded_corners)?;
        range("corner_share", self.corner_share, 0.0, 1.0)?;
        range("texture_fraction", self.texture_fraction, 0.0, 1.0)?;
        range("rolloff_layers", self.rolloff_layers, 0.0, 20.0)?;
        range("rolloff_width", self.rolloff_width, 0.0, 10.0)?;
        range("rolloff_max_slope", [self.rolloff_max_slope; 2], 0.0, 100.0)?;
        range("noise_sigma", self.noise_sigma, 0.0, 1.0)?;
        range("outlier_fraction", self.outlier_fraction, 0.0, 0.5)?;
        count("streaks", self.streaks, 0, 100)?;
        chance("mixed_pixel_chance", self.mixed_pixel_chance)?;
        range("mixed_pixels", self.mixed_pixels, 0.0, 1.0)?;
        chance("dropout_chance", self.dropout_chance)?;
        range("dropout_probability", self.dropout_probability, 0.0, 1.0)?;
        count("dropout_length", self.dropout_length, 1, 1280)?;
        chance("gap_chance", self.gap_chance)?;
        count("gap_runs", self.gap_runs, 0, 100)?;
        count("gap_length", self.gap_length, 1, 10_000)?;
        range("window_s", self.window_s, 0.05, 60.0)?;
        if !(1000..=100_000_000).contains(&self.max_points) {
            return Err(SynthError::invalid(
                "max_points",
                format!("{} is outside [1000, 100000000]", self.max_points),
            ));
        }
        if let Some(s) = self.profile_spacing {
            range("profile_spacing", s, 0.001, 10.0)?;
        }
        range("standoff", self.standoff, 0.0, 500.0)?;
        range("trail", self.trail, 0.0, 200.0)?;
        range("height_offset", self.height_offset, -20.0, 20.0)?;
        range("mount_tilt_deg", self.mount_tilt_deg, -30.0, 30.0)?;
        range("tool_yaw_deg", self.tool_yaw_deg, -90.0, 90.0)?;
        range("tilt_deg", self.tilt_deg, 0.0, 10.0)?;
        chance("fan_chance", self.fan_chance)?;
        range("fan_rate_deg_s", self.fan_rate_deg_s, -90.0, 90.0)?;
        chance("arc_chance", self.arc_chance)?;
        chance("across_chance", self.across_chance)?;
        chance("flip_chance", self.flip_chance)?;
        for (field, kinds, class) in [
            ("bulge_kinds", &self.bulge_kinds, DefectClass::Bulge),
            ("dent_kinds", &self.dent_kinds, DefectClass::Dent),
            ("wavy_kinds", &self.wavy_kinds, DefectClass::Wavy),
        ] {
            if kinds.is_empty() {
                return Err(SynthError::invalid(field, "it lists no kind"));
            }
            if let Some(k) = kinds.iter().find(|k| k.class() != class) {
                return Err(SynthError::invalid(
                    field,
                    format!("a {} is not a {}", k.name(), class.name()),
                ));
            }
        }
        range("peak_layers", self.peak_layers, 0.01, 40.0)?;
        range("ripple_layers", self.ripple_layers, 0.01, 40.0)?;
        if let Some(a) = self.defect_area {
            range("defect_area", a, 0.1, 1e5)?;
        }
        range("aspect", self.aspect, 1.0, 20.0)?;
        range("flat_flank", self.flat_flank, 0.05, 1.0)?;
        chance("ripple_across", self.ripple_across)?;
        chance("second_defect", self.second_defect)?;
        Ok(())
    }
}

/// A named preset of [`Ranges`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// [`Ranges::standard`].
    Standard,
    /// [`Ranges::wide`].
    Wide,
    /// [`Ranges::broad`].
    Broad,
}

impl Preset {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Standard => "standard",
            Self::Wide => "wide",
            Self::Broad => "broad",
        }
    }
}

/// The ranges of a dataset: a preset by name, or a whole set (from a file); in
/// `dataset.json` a name or an object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RangesChoice {
    /// A preset.
    Preset(Preset),
    /// A set of its own.
    Custom(Box<Ranges>),
}

impl Default for RangesChoice {
    fn default() -> Self {
        Self::Preset(Preset::Standard)
    }
}

impl RangesChoice {
    /// `standard`, `wide`, `broad`, or the path of a ranges file (read and checked).
    pub fn from_arg(arg: &str) -> Result<Self, SynthError> {
        Ok(match arg {
            "standard" => Self::Preset(Preset::Standard),
            "wide" => Self::Preset(Preset::Wide),
            "broad" => Self::Preset(Preset::Broad),
            path => Self::Custom(Box::new(Ranges::load(Path::new(path))?)),
        })
    }

    /// The ranges.
    pub fn ranges(&self) -> Ranges {
        match self {
            Self::Preset(p) => Ranges::preset(*p),
            Self::Custom(r) => (**r).clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_pass_their_check_and_broad_covers_the_others() {
        let (s, w, b) = (Ranges::standard(), Ranges::wide(), Ranges::broad());
        for r in [&s, &w, &b] {
            r.check().expect("a preset is valid");
        }
        let inside = |a: Range, outer: Range| outer[0] <= a[0] && a[1] <= outer[1];
        for r in [&s, &w] {
            assert!(inside(r.noise_sigma, b.noise_sigma) || r.noise_sigma[0] < 0.005);
            assert!(inside(r.speed, b.speed) && inside(r.layer_thickness, b.layer_thickness));
            assert!(inside(r.rolloff_width, b.rolloff_width));
            assert!(r.bulge_kinds.iter().all(|k| b.bulge_kinds.contains(k)));
        }
        assert_eq!(b.peak_layers, [0.6, 6.0]);
    }

    #[test]
    fn a_file_takes_its_base_and_refuses_typos() {
        let r = Ranges::from_json_str(r#"{"base": "broad", "tilt_deg": [4, 6]}"#).expect("ok");
        assert_eq!(r.tilt_deg, [4.0, 6.0]);
        assert_eq!(r.ring_wall, Ranges::broad().ring_wall);
        let r = Ranges::from_json_str(r#"{"noise_sigma": [0.02, 0.02]}"#).expect("ok");
        assert_eq!(
            Ranges {
                noise_sigma: [0.02, 0.02],
                ..Ranges::standard()
            },
            r
        );
        for bad in [
            r#"{"nois_sigma": [0.02, 0.02]}"#,
            r#"{"base": "narrow"}"#,
            r#"{"speed": [30, 20]}"#,
            r#"{"bulge_kinds": ["pit"]}"#,
            r#"[1, 2]"#,
        ] {
            assert!(Ranges::from_json_str(bad).is_err(), "accepted {bad}");
        }
        // A file written from a preset reads back as it.
        let text = serde_json::to_string(&Ranges::broad()).expect("json");
        assert_eq!(Ranges::from_json_str(&text).expect("ok"), Ranges::broad());
    }

    #[test]
    fn a_choice_is_a_name_or_an_object_in_json() {
        let named: RangesChoice = serde_json::from_str(r#""broad""#).expect("name");
        assert_eq!(named, RangesChoice::Preset(Preset::Broad));
        let text =
            serde_json::to_string(&RangesChoice::Custom(Box::new(Ranges::wide()))).expect("json");
        let custom: RangesChoice = serde_json::from_str(&text).expect("object");
        assert_eq!(custom.ranges(), Ranges::wide());
        assert!(RangesChoice::from_arg("/nonexistent/ranges.json").is_err());
    }
}
