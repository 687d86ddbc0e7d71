//! The emulator's configuration: a TOML file (`robot-emulator.toml` is the commented
//! example), every field optional with the default documented on it, unknown fields
//! refused. [`Config::check`] validates the values; [`Config::load`] reads and checks.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use layerguard_abb::LoggerFormat;
use layerguard_abb::io::IoTables;
use layerguard_geometry::CellModel;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::path::relative_to;

/// Why a configuration is refused.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Not TOML, or a field unknown or of the wrong type.
    #[error("invalid configuration: {0}")]
    Parse(#[from] toml::de::Error),
    /// A value out of its range.
    #[error("invalid configuration: {field} {reason}")]
    Invalid {
        /// The dotted field name.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// The whole emulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The command server (`SERVER_command.mod`).
    pub command: CommandConfig,
    /// The logger (`LOGGER_raw.mod`, or open_abb `LOGGER.mod`).
    pub logger: LoggerConfig,
    /// The sim link: the pose stream for the profiler emulator (not part of a controller).
    pub sim_link: SimLinkConfig,
    /// Robot, positioner, work object and tool (`layerguard_geometry::CellModel`). Default: the
    /// OpenLMD cell of `CellModel::default()` with its tool turned half a turn about x, so that
    /// the TCP z axis points along the beam, the convention of the tool paths (a printing
    /// pose turns the workpiece z axis down). A `[cell]` table given in the file starts
    /// from `CellModel::default()` field by field: give `tool` with it.
    pub cell: CellModel,
    /// The positioner's axes `[eax_b, eax_c]` (tilt, turn), degrees, held for the whole
    /// job. Default `[0, 0]`.
    pub positioner_deg: [f64; 2],
    /// The controller's IO tables.
    pub io: IoConfig,
    /// The print job the emulated robot runs.
    pub job: JobConfig,
}

impl Default for Config {
    fn default() -> Self {
        let cell = CellModel::beam_down();
        Config {
            command: CommandConfig::default(),
            logger: LoggerConfig::default(),
            sim_link: SimLinkConfig::default(),
            cell,
            positioner_deg: [0.0, 0.0],
            io: IoConfig::default(),
            job: JobConfig::default(),
        }
    }
}

/// The command server.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommandConfig {
    /// Listen address. Default `127.0.0.1:5000` (`serverPort` in `COMMON.sys`).
    pub bind: SocketAddr,
    /// Wait after accepting a client before serving it, ms. Default 500 (`WaitTime 0.5`
    /// in `ServerCreateAndConnect`).
    pub accept_delay_ms: u64,
    /// Run `FullReset` (cancel motion, laser trigger outputs off) when the client goes
    /// away, as the module's error handler does. Default `true`.
    pub reset_on_disconnect: bool,
    /// A second command server, for a planner streaming a job beside robot-io: a
    /// MultiTasking controller running `SERVER_command.mod` in two tasks on two ports, both
    /// feeding the one motion ring. Default none: the stock single server, where the
    /// planner is robot-io's only peer.
    pub planner_bind: Option<SocketAddr>,
}

impl Default for CommandConfig {
    fn default() -> Self {
        CommandConfig {
            bind: SocketAddr::from(([127, 0, 0, 1], 5000)),
            accept_delay_ms: 500,
            reset_on_disconnect: true,
            planner_bind: None,
        }
    }
}

/// The logger.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggerConfig {
    /// Listen address. Default `127.0.0.1:5001` (`loggerPort`).
    pub bind: SocketAddr,
    /// `raw` (`LOGGER_raw.mod`, default) or `text` (open_abb `LOGGER.mod`).
    pub format: LoggerFormat,
    /// Wait after each frame, ms. Default: the module's `loggerWaitTime`, 20 for `raw`,
    /// 10 for `text` (its value for a real controller).
    pub period_ms: Option<u64>,
    /// Wait at task start before serving, ms. Default 1000 (`WaitTime 1` in
    /// `LOGGER_raw.mod`).
    pub start_delay_ms: u64,
    /// Wait after accepting a client, ms. Default 500.
    pub accept_delay_ms: u64,
    /// `IsMechUnitActive(STN1)`: raw frames carry the two positioner axes (32 bytes).
    /// Default `true`.
    pub positioner_active: bool,
}

