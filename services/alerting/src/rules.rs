//! The alerting core: a synchronous state machine from reports, replies, robot state and
//! liveliness to alerts and pause commands. It never touches Zenoh.
//!
//! - **Defects.** A window counts when its class has a severity and its defect area reaches
//!   `min_area_mm2`. After `consecutive_windows` counted windows in a row — or as soon as the
//!   area summed over the run reaches `area_trigger_mm2` — an episode starts: one alert, and a
//!   pause if the severity reaches `pause_at`. The episode ends after `clear_windows` clean
//!   windows in a row (hysteresis); a new episode of the same class within `cooldown_s` of the
//!   last alert raises no new alert (one defect, one alert).
//! - **Pause.** `Pause` is sent, then re-sent every `retry_ms` with the same id until robot-io
//!   replies OK; past `deadline_s` a `PauseNotAcknowledged` alert is raised, once, and the
//!   re-sending goes on: a robot-io that died and is started again by its supervisor
//!   executes the pause then.
//! - **Pipeline.** Every watched service must hold its liveliness token and the inspector must
//!   report at least every `max_report_silence_s` while the laser is on. A missing one raises
//!   `PipelineDown` (critical while the laser is on) and, with `fail_safe_pause`, pauses;
//!   when all are back, `PipelineUp`.
//! - **Nothing in view.** A report of a window with no part top (`surface_points` 0: the line
//!   past the part, out of range) shows the pipeline alive but judges nothing: it neither
//!   counts as a clean window nor breaks a run of defect windows. When the laser has been on
//!   for `max_blind_s` with nothing in view, one `NoSurface` warning is raised: what is
//!   deposited then goes uninspected. It does not pause (the overrun past a part's end is
//!   blind by design); a part top in view again ends the episode.

use std::collections::BTreeMap;

use layerguard_wire::msg::{
    AlertKind, CommandReply, DefectClass, DefectReport, Motion, RobotState, SafeCommand, Severity,
};
use serde::Deserialize;

/// Severity of each defect class; `None` ignores the class.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClassSeverity {
    /// Bulges (default critical).
    pub bulge: Option<Severity>,
    /// Dents (default critical).
    pub dent: Option<Severity>,
    /// Wavy layers (default critical).
    pub wavy: Option<Severity>,
}

impl Default for ClassSeverity {
    fn default() -> Self {
        Self {
            bulge: Some(Severity::Critical),
            dent: Some(Severity::Critical),
            wavy: Some(Severity::Critical),
        }
    }
}

impl ClassSeverity {
    fn of(&self, class: DefectClass) -> Option<Severity> {
        match class {
            DefectClass::None => None,
            DefectClass::Bulge => self.bulge,
            DefectClass::Dent => self.dent,
            DefectClass::Wavy => self.wavy,
        }
    }
}

/// The rules (`[rules]` in the config).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rules {
    /// Severity per class.
    pub severity: ClassSeverity,
    /// Severity from which a defect pauses the process (default critical).
    pub pause_at: Severity,
    /// Counted defect windows in a row before acting (default 1).
    pub consecutive_windows: u32,
    /// Defect area a window needs to count, mm² (default 0).
    pub min_area_mm2: f64,
    /// Act at once when the area summed over the run reaches this, mm² (default: off).
    pub area_trigger_mm2: Option<f64>,
    /// Clean windows in a row that end an episode (default 3).
    pub clear_windows: u32,
    /// No second alert for the same class within this time, s (default 30).
    pub cooldown_s: f64,
    /// Pause retries.
    pub pause: PauseRules,
    /// Pipeline watch.
    pub watch: WatchRules,
}

impl Default for Rules {
    fn default() -> Self {
        Self {
            severity: ClassSeverity::default(),
            pause_at: Severity::Critical,
            consecutive_windows: 1,
            min_area_mm2: 0.0,
            area_trigger_mm2: None,
            clear_windows: 3,
            cooldown_s: 30.0,
            pause: PauseRules::default(),
            watch: WatchRules::default(),
        }
    }
}

/// Retrying the pause.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PauseRules {
    /// Interval between sends, ms (default 200).
    pub retry_ms: f64,
    /// Time for robot-io to acknowledge, s (default 2).
    pub deadline_s: f64,
}

