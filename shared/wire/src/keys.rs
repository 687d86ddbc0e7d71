//! Key expressions. Every key of layerguard is `layerguard/<cell>/<topic>`; the cell id is in
//! every key so one analysis server can serve several cells. No key is built by hand
//! anywhere else.
//!
//! A [`Topic`] names one stream of the data flow: its place under the cell, the label its
//! metrics carry, and (as its type) the message it carries. The inboxes and publishers of
//! `layerguard-runtime` take one, so a key, its label and its message type cannot disagree.

use std::fmt;
use std::marker::PhantomData;

use crate::msg;

/// One stream of the data flow, carrying messages `M`.
pub struct Topic<M> {
    path: &'static str,
    label: &'static str,
    _m: PhantomData<fn() -> M>,
}

impl<M> Clone for Topic<M> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<M> Copy for Topic<M> {}

impl<M> fmt::Debug for Topic<M> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Topic({})", self.path)
    }
}

impl<M> Topic<M> {
    const fn new(path: &'static str, label: &'static str) -> Self {
        Self {
            path,
            label,
            _m: PhantomData,
        }
    }

    /// Its key in `cell`.
    pub fn key(&self, cell: &CellId) -> String {
        cell.key(self.path)
    }

    /// The `topic` label of its metrics.
    pub fn label(&self) -> &'static str {
        self.label
    }
}

/// `robot/state`: [`msg::RobotState`] from robot-io.
pub const ROBOT_STATE: Topic<msg::RobotState> = Topic::new("robot/state", "robot_state");
/// `robot/command`: [`msg::RobotCommand`], safe commands only, from alerting.
pub const ROBOT_COMMAND: Topic<msg::RobotCommand> = Topic::new("robot/command", "robot_command");
/// `robot/reply`: [`msg::CommandReply`] from robot-io.
pub const ROBOT_REPLY: Topic<msg::CommandReply> = Topic::new("robot/reply", "robot_reply");
/// `profiler/profile`: [`msg::Profile`] in the sensor frame.
pub const PROFILE: Topic<msg::Profile> = Topic::new("profiler/profile", "profile");
/// `cloud/workpiece`: [`msg::CloudChunk`] in the workpiece frame.
pub const CLOUD_WORKPIECE: Topic<msg::CloudChunk> =
    Topic::new("cloud/workpiece", "cloud_workpiece");
/// `cloud/segmented`: [`msg::SegmentedWindow`] from cleaning.
pub const CLOUD_SEGMENTED: Topic<msg::SegmentedWindow> =
    Topic::new("cloud/segmented", "cloud_segmented");
/// `defects/report`: [`msg::DefectReport`] from the inspector.
pub const DEFECT_REPORT: Topic<msg::DefectReport> = Topic::new("defects/report", "defect_report");
/// `alerts`: [`msg::Alert`] from alerting.
pub const ALERTS: Topic<msg::Alert> = Topic::new("alerts", "alerts");

/// A key `layerguard/<cell>/<path>` as its cell id and path; `None` for a key of another
/// tree.
pub fn split(key: &str) -> Option<(&str, &str)> {
    key.strip_prefix(ROOT)?.strip_prefix('/')?.split_once('/')
}

/// Why a cell id was refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum CellError {
    /// The id is empty or longer than 64 bytes.
    #[error("cell id must be 1 to 64 characters long, got {0}")]
    Length(usize),
    /// The id has a character that is not `a-z A-Z 0-9 - _`.
    #[error("cell id {0:?} may only contain letters, digits, '-' and '_'")]
    Character(String),
}

/// A validated cell id: a single key-expression chunk with no wildcard or separator.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct CellId(String);

impl CellId {
    /// Validates `id`.
    pub fn new(id: &str) -> Result<Self, CellError> {
        if id.is_empty() || id.len() > 64 {
            return Err(CellError::Length(id.len()));
        }
        if !id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(CellError::Character(id.to_owned()));
        }
        Ok(Self(id.to_owned()))
    }

    /// The id.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    fn key(&self, topic: &str) -> String {
        format!("{ROOT}/{}/{topic}", self.0)
    }

    /// `**`: every key of this cell (what a recorder subscribes to).
    pub fn all(&self) -> String {
        self.key("**")
    }

    /// The key of `path` in this cell: a key taken from a recording, replayed into this cell
    /// (with [`split`]).
    pub fn at(&self, path: &str) -> String {
        self.key(path)
    }

    /// The key of [`ROBOT_STATE`].
    pub fn robot_state(&self) -> String {
        ROBOT_STATE.key(self)
    }

    /// The key of [`ROBOT_COMMAND`].
    pub fn robot_command(&self) -> String {
        ROBOT_COMMAND.key(self)
    }

    /// The key of [`ROBOT_REPLY`].
    pub fn robot_reply(&self) -> String {
        ROBOT_REPLY.key(self)
    }

    /// The key of [`PROFILE`].
    pub fn profile(&self) -> String {
        PROFILE.key(self)
    }

    /// The key of [`CLOUD_WORKPIECE`].
    pub fn cloud_workpiece(&self) -> String {
        CLOUD_WORKPIECE.key(self)
    }

    /// The key of [`CLOUD_SEGMENTED`].
    pub fn cloud_segmented(&self) -> String {
        CLOUD_SEGMENTED.key(self)
    }

    /// The key of [`DEFECT_REPORT`].
    pub fn defect_report(&self) -> String {
        DEFECT_REPORT.key(self)
    }

    /// The key of [`ALERTS`].
    pub fn alerts(&self) -> String {
        ALERTS.key(self)
    }

    /// `health/<service>`: the liveliness token of a running service.
    pub fn health(&self, service: &str) -> String {
        self.key(&format!("health/{service}"))
    }

    /// `health/*`: every liveliness token of this cell.
    pub fn health_all(&self) -> String {
        self.key("health/*")
    }

    /// The service name of a `health/<service>` key of this cell, if it is one.
    pub fn service_of_health_key<'a>(&self, key: &'a str) -> Option<&'a str> {
        let prefix = self.key("health/");
        key.strip_prefix(prefix.as_str())
            .filter(|s| !s.is_empty() && !s.contains('/'))
    }
}

impl fmt::Display for CellId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// The first chunk of every key.
pub const ROOT: &str = "layerguard";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_carry_the_cell() {
        let c = CellId::new("cell-7").expect("valid");
        assert_eq!(c.profile(), "layerguard/cell-7/profiler/profile");
        assert_eq!(c.health("inspector"), "layerguard/cell-7/health/inspector");
        assert_eq!(
            c.service_of_health_key("layerguard/cell-7/health/inspector"),
            Some("inspector")
        );
        assert_eq!(
            c.service_of_health_key("layerguard/cell-8/health/inspector"),
            None
        );
        assert_eq!(
            split("layerguard/cell-7/cloud/segmented"),
            Some(("cell-7", "cloud/segmented"))
        );
        assert_eq!(split("layerguardx/cell-7/alerts"), None);
        assert_eq!(c.at("alerts"), c.alerts());
        assert_eq!(c.all(), "layerguard/cell-7/**");
    }

    #[test]
    fn bad_cell_ids_are_refused() {
        assert_eq!(CellId::new(""), Err(CellError::Length(0)));
        assert!(matches!(CellId::new("a/b"), Err(CellError::Character(_))));
        assert!(matches!(CellId::new("a*"), Err(CellError::Character(_))));
        assert!(matches!(CellId::new("$x"), Err(CellError::Character(_))));
    }
}