impl Default for LoggerConfig {
    fn default() -> Self {
        LoggerConfig {
            bind: SocketAddr::from(([127, 0, 0, 1], 5001)),
            format: LoggerFormat::Raw,
            period_ms: None,
            start_delay_ms: 1000,
            accept_delay_ms: 500,
            positioner_active: true,
        }
    }
}

impl LoggerConfig {
    /// The frame period, ms.
    pub fn period_ms(&self) -> u64 {
        self.period_ms.unwrap_or(match self.format {
            LoggerFormat::Raw => 20,
            LoggerFormat::Text => 10,
        })
    }
}

/// The sim link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimLinkConfig {
    /// Listen address. Default `127.0.0.1:5999`.
    pub bind: SocketAddr,
    /// Time between two pose lines, µs, in [100, 100000]. Default 1000.
    pub period_us: u64,
}

impl Default for SimLinkConfig {
    fn default() -> Self {
        SimLinkConfig {
            bind: SocketAddr::from(([127, 0, 0, 1], 5999)),
            period_us: 1000,
        }
    }
}

/// The output tables of codes 85 (group), 86 (analog) and 87 (digital): the position in
/// the list is the index a request names. Default: the stock OpenLMD `SERVER_command.mod`'s
/// (`layerguard_abb::io`), the laser power on the group output `GO_FL_PotenciaLaser1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IoConfig {
    /// The three tables (`group_outputs`, `analog_outputs`, `digital_outputs`).
    #[serde(flatten)]
    pub tables: IoTables,
    /// The group or analog output that sets the laser power. Default
    /// `GO_FL_PotenciaLaser1`.
    pub laser_power: String,
    /// The digital output that switches the laser on. Default `TdoLaserOn`.
    pub laser_on: String,
    /// The laser power output's value at full power. Default 65535 (a 16-bit group).
    pub laser_power_full_scale: f64,
}

impl std::ops::Deref for IoConfig {
    type Target = IoTables;

    fn deref(&self) -> &IoTables {
        &self.tables
    }
}

impl Default for IoConfig {
    fn default() -> Self {
        use layerguard_abb::io;
        IoConfig {
            tables: IoTables::default(),
            laser_power: io::LASER_POWER.into(),
            laser_on: io::LASER_ON.into(),
            laser_power_full_scale: io::GROUP_FULL_SCALE,
        }
    }
}

/// When the job starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobStart {
    /// When the emulator starts.
    Immediately,
    /// When the command server accepts its first client (robot-io is there).
    OnCommandClient,
    /// Never: the robot stands at the path's first pose (for protocol tests).
    Hold,
}

/// The print job: the emulated "print program" switches the laser on, runs the raster
/// path over the scene's part, and switches the laser off at its end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JobConfig {
    /// `immediately`, `on_command_client` (default) or `hold`.
    pub start: JobStart,
    /// Wait after the start event, ms. Default 0.
    pub start_delay_ms: u64,
    /// The laser power output's value while printing, in [0, full scale]. Default 10355:
    /// 950 W (the middle of the paper's Table 2, 850–1050 W) of a 6 kW source on the
    /// 16-bit group output.
    pub laser_power: f64,
    /// The scene file (`layerguard_synth::SceneConfig`, as in `deploy/sim/`) whose part
    /// and `[path]` table give the raster; relative to this config file. Default: none,
    /// the default block and path of `layerguard_synth` (the block of `deploy/sim/`). The
    /// path's speed is the print speed (25 mm/s there; the paper's Table 2: 20–30 mm/s).
    pub scene: Option<PathBuf>,
}

impl Default for JobConfig {
    fn default() -> Self {
        JobConfig {
            start: JobStart::OnCommandClient,
            start_delay_ms: 0,
            laser_power: 10355.0,
            scene: None,
        }
    }
}

fn in_range(field: &'static str, value: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            field,
            reason: format!("is {value}, must be in [{lo}, {hi}]"),
        })
    }
}