impl Default for PauseRules {
    fn default() -> Self {
        Self {
            retry_ms: 200.0,
            deadline_s: 2.0,
        }
    }
}

/// Watching the pipeline.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchRules {
    /// Services whose liveliness token must be present (default the five pipeline stages).
    pub services: Vec<String>,
    /// Nothing is declared down during this time after start, s (default 15).
    pub startup_grace_s: f64,
    /// Longest time without a defect report while the laser is on, s (default 5; 0 is off).
    pub max_report_silence_s: f64,
    /// Pause when the pipeline is down while the laser is on (default true).
    pub fail_safe_pause: bool,
    /// Longest time with the laser on and no part top in view before a `NoSurface` warning,
    /// s (default 10; 0 is off).
    pub max_blind_s: f64,
}

impl Default for WatchRules {
    fn default() -> Self {
        Self {
            services: [
                "robot-io",
                "profiler",
                "pose-fusion",
                "cleaning",
                "inspector",
            ]
            .map(String::from)
            .to_vec(),
            startup_grace_s: 15.0,
            max_report_silence_s: 5.0,
            fail_safe_pause: true,
            max_blind_s: 10.0,
        }
    }
}

/// Rules that failed their check.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("invalid alerting rule {0}")]
pub struct RuleError(String);

/// Rules that passed [`Rules::check`].
pub type ValidRules = layerguard_params::Valid<Rules>;

impl Rules {
    /// Validates the rules.
    pub fn check(self) -> Result<ValidRules, RuleError> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(RuleError(format!("{name} = {v}: must be > 0")))
            }
        };
        let non_neg = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(RuleError(format!("{name} = {v}: must be >= 0")))
            }
        };
        if self.consecutive_windows == 0 {
            return Err(RuleError(
                "consecutive_windows = 0: must be at least 1".into(),
            ));
        }
        if self.clear_windows == 0 {
            return Err(RuleError("clear_windows = 0: must be at least 1".into()));
        }
        non_neg("min_area_mm2", self.min_area_mm2)?;
        if let Some(a) = self.area_trigger_mm2 {
            pos("area_trigger_mm2", a)?;
        }
        non_neg("cooldown_s", self.cooldown_s)?;
        pos("pause.retry_ms", self.pause.retry_ms)?;
        pos("pause.deadline_s", self.pause.deadline_s)?;
        non_neg("watch.startup_grace_s", self.watch.startup_grace_s)?;
        non_neg(
            "watch.max_report_silence_s",
            self.watch.max_report_silence_s,
        )?;
        non_neg("watch.max_blind_s", self.watch.max_blind_s)?;
        Ok(layerguard_params::Valid::checked(self))
    }
}

/// What the core asks the service to do.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Publish an alert.
    Alert {
        /// Severity.
        severity: Severity,
        /// What it is about.
        kind: AlertKind,
        /// One sentence.
        message: String,
    },
    /// Send a command (a retry keeps its id).
    Command {
        /// Command id.
        id: u64,
        /// What.
        command: SafeCommand,
        /// Why.
        reason: String,
    },
}

struct PendingPause {
    id: u64,
    first_sent: u64,
    last_sent: u64,
    reason: String,
    /// `PauseNotAcknowledged` was raised.
    overdue: bool,
}

/// The alerting state machine.
pub struct Alerter {
    rules: ValidRules,
    started: u64,
    run_windows: u32,
    run_area: f64,
    active: bool,
    clean_run: u32,
    last_alert: BTreeMap<&'static str, u64>,
    pending: Option<PendingPause>,
    next_id: u64,
    paused: bool,
    laser_on: bool,
    alive: BTreeMap<String, bool>,
    last_report: Option<u64>,
    down: bool,
    /// Since when the laser has been on with no part top in view.
    blind_since: Option<u64>,
    blind_alerted: bool,
}

const S: f64 = 1e9;

impl Alerter {
    /// A core with checked `rules`, started at `now_ns`.
    pub fn new(rules: ValidRules, now_ns: u64) -> Self {
        let alive = rules
            .watch
            .services
            .iter()
            .map(|s| (s.clone(), false))
            .collect();
        Self {
            rules,
            started: now_ns,
            run_windows: 0,
            run_area: 0.0,
            active: false,
            clean_run: 0,
            last_alert: BTreeMap::new(),
            pending: None,
            // Ids are drawn at random (see `request_pause`); this only counts requests.
            next_id: now_ns,
            paused: false,
            laser_on: false,
            alive,
            last_report: None,
            down: false,
            blind_since: None,
            blind_alerted: false,
        }
    }

