//! The cell's IO map: for each safe action, the exact commands robot-io sends to the
//! controller's command server. The default is the stock OpenLMD `aimen_driver`
//! `SERVER_command.mod` (openlmd/aimen, `aimen_driver/rapid/`):
//!
//! | action | commands | outputs |
//! |---|---|---|
//! | laser power 0 | `85 1 0` | group output 1, `GO_FL_PotenciaLaser1` |
//! | laser off | `87 14 0`, `87 18 0` | `TdoLaserOn`, `TdoPStartStat` |
//! | stop | `100` | cancel motion (the module then clears the laser trigger outputs) |
//!
//! A map can only name an output set to zero (or off) by a *forced* output command (85
//! group, 86 analog, 87 digital: executed at once by the command task), or cancel motion
//! (100). The queued forms (95, 96, 97) wait behind the job in the motion ring and are refused,
//! as is every other code and any non-zero value: the config is then refused at start.

use layerguard_abb::Request;
use serde::Deserialize;

use crate::IoConfig;

/// The safe actions as command lines (`"<code> <index> <value>"` or `"100"`), as written in
/// the config's `[io_map]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IoMapConfig {
    /// Laser power to zero. Default `["85 1 0"]` (`GO_FL_PotenciaLaser1`).
    pub laser_power_zero: Vec<String>,
    /// Laser off. Default `["87 14 0", "87 18 0"]` (`TdoLaserOn`, `TdoPStartStat`).
    pub laser_off: Vec<String>,
    /// Stop motion. Default `["100"]`.
    pub stop: Vec<String>,
}

impl Default for IoMapConfig {
    fn default() -> Self {
        let lines = |l: &[&str]| l.iter().map(|s| (*s).to_owned()).collect();
        Self {
            laser_power_zero: lines(&["85 1 0"]),
            laser_off: lines(&["87 14 0", "87 18 0"]),
            stop: lines(&["100"]),
        }
    }
}

/// One checked command of the map, with the name of the output it sets.
#[derive(Debug, Clone, PartialEq)]
pub struct MappedCommand {
    /// What is sent.
    pub request: Request,
    /// The line as configured, for replies and logs (`"85 1 0"`).
    pub text: String,
    /// The output's name in its table, or `"cancel motion"`.
    pub target: String,
}

/// The checked map: every action a non-empty list of safe commands.
#[derive(Debug, Clone, PartialEq)]
pub struct IoMap {
    /// Laser power to zero.
    pub laser_power_zero: Vec<MappedCommand>,
    /// Laser off.
    pub laser_off: Vec<MappedCommand>,
    /// Stop motion.
    pub stop: Vec<MappedCommand>,
}

impl IoMap {
    /// Checks every line of `cfg` against the controller's output tables in `io`.
    pub fn new(cfg: &IoMapConfig, io: &IoConfig) -> anyhow::Result<Self> {
        let action = |name: &str, lines: &[String]| -> anyhow::Result<Vec<MappedCommand>> {
            if lines.is_empty() {
                anyhow::bail!("io_map.{name} is empty: every safe action needs its commands");
            }
            lines
                .iter()
                .map(|line| {
                    parse_line(line, io)
                        .map_err(|e| anyhow::anyhow!("io_map.{name}: {line:?}: {e}"))
                })
                .collect()
        };
        let map = Self {
            laser_power_zero: action("laser_power_zero", &cfg.laser_power_zero)?,
            laser_off: action("laser_off", &cfg.laser_off)?,
            stop: action("stop", &cfg.stop)?,
        };
        if !map.stop.iter().any(|c| c.request == Request::CancelMotion) {
            anyhow::bail!("io_map.stop must cancel motion (\"100\")");
        }
        Ok(map)
    }
}

