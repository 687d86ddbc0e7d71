//! The emulator's configuration file (TOML; unknown fields refused; every field has a
//! default, so an empty file is a working 2950-50 over the default scene).
//!
//! See `sim/profiler/profiler-emulator.toml` for a commented example.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use layerguard_geometry::{Isometry3, Translation3, UnitQuaternion, Vector3};
use layerguard_scancontrol::SensorModel;
use layerguard_scancontrol::protocol::{DEFAULT_PORT, check_points_per_profile, check_rate};
use serde::{Deserialize, Serialize};

use crate::EmulatorError;

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatorConfig {
    /// Where the emulator link listens. Default `127.0.0.1:7401`.
    pub listen: SocketAddr,
    /// The scene file (a `layerguard-synth` scene, see `deploy/sim/`); a relative path is
    /// taken from the config file's directory (from the working directory without a
    /// file). Default the demo scene `deploy/sim/bulge.toml`.
    pub scene: PathBuf,
    /// The emulated sensor.
    pub sensor: SensorConfig,
    /// The robot emulator's pose stream.
    pub robot: RobotLinkConfig,
    /// `T_S^T`: the sensor frame in the TCP frame (laser plane y = 0, x across the line,
    /// z the depth). Default: 30 mm behind the TCP along tool −x, 85 mm above it (the
    /// sensor's 95 mm mid range for the scene paths' 10 mm standoff), turned 90° about the
    /// tool axis so the line lies across the track (`layerguard_synth::sensor_mount(30, 85)`).
    #[serde(with = "layerguard_geometry::pose::record")]
    pub mount: Isometry3<f64>,
    /// The GigE Vision device (off by default: the TCP link only).
    pub gige: crate::gige::GigeConfig,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        EmulatorConfig {
            listen: SocketAddr::from(([127, 0, 0, 1], DEFAULT_PORT)),
            scene: PathBuf::from("deploy/sim/bulge.toml"),
            sensor: SensorConfig::default(),
            robot: RobotLinkConfig::default(),
            mount: Isometry3::from_parts(
                Translation3::new(-30.0, 0.0, -85.0),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
            ),
            gige: crate::gige::GigeConfig::default(),
        }
    }
}

/// The emulated scanCONTROL.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Sensor model (scaling of the raw words). Default `"29xx-50"`.
    pub model: SensorModel,
    /// Points per profile at start (160..=1280, step 160); the control channel changes
    /// it. Overrides the scene's `scanner.points`. Default 1280.
    pub points: u16,
    /// Profiles per second at start (0 < rate ≤ 2000). Default 2000.
    pub rate_hz: f64,
    /// Exposure (shutter open to close), µs, in [10, 10 000]. Default 100.
    pub exposure_us: f64,
    /// From shutter close to the buffer leaving the sensor, µs, in [500, 100 000]: the
    /// real sensor's processing, and here the time the pose stream needs to deliver the
    /// sample after the acquisition instant (1 ms apart, read every 2–3 ms). Reported in
    /// the link's status, so the host can take it off its stamps. Default 6000.
    pub latency_us: f64,
    /// Rate error of the sensor clock against the host clock, ppm, in [−1000, 1000].
    /// Default 0.
    pub clock_drift_ppm: f64,
    /// Seed of the measurement noise. Default 1.
    pub seed: u64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            model: SensorModel::Sc29xx50,
            points: 1280,
            rate_hz: 2000.0,
            exposure_us: 100.0,
            latency_us: 6000.0,
            clock_drift_ppm: 0.0,
            seed: 1,
        }
    }
}

/// The TCP client of the robot emulator's pose stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotLinkConfig {
    /// Address of the robot emulator's sim link. Default `127.0.0.1:5999`.
    pub addr: String,
    /// Wait before reconnecting a dropped or refused link, ms, in [10, 60 000]. Default 500.
    pub reconnect_ms: u64,
    /// Largest time between the two samples a pose is interpolated from, ms, in [1, 1000]:
    /// farther apart (samples were lost, or the link was down between them) the pose is
    /// stale and no profile is acquired. Default 20.
    pub max_sample_gap_ms: u64,
}