    /// True while the robot is paused by an acknowledged command of ours.
    pub fn paused(&self) -> bool {
        self.paused
    }

    /// True while the pipeline is declared down.
    pub fn pipeline_down(&self) -> bool {
        self.down
    }

    /// Last known laser state.
    pub fn laser_on(&self) -> bool {
        self.laser_on
    }

    /// A defect report.
    pub fn on_report(&mut self, r: &DefectReport, now: u64) -> Vec<Action> {
        self.last_report = Some(now);
        if r.surface_points == 0 {
            if self.laser_on {
                self.blind_since.get_or_insert(now);
            }
            return Vec::new();
        }
        self.blind_since = None;
        self.blind_alerted = false;
        // Regions cut off by the window's newest line are seen whole in a later window:
        // decide on the whole ones, so the location reported is the defect's, and the pause
        // comes after the defect was scanned.
        if !r.regions.is_empty() && r.regions.iter().all(|d| d.truncated) {
            return Vec::new();
        }
        let whole: Vec<_> = r.regions.iter().filter(|d| !d.truncated).cloned().collect();
        let area: f64 = whole.iter().map(|d| d.area_mm2).sum();
        let severity = self.rules.severity.of(r.class);
        let counts = severity.is_some() && area >= self.rules.min_area_mm2;
        if !counts {
            // A clean window breaks the run at once; the episode ends only after
            // `clear_windows` of them (hysteresis).
            self.clean_run += 1;
            self.run_windows = 0;
            self.run_area = 0.0;
            if self.clean_run >= self.rules.clear_windows {
                self.active = false;
            }
            return Vec::new();
        }
        self.clean_run = 0;
        self.run_windows += 1;
        self.run_area += area;
        let triggered = self.run_windows >= self.rules.consecutive_windows
            || self
                .rules
                .area_trigger_mm2
                .is_some_and(|a| self.run_area >= a);
        if !triggered || self.active {
            return Vec::new();
        }
        self.active = true;
        let Some(severity) = severity else {
            return Vec::new();
        };
        let mut actions = Vec::new();
        let class = r.class.name();
        let cooled = self
            .last_alert
            .get(class)
            .is_none_or(|&t| (now.saturating_sub(t) as f64) >= self.rules.cooldown_s * S);
        if cooled {
            self.last_alert.insert(class, now);
            let at = whole
                .iter()
                .max_by(|a, b| a.area_mm2.total_cmp(&b.area_mm2))
                .map(|d| {
                    format!(
                        " at ({:.1}, {:.1}, {:.2}) mm",
                        d.centroid[0], d.centroid[1], d.centroid[2]
                    )
                })
                .unwrap_or_default();
            actions.push(Action::Alert {
                severity,
                kind: AlertKind::Defect {
                    class: r.class,
                    window: r.window,
                    layer: r.layer,
                    regions: whole.clone(),
                },
                message: format!(
                    "{} defect in window {}, layer {}{at}: {} region(s), {area:.1} mm².",
                    capitalised(class),
                    r.window,
                    r.layer,
                    whole.len()
                ),
            });
        }
        if severity >= self.rules.pause_at {
            actions.extend(self.request_pause(
                now,
                format!("{class} defect in window {} (layer {})", r.window, r.layer),
            ));
        }
        actions
    }

    /// robot-io's reply to a command.
    pub fn on_reply(&mut self, r: &CommandReply) -> Vec<Action> {
        let Some(p) = &self.pending else {
            return Vec::new();
        };
        if r.command_id != p.id {
            return Vec::new();
        }
        if r.ok {
            let reason = p.reason.clone();
            self.pending = None;
            self.paused = true;
            return vec![Action::Alert {
                severity: Severity::Critical,
                kind: AlertKind::Paused {
                    command_id: r.command_id,
                },
                message: format!(
                    "Process paused for {reason}; the controller replied: {}.",
                    r.detail
                ),
            }];
        }
        Vec::new()
    }