/// One line of the map: a forced output set to zero or off, or cancel motion.
fn parse_line(line: &str, io: &IoConfig) -> Result<MappedCommand, String> {
    let fields: Vec<&str> = line.split_whitespace().collect();
    let text = fields.join(" ");
    let number = |s: &str, what: &str| {
        s.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("the {what} {s:?} is not a number"))
    };
    let Some((&code, params)) = fields.split_first() else {
        return Err("an empty command".into());
    };
    let code: u16 = code
        .parse()
        .map_err(|_| format!("the code {code:?} is not an instruction code"))?;
    if code == 100 {
        return if params.is_empty() {
            Ok(MappedCommand {
                request: Request::CancelMotion,
                text,
                target: "cancel motion".into(),
            })
        } else {
            Err("cancel motion (100) takes no parameters".into())
        };
    }
    let (table, kind) = match code {
        85 => (&io.group_outputs, "group"),
        86 => (&io.analog_outputs, "analog"),
        87 => (&io.digital_outputs, "digital"),
        95..=97 => {
            return Err(format!(
                "{code} is a queued output: it waits behind the job in the motion ring; \
                 a safe action must use the forced form {}",
                code - 10
            ));
        }
        _ => {
            return Err(format!(
                "code {code} is not a safe command: only forced outputs set to 0 (85 group, \
                 86 analog, 87 digital) and cancel motion (100)"
            ));
        }
    };
    let [index, value] = params else {
        return Err(format!(
            "code {code} takes two parameters, the output's index and 0"
        ));
    };
    let index = number(index, "index")?;
    let value = number(value, "value")?;
    if value != 0.0 {
        return Err(format!(
            "sets the {kind} output to {value}: a safe action can only set an output to 0 (off)"
        ));
    }
    let target = (index.fract() == 0.0 && index >= 0.0)
        .then(|| table.get(index as usize))
        .flatten()
        .ok_or_else(|| format!("index {index} is not in the {kind} output table {table:?}"))?;
    let index = u8::try_from(index as usize).map_err(|_| format!("index {index} is too large"))?;
    let request = match code {
        85 => Request::ForceGroupOutput { index, value: 0 },
        86 => Request::ForceAnalogOutput { index, value: 0.0 },
        _ => Request::ForceDigitalOutput { index, on: false },
    };
    Ok(MappedCommand {
        request,
        text,
        target: target.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(laser_power_zero: &[&str], laser_off: &[&str], stop: &[&str]) -> anyhow::Result<IoMap> {
        let lines = |l: &[&str]| l.iter().map(|s| (*s).to_owned()).collect();
        IoMap::new(
            &IoMapConfig {
                laser_power_zero: lines(laser_power_zero),
                laser_off: lines(laser_off),
                stop: lines(stop),
            },
            &IoConfig::default(),
        )
    }

    #[test]
    fn the_default_is_the_stock_aimen_driver_map() {
        let m = IoMap::new(&IoMapConfig::default(), &IoConfig::default()).expect("map");
        let targets = |c: &[MappedCommand]| c.iter().map(|c| c.target.clone()).collect::<Vec<_>>();
        assert_eq!(targets(&m.laser_power_zero), ["GO_FL_PotenciaLaser1"]);
        assert_eq!(targets(&m.laser_off), ["TdoLaserOn", "TdoPStartStat"]);
        assert_eq!(m.stop[0].request, Request::CancelMotion);
        let bytes: Vec<Vec<u8>> = m
            .laser_power_zero
            .iter()
            .chain(&m.laser_off)
            .chain(&m.stop)
            .map(|c| c.request.encode().expect("encode"))
            .collect();
        assert_eq!(
            bytes,
            [
                b"85 1 0 #".to_vec(),
                b"87 14 0 #".to_vec(),
                b"87 18 0 #".to_vec(),
                b"100 #".to_vec()
            ]
        );
    }

    #[test]
    fn a_map_that_is_not_safe_is_refused_with_the_reason() {
        let refused = |power: &[&str], off: &[&str], stop: &[&str], why: &str| {
            let e = map(power, off, stop).expect_err("refused").to_string();
            assert!(e.contains(why), "{e}");
        };
        refused(&["95 1 0"], &["87 14 0"], &["100"], "queued output");
        refused(&["85 1 0"], &["97 14 0"], &["100"], "queued output");
        refused(
            &["85 1 500"],
            &["87 14 0"],
            &["100"],
            "can only set an output to 0",
        );
        refused(
            &["85 1 0"],
            &["87 14 1"],
            &["100"],
            "can only set an output to 0",
        );
        refused(&["85 1 NaN"], &["87 14 0"], &["100"], "not a number");
        refused(
            &["85 9 0"],
            &["87 14 0"],
            &["100"],
            "not in the group output table",
        );
        refused(
            &["86 0.5 0"],
            &["87 14 0"],
            &["100"],
            "not in the analog output table",
        );
        refused(
            &["85 1 0"],
            &["1 0 0 0 1 0 0 0"],
            &["100"],
            "not a safe command",
        );
        refused(&["85 1 0"], &["87 14 0"], &["100 1"], "takes no parameters");
        refused(&["85 1"], &["87 14 0"], &["100"], "two parameters");
        refused(&[], &["87 14 0"], &["100"], "laser_power_zero is empty");
        refused(
            &["85 1 0"],
            &["87 14 0"],
            &["87 14 0"],
            "must cancel motion",
        );
    }

    #[test]
    fn a_cell_wired_like_the_first_emulator_maps_onto_its_analog_output() {
        let io = IoConfig {
            tables: layerguard_abb::io::IoTables {
                analog_outputs: vec!["AoLaserPower".into(), "AoGTV_ExternMassflow".into()],
                ..Default::default()
            },
            ..IoConfig::default()
        };
        let lines = |l: &[&str]| l.iter().map(|s| (*s).to_owned()).collect();
        let m = IoMap::new(
            &IoMapConfig {
                laser_power_zero: lines(&["86 0 0"]),
                laser_off: lines(&["87 14 0"]),
                stop: lines(&["100"]),
            },
            &io,
        )
        .expect("map");
        assert_eq!(m.laser_power_zero[0].target, "AoLaserPower");
    }
}
