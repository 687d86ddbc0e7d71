//! The tool path the emulated robot follows: `layerguard_synth`'s serpentine raster over
//! the top of the scene's part (its `[path]` table: pitch, speed, standoff, overrun),
//! the same path the profiler emulator and the dataset generator use. Its poses are
//! `T_T^W` with the TCP z axis pointing down the workpiece's −z.
//!
//! [`tool_path`] is the one place the path is made.

use std::path::{Path, PathBuf};

use layerguard_abb::{EncodeError, Instruction, Job, Request, Speed};
use layerguard_synth::{PartConfig, RasterPath, Scene, SceneConfig, SynthError};
use thiserror::Error;

/// Why there is no tool path.
#[derive(Debug, Error)]
pub enum PathError {
    /// The scene file cannot be read, parsed or compiled, or its path parameters are out
    /// of range.
    #[error("scene {scene}: {source}")]
    Scene {
        /// The scene file, or `default`.
        scene: String,
        /// Why.
        source: SynthError,
    },
    /// The scene is a bare plate: there is no top to print.
    #[error("scene {scene} has no part to print")]
    NoPart {
        /// The scene file.
        scene: String,
    },
}

/// The raster over the part of the scene file `scene`; without one, over the default
/// block of `layerguard_synth` (`PartConfig::default()`: 40 × 25 mm, 40 layers of
/// 0.25 mm, tracks 2.5 mm apart) with the default path (25 mm/s, 10 mm standoff, 40 mm
/// overrun) — the block of `deploy/sim/*.toml`.
pub fn tool_path(scene: Option<&Path>) -> Result<RasterPath, PathError> {
    let name = scene.map_or_else(|| "default".to_owned(), |p| p.display().to_string());
    let error = |source| PathError::Scene {
        scene: name.clone(),
        source,
    };
    let config = match scene {
        Some(file) => SceneConfig::load(file).map_err(error)?,
        None => SceneConfig {
            part: Some(PartConfig::default()),
            ..SceneConfig::default()
        },
    };
    let compiled = Scene::new(&config).map_err(error)?;
    let part = compiled.part().ok_or_else(|| PathError::NoPart {
        scene: name.clone(),
    })?;
    RasterPath::over_top(part, &config.path).map_err(error)
}

/// Longest move of [`job_of_path`], mm: a planner streams a dense path.
pub const JOB_STEP_MM: f64 = 2.0;

/// The built-in print as a job a planner streams (what `layerguard job raster` prints): the
/// speed of the path, the laser power (`85 1 power`) and `TdoLaserOn` forced on, a `TriggL`
/// that switches the beam on along the first move, `MoveL`s of at most [`JOB_STEP_MM`] along
/// the raster, a `TriggL` that switches it off on the last move, and the power and
/// `TdoLaserOn` back to 0 by queued outputs, when the motion reaches them. Targets are the
/// TCP in the workpiece frame: the emulator's default tool and work object.
pub fn job_of_path(path: &RasterPath, power: u32) -> Result<Job, EncodeError> {
    let mut requests = vec![
        Request::SetSpeed(Speed {
            tcp_mm_s: path.speed(),
            orientation_deg_s: 100.0,
            linear_external_mm_s: 0.0,
            rotational_external_deg_s: 0.0,
        }),
        Request::ForceGroupOutput {
            index: 1,
            value: power,
        },
        Request::ForceDigitalOutput {
            index: 14,
            on: true,
        },
    ];
    let mut targets = Vec::new();
    for pair in path.waypoints().windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        let mm = (b.pose.translation.vector - a.pose.translation.vector).norm();
        let steps = (mm / JOB_STEP_MM).ceil().max(1.0) as usize;
        for k in 1..=steps {
            targets.push(path.pose_at(a.t + (b.t - a.t) * k as f64 / steps as f64));
        }
    }
    let last = targets.len().saturating_sub(1);
    for (i, target) in targets.into_iter().enumerate() {
        requests.push(Request::Queue(match i {
            0 => Instruction::TriggL {
                target,
                laser_on: true,
            },
            i if i == last => Instruction::TriggL {
                target,
                laser_on: false,
            },
            _ => Instruction::MoveL(target),
        }));
    }
    requests.push(Request::Queue(Instruction::GroupOutput {
        index: 1,
        value: 0,
    }));
    requests.push(Request::Queue(Instruction::DigitalOutput {
        index: 14,
        on: false,
    }));
    for r in &requests {
        r.encode()?;
    }
    let lines = (1..=requests.len()).collect();
    Ok(Job { requests, lines })
}