    /// A robot state sample.
    pub fn on_robot_state(&mut self, s: &RobotState) {
        self.laser_on = s.laser_on;
        if !s.laser_on {
            // Blind with the laser off deposits nothing: the clock starts again.
            self.blind_since = None;
        }
        // The operator resumed: a new defect may pause again.
        if s.motion == Motion::Moving && self.pending.is_none() {
            self.paused = false;
        }
    }

    /// A liveliness change of `service`.
    pub fn on_liveliness(&mut self, service: &str, alive: bool) {
        if let Some(a) = self.alive.get_mut(service) {
            *a = alive;
        }
    }

    /// Time passes: retries, the pause deadline, the pipeline watch.
    pub fn tick(&mut self, now: u64) -> Vec<Action> {
        let mut actions = Vec::new();
        if let Some(p) = &mut self.pending {
            if !p.overdue
                && (now.saturating_sub(p.first_sent) as f64) > self.rules.pause.deadline_s * S
            {
                p.overdue = true;
                actions.push(Action::Alert {
                    severity: Severity::Critical,
                    kind: AlertKind::PauseNotAcknowledged { command_id: p.id },
                    message: format!(
                        "The pause for {} was not acknowledged within {} s: stop the cell by hand (it is still being sent).",
                        p.reason, self.rules.pause.deadline_s
                    ),
                });
            }
            if (now.saturating_sub(p.last_sent) as f64) >= self.rules.pause.retry_ms * 1e6 {
                p.last_sent = now;
                actions.push(Action::Command {
                    id: p.id,
                    command: SafeCommand::Pause,
                    reason: p.reason.clone(),
                });
            }
        }
        if (now.saturating_sub(self.started) as f64) < self.rules.watch.startup_grace_s * S {
            return actions;
        }
        let mut missing: Vec<String> = self
            .alive
            .iter()
            .filter(|(_, a)| !**a)
            .map(|(s, _)| s.clone())
            .collect();
        let silence = self.rules.watch.max_report_silence_s;
        let silent = silence > 0.0
            && self.laser_on
            && (now.saturating_sub(self.last_report.unwrap_or(self.started)) as f64) > silence * S;
        if silent {
            missing.push("defect reports (silent)".into());
        }
        if !missing.is_empty() && !self.down {
            self.down = true;
            let severity = if self.laser_on {
                Severity::Critical
            } else {
                Severity::Warning
            };
            actions.push(Action::Alert {
                severity,
                kind: AlertKind::PipelineDown {
                    services: missing.clone(),
                },
                message: format!(
                    "Pipeline down: {} missing while the laser is {}.",
                    missing.join(", "),
                    if self.laser_on { "on" } else { "off" }
                ),
            });
        } else if missing.is_empty() && self.down {
            self.down = false;
            actions.push(Action::Alert {
                severity: Severity::Info,
                kind: AlertKind::PipelineUp,
                message: "Pipeline back: every watched service is present.".into(),
            });
        }
        let blind_s = self.rules.watch.max_blind_s;
        if let Some(since) = self.blind_since {
            let seconds = now.saturating_sub(since) as f64 / S;
            if blind_s > 0.0 && self.laser_on && seconds > blind_s && !self.blind_alerted {
                self.blind_alerted = true;
                actions.push(Action::Alert {
                    severity: Severity::Warning,
                    kind: AlertKind::NoSurface { seconds },
                    message: format!(
                        "No part top in view for {seconds:.0} s with the laser on: what is deposited there goes uninspected."
                    ),
                });
            }
        }
        if self.down && self.laser_on && self.rules.watch.fail_safe_pause && !self.paused {
            actions.extend(
                self.request_pause(now, "fail-safe: pipeline down while the laser is on".into()),
            );
        }
        actions
    }

    fn request_pause(&mut self, now: u64, reason: String) -> Vec<Action> {
        if self.paused || self.pending.is_some() {
            return Vec::new();
        }
        self.next_id += 1;
        // Unpredictable, so no peer can send a command ahead with the id the next pause will
        // carry: SipHash of the count under std's per-process random keys.
        let id = {
            use std::hash::BuildHasher;
            std::collections::hash_map::RandomState::new().hash_one((self.next_id, now))
        };
        self.pending = Some(PendingPause {
            id,
            first_sent: now,
            last_sent: now,
            reason: reason.clone(),
            overdue: false,
        });
        vec![Action::Command {
            id,
            command: SafeCommand::Pause,
            reason,
        }]
    }
}

