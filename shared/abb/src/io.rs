//! The IO tables of the stock OpenLMD `SERVER_command.mod` (openlmd/aimen,
//! `aimen_driver/rapid/`, commit e8d27efa): force group output (85), force analog output
//! (86) and force digital output (87) name an output by its index, the `CASE` of
//! `TEST params{1}` in each instruction (0-based). The queued forms 95, 96 and 97 use the
//! same tables. The controller side (the emulator) and the client side (robot-io) both start
//! from them; the signal types are those of the module's `EIO.cfg`.

/// Group outputs of codes 85 and 95, in index order. `GO_FL_PotenciaLaser1` (16 bits on
/// the laser's FL015 Profibus unit) is the laser power.
pub const GROUP_OUTPUTS: [&str; 4] = [
    "GO_FL_Programa",
    "GO_FL_PotenciaLaser1",
    "GoTPSJobL",
    "TGOPROGRAM_No",
];

/// Analog outputs of codes 86 and 96, in index order: the powder feeder's disk and mass
/// flow (GTV unit), 0–100 logical.
pub const ANALOG_OUTPUTS: [&str; 2] = ["AoGTV_ExternDisk", "AoGTV_ExternMassflow"];

/// Digital outputs of codes 87 and 97, in index order.
pub const DIGITAL_OUTPUTS: [&str; 19] = [
    "doGTV_StartExtern",
    "doGTV_Stop",
    "Do_FL_RedENC",
    "Do_FL_StandByEnc",
    "DoWeldGas",
    "DoRootGas",
    "DoCossJet",
    "doTPSReset",
    "doTPSReady",
    "doTPSOP0",
    "doTPSOP1",
    "doTPSOP2",
    "doTPSWireF",
    "doTPSWeld",
    "TdoLaserOn",
    "TdoExtActiv",
    "TdoStandBy",
    "TdoActLaser",
    "TdoPStartStat",
];

/// The laser power group output.
pub const LASER_POWER: &str = "GO_FL_PotenciaLaser1";

/// The laser-on digital output (the Trudisk's laser on).
pub const LASER_ON: &str = "TdoLaserOn";

/// The laser's program start digital output, set with the beam by `TriggL` moves.
pub const LASER_START: &str = "TdoPStartStat";

/// The laser trigger signal the motion task drives (`TriggL`), outside the 87 table.
pub const LASER_TRIGGER: &str = "Do_FL_RayoLaserEnc";

/// Full scale of a 16-bit group output.
pub const GROUP_FULL_SCALE: f64 = 65535.0;

/// The tables as owned strings, for config defaults.
pub fn names(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| (*s).to_owned()).collect()
}

/// A command server's three output tables, as the `[io]` section of robot-io's and the
/// emulator's configs spells them (flattened into it): the position in a list is the index
/// a request names. Default: the stock module's (above).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct IoTables {
    /// Group outputs (codes 85, 95), in index order.
    pub group_outputs: Vec<String>,
    /// Analog outputs (codes 86, 96): the powder feeder's disk and mass flow by default.
    pub analog_outputs: Vec<String>,
    /// Digital outputs (codes 87, 97). Default: OpenLMD's nineteen, `TdoLaserOn` at 14,
    /// `TdoPStartStat` at 18.
    pub digital_outputs: Vec<String>,
}

impl Default for IoTables {
    fn default() -> Self {
        Self {
            group_outputs: names(&GROUP_OUTPUTS),
            analog_outputs: names(&ANALOG_OUTPUTS),
            digital_outputs: names(&DIGITAL_OUTPUTS),
        }
    }
}

/// A table refused by [`IoTables::check`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field} {reason}")]
pub struct TableError {
    /// The table: `io.group_outputs`, `io.analog_outputs` or `io.digital_outputs`.
    pub field: &'static str,
    /// What is wrong with it.
    pub reason: String,
}

impl IoTables {
    /// Each table has 1 to 256 entries, each a signal name (not empty, no whitespace),
    /// none named twice.
    pub fn check(&self) -> Result<(), TableError> {
        for (field, table) in [
            ("io.group_outputs", &self.group_outputs),
            ("io.analog_outputs", &self.analog_outputs),
            ("io.digital_outputs", &self.digital_outputs),
        ] {
            let invalid = |reason: String| Err(TableError { field, reason });
            if table.is_empty() || table.len() > 256 {
                return invalid(format!("has {} entries, must have 1 to 256", table.len()));
            }
            for (i, name) in table.iter().enumerate() {
                if name.is_empty() || name.contains(char::is_whitespace) {
                    return invalid(format!("entry {i} ({name:?}) is not a signal name"));
                }
                if table[..i].contains(name) {
                    return invalid(format!("names {name} twice"));
                }
            }
        }
        Ok(())
    }
}