impl Default for RobotLinkConfig {
    fn default() -> Self {
        RobotLinkConfig {
            addr: "127.0.0.1:5999".into(),
            reconnect_ms: 500,
            max_sample_gap_ms: 20,
        }
    }
}

fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), EmulatorError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(EmulatorError::Config(format!(
            "{field} = {v} is outside [{lo}, {hi}]"
        )))
    }
}

impl EmulatorConfig {
    /// Parses a configuration file's text and checks every value.
    pub fn from_toml_str(text: &str) -> Result<Self, EmulatorError> {
        let config: EmulatorConfig =
            toml::from_str(text).map_err(|e| EmulatorError::Config(e.to_string()))?;
        config.check()?;
        Ok(config)
    }

    /// Checks every value against its documented range.
    pub fn check(&self) -> Result<(), EmulatorError> {
        let s = &self.sensor;
        check_points_per_profile(s.points)
            .map_err(|e| EmulatorError::Config(format!("sensor.points: {e}")))?;
        check_rate(s.rate_hz).map_err(|e| EmulatorError::Config(format!("sensor.rate_hz: {e}")))?;
        in_range("sensor.exposure_us", s.exposure_us, 10.0, 10_000.0)?;
        in_range("sensor.latency_us", s.latency_us, 500.0, 100_000.0)?;
        in_range("sensor.clock_drift_ppm", s.clock_drift_ppm, -1000.0, 1000.0)?;
        in_range("gige.retain_mb", self.gige.retain_mb, 1.0, 512.0)?;
        let r = &self.robot;
        in_range("robot.reconnect_ms", r.reconnect_ms as f64, 10.0, 60_000.0)?;
        in_range(
            "robot.max_sample_gap_ms",
            r.max_sample_gap_ms as f64,
            1.0,
            1000.0,
        )?;
        Ok(())
    }

    pub(crate) fn exposure_ns(&self) -> u64 {
        (self.sensor.exposure_us * 1e3).round() as u64
    }

    pub(crate) fn latency(&self) -> Duration {
        Duration::from_nanos((self.sensor.latency_us * 1e3).round() as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_file_is_the_documented_default() {
        let c = EmulatorConfig::from_toml_str("").unwrap();
        assert_eq!(c, EmulatorConfig::default());
        assert_eq!(c.sensor.points, 1280);
        assert_eq!(c.robot.addr, "127.0.0.1:5999");
        // The default mount is the synth scene paths' mount.
        let m = layerguard_synth::sensor_mount(30.0, 85.0);
        assert!((c.mount.translation.vector - m.translation.vector).norm() < 1e-12);
        assert!(c.mount.rotation.angle_to(&m.rotation) < 1e-12);
    }

    #[test]
    fn the_example_file_parses() {
        let text = include_str!("../profiler-emulator.toml");
        let c = EmulatorConfig::from_toml_str(text).unwrap();
        assert_eq!(c.listen.port(), DEFAULT_PORT);
        let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(&c.scene);
        assert!(scene.exists(), "{} is missing", scene.display());
    }

    #[test]
    fn typos_and_bad_values_fail_with_a_clear_error() {
        for (text, needle) in [
            ("[sensor]\npoints = 1000\n", "sensor.points"),
            ("[sensor]\nrate_hz = 5000.0\n", "sensor.rate_hz"),
            ("[sensor]\nexposure_us = 0.0\n", "sensor.exposure_us"),
            ("[sensor]\npoint = 1280\n", "unknown field"),
            (
                "[robot]\nmax_sample_gap_ms = 0\n",
                "robot.max_sample_gap_ms",
            ),
            (
                "[mount]\ntranslation_mm = [0.0, 0.0, 0.0]\nquaternion_wxyz = [2.0, 0.0, 0.0, 0.0]\n",
                "quaternion",
            ),
        ] {
            let err = EmulatorConfig::from_toml_str(text).unwrap_err().to_string();
            assert!(err.contains(needle), "{text:?}: {err}");
        }
    }
}