impl Config {
    /// Parses a TOML text and checks it.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let config: Config = toml::from_str(text)?;
        config.check()?;
        Ok(config)
    }

    /// Reads a TOML file and checks it.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        let mut config = Self::from_toml_str(&text)?;
        config.job.scene = config.job.scene.map(|scene| relative_to(path, &scene));
        Ok(config)
    }

    /// Checks every value (the scene, and the tool path's reachability, are checked when
    /// the emulator starts).
    pub fn check(&self) -> Result<(), ConfigError> {
        in_range(
            "command.accept_delay_ms",
            self.command.accept_delay_ms as f64,
            0.0,
            60_000.0,
        )?;
        in_range(
            "logger.period_ms",
            self.logger.period_ms() as f64,
            1.0,
            10_000.0,
        )?;
        in_range(
            "logger.start_delay_ms",
            self.logger.start_delay_ms as f64,
            0.0,
            60_000.0,
        )?;
        in_range(
            "logger.accept_delay_ms",
            self.logger.accept_delay_ms as f64,
            0.0,
            60_000.0,
        )?;
        in_range(
            "sim_link.period_us",
            self.sim_link.period_us as f64,
            100.0,
            100_000.0,
        )?;
        for v in self.positioner_deg {
            in_range("positioner_deg", v, -1.0e5, 1.0e5)?;
        }
        let io = &self.io;
        io.tables.check().map_err(|e| ConfigError::Invalid {
            field: e.field,
            reason: e.reason,
        })?;
        if !io.analog_outputs.contains(&io.laser_power)
            && !io.group_outputs.contains(&io.laser_power)
        {
            return Err(ConfigError::Invalid {
                field: "io.laser_power",
                reason: format!(
                    "{} is in neither io.group_outputs nor io.analog_outputs",
                    io.laser_power
                ),
            });
        }
        if !io.digital_outputs.contains(&io.laser_on) {
            return Err(ConfigError::Invalid {
                field: "io.laser_on",
                reason: format!("{} is not in io.digital_outputs", io.laser_on),
            });
        }
        in_range(
            "io.laser_power_full_scale",
            io.laser_power_full_scale,
            1e-6,
            1e6,
        )?;
        in_range(
            "job.start_delay_ms",
            self.job.start_delay_ms as f64,
            0.0,
            3_600_000.0,
        )?;
        in_range(
            "job.laser_power",
            self.job.laser_power,
            0.0,
            io.laser_power_full_scale,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_check_and_an_empty_file_is_the_defaults() {
        let config = Config::from_toml_str("").unwrap();
        assert_eq!(config, Config::default());
        assert_eq!(config.command.bind.port(), 5000);
        assert_eq!(config.logger.bind.port(), 5001);
        assert_eq!(config.logger.period_ms(), 20);
        assert_eq!(config.io.digital_outputs[14], "TdoLaserOn");
        assert_eq!(config.io.digital_outputs[18], "TdoPStartStat");
        assert_eq!(config.io.group_outputs[1], "GO_FL_PotenciaLaser1");
    }

    #[test]
    fn the_commented_example_is_the_defaults() {
        let text = include_str!("../robot-emulator.toml");
        assert_eq!(Config::from_toml_str(text).unwrap(), Config::default());
    }

    #[test]
    fn a_scene_is_found_relative_to_the_config_file() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("robot.toml");
        std::fs::write(&file, "[job]\nscene = \"sim/block.toml\"\n").unwrap();
        let config = Config::load(&file).unwrap();
        assert_eq!(config.job.scene, Some(dir.path().join("sim/block.toml")));
    }

    #[test]
    fn default_tool_points_z_along_the_beam() {
        let common = CellModel::default().tool;
        let ours = Config::default().cell.tool;
        // Same TCP point, z axes opposite.
        assert!((common.translation.vector - ours.translation.vector).norm() < 1e-12);
        let (zc, zo) = (
            common.rotation * layerguard_geometry::Vector3::z(),
            ours.rotation * layerguard_geometry::Vector3::z(),
        );
        assert!((zc + zo).norm() < 1e-12);
    }

    #[test]
    fn typos_and_bad_values_are_refused_with_the_field() {
        for (text, field) in [
            ("[comand]\nbind = \"127.0.0.1:1\"\n", "comand"),
            ("[job]\nspeed = 3\n", "speed"),
            ("[job]\nscene = 3\n", "scene"),
            ("positioner_deg = [nan, 0.0]\n", "positioner_deg"),
            ("[io]\nlaser_on = \"DoNothing\"\n", "io.laser_on"),
            (
                "[io]\nanalog_outputs = [\"A\", \"A\"]\nlaser_power = \"A\"\n",
                "io.analog_outputs",
            ),
            ("[job]\nlaser_power = 70000.0\n", "job.laser_power"),
            ("[logger]\nformat = \"binary\"\n", "binary"),
            ("[sim_link]\nperiod_us = 10\n", "sim_link.period_us"),
        ] {
            let err = Config::from_toml_str(text).unwrap_err().to_string();
            assert!(err.contains(field), "{text:?}: {err}");
        }
    }
}