fn capitalised(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use layerguard_wire::msg::{DefectRegion, Header, Pose, RegionKind};

    const MS: u64 = 1_000_000;
    const T0: u64 = 1_000_000 * MS;

    fn report(window: u64, class: DefectClass, area: f64) -> DefectReport {
        let regions = if class == DefectClass::None {
            Vec::new()
        } else {
            vec![DefectRegion {
                kind: RegionKind::Bulge,
                centroid: [10.0, 20.0, 5.0],
                bbox_min: [9.0, 19.0, 5.0],
                bbox_max: [11.0, 21.0, 5.5],
                points: 100,
                max_deviation_mm: 0.5,
                area_mm2: area,
                truncated: false,
            }]
        };
        DefectReport {
            header: Header {
                stamp_ns: 0,
                seq: window,
            },
            window,
            oldest_stamp_ns: 0,
            class,
            regions,
            plane: [0.0, 0.0, 1.0, -5.0],
            layer: 20,
            model_version: "test".into(),
            identify_ms: 1.0,
            surface_points: 5000,
        }
    }

    /// The report of a window with no part top in view.
    fn nothing_in_view(window: u64) -> DefectReport {
        DefectReport {
            surface_points: 0,
            plane: [0.0; 4],
            layer: 0,
            ..report(window, DefectClass::None, 0.0)
        }
    }

    fn reply(id: u64, ok: bool) -> CommandReply {
        CommandReply {
            header: Header {
                stamp_ns: 0,
                seq: 0,
            },
            command_id: id,
            requester: "alerting".into(),
            ok,
            detail: "1 1".into(),
        }
    }

    fn state(laser_on: bool, motion: Motion) -> RobotState {
        RobotState {
            header: Header {
                stamp_ns: 0,
                seq: 0,
            },
            joints: [0.0; 6],
            positioner: None,
            tcp: Pose {
                translation: [0.0; 3],
                rotation: [1.0, 0.0, 0.0, 0.0],
            },
            motion,
            laser_on,
            laser_power: if laser_on { 0.9 } else { 0.0 },
        }
    }

    fn command_id(actions: &[Action]) -> Option<u64> {
        actions.iter().find_map(|a| match a {
            Action::Command {
                id,
                command: SafeCommand::Pause,
                ..
            } => Some(*id),
            _ => None,
        })
    }

    fn alerts(actions: &[Action]) -> Vec<&AlertKind> {
        actions
            .iter()
            .filter_map(|a| {
                if let Action::Alert { kind, .. } = a {
                    Some(kind)
                } else {
                    None
                }
            })
            .collect()
    }

    #[test]
    fn a_bulge_alerts_once_and_pauses_until_acknowledged() {
        let mut a = Alerter::new(Rules::default().check().expect("rules"), T0);
        let out = a.on_report(&report(1, DefectClass::Bulge, 5.0), T0);
        assert!(matches!(
            alerts(&out)[..],
            [AlertKind::Defect {
                class: DefectClass::Bulge,
                window: 1,
                layer: 20,
                ..
            }]
        ));
        let id = command_id(&out).expect("pause sent");
        assert!(a.tick(T0 + 100 * MS).is_empty(), "no retry before retry_ms");
        assert_eq!(
            command_id(&a.tick(T0 + 250 * MS)),
            Some(id),
            "retried with the same id"
        );
        assert!(
            a.on_reply(&reply(id + 1, true)).is_empty(),
            "another command's reply is ignored"
        );
        let out = a.on_reply(&reply(id, true));
        assert!(matches!(alerts(&out)[..], [AlertKind::Paused { .. }]));
        assert!(a.paused());
        assert!(
            command_id(&a.tick(T0 + 600 * MS)).is_none(),
            "no retry after the ack"
        );
        // The next defect window of the same episode neither alerts nor pauses again.
        assert!(
            a.on_report(&report(2, DefectClass::Bulge, 5.0), T0 + 700 * MS)
                .is_empty()
        );
    }

    #[test]
    fn a_window_with_only_truncated_regions_waits_for_the_whole_defect() {
        let mut a = Alerter::new(Rules::default().check().expect("rules"), T0);
        let mut cut = report(1, DefectClass::Bulge, 5.0);
        cut.regions[0].truncated = true;
        assert!(
            a.on_report(&cut, T0).is_empty(),
            "not yet: the window cut the defect"
        );
        assert!(command_id(&a.on_report(&report(2, DefectClass::Bulge, 5.0), T0)).is_some());
    }

    #[test]
    fn an_unacknowledged_pause_raises_its_own_alert() {
        let mut a = Alerter::new(Rules::default().check().expect("rules"), T0);
        let id = command_id(&a.on_report(&report(1, DefectClass::Dent, 5.0), T0)).expect("pause");
        a.on_reply(&reply(id, false));
        let mut late = Vec::new();
        for k in 1..=12 {
            late.extend(a.tick(T0 + k * 200 * MS));
        }
        let overdue = |x: &Action| matches!(x, Action::Alert { kind: AlertKind::PauseNotAcknowledged { command_id }, severity: Severity::Critical, .. } if *command_id == id);
        assert_eq!(late.iter().filter(|x| overdue(x)).count(), 1, "raised once");
        assert!(!a.paused());
        // Still sent past the deadline, with the same id: a robot-io started again by its
        // supervisor executes it, and its OK is the pause.
        let resent = a.tick(T0 + 30 * 200 * MS);
        assert_eq!(command_id(&resent), Some(id));
        assert!(!resent.iter().any(overdue));
        a.on_reply(&reply(id, true));
        assert!(a.paused());
        assert!(a.tick(T0 + 31 * 200 * MS).is_empty());
    }

    #[test]
    fn consecutive_windows_and_area_gate_the_action() {
        let rules = Rules {
            consecutive_windows: 2,
            min_area_mm2: 1.0,
            ..Rules::default()
        }
        .check()
        .expect("rules");
        let mut a = Alerter::new(rules, T0);
        assert!(
            a.on_report(&report(1, DefectClass::Bulge, 5.0), T0)
                .is_empty(),
            "one window is not enough"
        );
        assert!(
            a.on_report(&report(2, DefectClass::Bulge, 0.5), T0)
                .is_empty(),
            "too small to count"
        );
        assert!(
            a.on_report(&report(3, DefectClass::Bulge, 5.0), T0)
                .is_empty(),
            "the run restarted"
        );
        assert!(command_id(&a.on_report(&report(4, DefectClass::Bulge, 5.0), T0)).is_some());
    }

    #[test]
    fn hysteresis_and_cooldown_make_one_defect_one_alert() {
        let rules = Rules {
            clear_windows: 2,
            cooldown_s: 10.0,
            ..Rules::default()
        }
        .check()
        .expect("rules");
        let mut a = Alerter::new(rules, T0);
        a.on_report(&report(1, DefectClass::Wavy, 5.0), T0);
        a.on_report(&report(2, DefectClass::None, 0.0), T0 + 1000 * MS);
        assert!(
            alerts(&a.on_report(&report(3, DefectClass::Wavy, 5.0), T0 + 2000 * MS)).is_empty(),
            "one clean window does not end the episode"
        );
        a.on_report(&report(4, DefectClass::None, 0.0), T0 + 3000 * MS);
        a.on_report(&report(5, DefectClass::None, 0.0), T0 + 4000 * MS);
        assert!(
            alerts(&a.on_report(&report(6, DefectClass::Wavy, 5.0), T0 + 5000 * MS)).is_empty(),
            "cooldown"
        );
        a.on_report(&report(7, DefectClass::None, 0.0), T0 + 6000 * MS);
        a.on_report(&report(8, DefectClass::None, 0.0), T0 + 7000 * MS);
        assert_eq!(
            alerts(&a.on_report(&report(9, DefectClass::Wavy, 5.0), T0 + 12_000 * MS)).len(),
            1
        );
    }

    #[test]
    fn a_silent_service_while_the_laser_is_on_pauses_and_recovers() {
        let mut a = Alerter::new(Rules::default().check().expect("rules"), T0);
        for s in [
            "robot-io",
            "profiler",
            "pose-fusion",
            "cleaning",
            "inspector",
        ] {
            a.on_liveliness(s, true);
        }
        a.on_robot_state(&state(true, Motion::Moving));
        let t = T0 + 16_000 * MS;
        a.on_report(&report(1, DefectClass::None, 0.0), t);
        assert!(a.tick(t).is_empty(), "all present");
        a.on_liveliness("cleaning", false);
        let out = a.tick(t + 100 * MS);
        assert!(out.iter().any(|x| matches!(x, Action::Alert { kind: AlertKind::PipelineDown { services }, severity: Severity::Critical, .. } if services == &vec!["cleaning".to_string()])));
        let id = command_id(&out).expect("fail-safe pause");
        a.on_reply(&reply(id, true));
        a.on_liveliness("cleaning", true);
        a.on_report(&report(2, DefectClass::None, 0.0), t + 200 * MS);
        assert!(matches!(
            alerts(&a.tick(t + 300 * MS))[..],
            [AlertKind::PipelineUp]
        ));
        assert!(!a.pipeline_down());
    }

    #[test]
    fn windows_with_nothing_in_view_keep_the_pipeline_up_warn_once_and_never_pause() {
        let mut a = Alerter::new(Rules::default().check().expect("rules"), T0);
        for s in &Rules::default().watch.services {
            a.on_liveliness(s, true);
        }
        a.on_robot_state(&state(true, Motion::Moving));
        // 30 s of windows past the part, one every 250 ms, with the laser on: far longer
        // than the 5 s silence limit, and no pause.
        let start = T0 + 16_000 * MS;
        let mut raised = Vec::new();
        for i in 0..120 {
            let t = start + i * 250 * MS;
            a.on_report(&nothing_in_view(i), t);
            raised.extend(a.tick(t + MS));
        }
        assert!(command_id(&raised).is_none(), "{raised:?}");
        assert!(!a.pipeline_down());
        let blind: Vec<_> = alerts(&raised)
            .into_iter()
            .filter(|k| matches!(k, AlertKind::NoSurface { .. }))
            .collect();
        assert_eq!(blind.len(), 1, "{raised:?}");
        let AlertKind::NoSurface { seconds } = blind[0] else {
            unreachable!()
        };
        assert!((10.0..11.0).contains(seconds), "{seconds}");
        // They do not break a run of defect windows: two windows in a row are needed,
        // and a window with nothing in view between them does not reset the count.
        let rules = Rules {
            consecutive_windows: 2,
            ..Rules::default()
        };
        let mut a = Alerter::new(rules.check().expect("rules"), T0);
        a.on_robot_state(&state(true, Motion::Moving));
        assert!(
            a.on_report(&report(1, DefectClass::Bulge, 5.0), T0)
                .is_empty()
        );
        assert!(a.on_report(&nothing_in_view(2), T0 + MS).is_empty());
        let out = a.on_report(&report(3, DefectClass::Bulge, 5.0), T0 + 2 * MS);
        assert!(command_id(&out).is_some(), "{out:?}");
        // And a truly silent inspector still pauses.
        let mut a = Alerter::new(Rules::default().check().expect("rules"), T0);
        for s in &Rules::default().watch.services {
            a.on_liveliness(s, true);
        }
        a.on_robot_state(&state(true, Motion::Moving));
        a.on_report(&nothing_in_view(1), start);
        assert!(command_id(&a.tick(start + 6_000 * MS)).is_some());
    }

    #[test]
    fn nothing_is_down_during_the_start_up_grace() {
        let mut a = Alerter::new(Rules::default().check().expect("rules"), T0);
        a.on_robot_state(&state(true, Motion::Moving));
        assert!(a.tick(T0 + 1000 * MS).is_empty());
        assert!(!a.tick(T0 + 16_000 * MS).is_empty());
    }

    #[test]
    fn bad_rules_are_refused() {
        assert!(
            Rules {
                consecutive_windows: 0,
                ..Rules::default()
            }
            .check()
            .is_err()
        );
        assert!(
            Rules {
                pause: PauseRules {
                    retry_ms: 0.0,
                    deadline_s: 1.0
                },
                ..Rules::default()
            }
            .check()
            .is_err()
        );
    }
}