/// `scene` as written in a config file: relative to that file's directory.
pub(crate) fn relative_to(config_file: &Path, scene: &Path) -> PathBuf {
    match config_file.parent() {
        Some(dir) if scene.is_relative() => dir.join(scene),
        _ => scene.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_path_rasters_the_default_block_beam_down() {
        let path = tool_path(None).unwrap();
        // Ten tracks over 25 mm at 2.5 mm, one pass each.
        assert_eq!(path.passes().len(), 10);
        assert_eq!(path.speed(), 25.0);
        let p = path.pose_at(3.3);
        assert!(((p.rotation * nalgebra::Vector3::z()).z + 1.0).abs() < 1e-12);
        // Top at 40 × 0.25 mm, TCP 10 mm above it.
        assert!((p.translation.vector.z - 20.0).abs() < 1e-12);
    }

    /// The raster as a streamed job, run by the controller's ring as a planner would feed
    /// it: the same path in the same time, the beam on along it and off at its end.
    #[test]
    fn the_raster_job_streamed_into_the_ring_prints_the_raster() {
        use crate::config::Config;
        use crate::controller::{Action, Controller};
        use std::time::{Duration, Instant};
        let path = tool_path(None).unwrap();
        let job = job_of_path(&path, 10355).unwrap();
        assert!(job.moves() >= 200, "{} moves", job.moves());
        let t0 = Instant::now();
        let mut c = Controller::new(&Config::default(), path.clone(), t0).unwrap();
        let mut now = t0;
        let mut mid_beam = false;
        for r in &job.requests {
            loop {
                let Action::Reply(reply) = c.handle(&r.encode().unwrap(), now) else {
                    panic!("dropped");
                };
                if !reply.ends_with(b"BUFFER_FULL") {
                    assert!(reply.starts_with(format!("{} 1", r.code()).as_bytes()));
                    break;
                }
                now += Duration::from_millis(50);
                let s = c.sample(now);
                mid_beam |= s.streaming && c.snapshot().digital["Do_FL_RayoLaserEnc"];
            }
        }
        while c.snapshot().queued > 0 {
            now += Duration::from_millis(50);
            c.sample(now);
        }
        assert!(mid_beam);
        let end = c.snapshot();
        let last = path.pose_at(path.duration());
        assert!(
            (end.sample.tcp_in_workpiece.translation.vector - last.translation.vector).norm()
                < 0.01
        );
        assert!(!end.digital["Do_FL_RayoLaserEnc"] && !end.digital["TdoLaserOn"]);
        assert_eq!(end.group["GO_FL_PotenciaLaser1"], 0.0);
        let took = (now - t0).as_secs_f64();
        assert!(
            (took - path.duration()).abs() < 0.2,
            "{took} s against {}",
            path.duration()
        );
    }

    #[test]
    fn the_demo_scene_gives_the_same_path() {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/sim/bulge.toml");
        assert_eq!(tool_path(Some(&file)).unwrap(), tool_path(None).unwrap());
    }

    #[test]
    fn bad_scenes_are_refused_with_the_file_name() {
        let missing = tool_path(Some(Path::new("/nonexistent/scene.toml"))).unwrap_err();
        assert!(
            missing.to_string().contains("/nonexistent/scene.toml"),
            "{missing}"
        );
        assert_eq!(
            relative_to(Path::new("deploy/robot.toml"), Path::new("sim/a.toml")),
            Path::new("deploy/sim/a.toml")
        );
        assert_eq!(
            relative_to(Path::new("deploy/robot.toml"), Path::new("/abs.toml")),
            Path::new("/abs.toml")
        );
    }
}
