//! layerguard-synth: synthetic DED builds, a laser-line profiler ray caster, raster tool
//! paths, and the labelled dataset generator.
//!
//! A [`SceneConfig`] (a TOML file, see `deploy/sim/`) describes a substrate, a part built
//! layer by layer (block or thin wall with square or rounded corners, cylinder, ring), the
//! texture of its top layer, surface defects of the paper's classes with exact ground truth,
//! measurement nuisances, and a tilt of the whole build in the workpiece frame.
//! [`Scene::new`] compiles it into a cheap height field; a [`LineScanner`] ray-casts one
//! profile from a sensor pose; a [`RasterPath`] gives the timed TCP poses of a scan over the
//! top; [`dataset`] puts them together into labelled analysis windows.
//!
//! Frames and units: millimetres, radians (degrees only in config files). The workpiece
//! frame has z up and its origin at the centre of the substrate's top face; the part's top
//! is at `layers x layer_thickness`. A tilted scene is built level in its own *scene frame*
//! and turned into the workpiece frame ([`Scene::scene_to_workpiece`]); untilted, the two
//! are one. The sensor frame is the scanCONTROL's: laser plane
//! y = 0, x across the line, z the depth away from the sensor. Poses are `T_A^B` maps from
//! frame A to frame B: the sensor's pose in the workpiece is `T_S^W = T_T^W · T_S^T`.
//!
//! Layout:
//! - [`config`]: the scene file types ([`SceneConfig`] and its tables).
//! - [`defect`]: defect shapes and their [`DefectTruth`].
//! - `footprint` (private): the outline of a part's top, and where a line crosses it.
//! - [`scene`]: the compiled [`Scene`] and [`PartGeometry`].
//! - [`scanner`]: [`LineScannerParams`], [`LineScanner`], [`Profile`].
//! - [`path`]: [`RasterParams`], [`RasterPath`], [`sensor_mount`].
//! - [`dataset`]: analysis windows drawn from a generator configuration ([`dataset::Ranges`]:
//!   the presets `standard`, `wide`, `broad`, or a JSON file), `labels.jsonl` with group
//!   tags, `dataset.json`; its docs define the four classes.
//! - [`error`]: the crate's one error type, [`SynthError`].

pub mod config;
pub mod dataset;
pub mod defect;
pub mod error;
mod footprint;
pub mod path;
pub mod scanner;
pub mod scene;

pub use config::{
    DefectConfig, MIXED_PIXEL_STEP, NuisanceConfig, PartConfig, PartShape, SceneConfig,
    SubstrateConfig, TiltConfig, TopConfig,
};
pub use defect::{DefectKind, DefectTruth, MAX_DEFECT_SLOPE};
pub use error::SynthError;
pub use path::{Pass, RasterParams, RasterPath, TimedPose, sensor_mount};
pub use scanner::{LineScanner, LineScannerParams, Profile};
pub use scene::{PartGeometry, Scene};
