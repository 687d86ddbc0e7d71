//! The edge box's own fail-safe. When the link to the analysis server is cut, a pause
//! requested by alerting can never arrive; so robot-io watches the liveliness tokens of the
//! analysis services itself and, when one has been gone for `absent_s` while the laser is
//! on, pauses the robot locally (the same safe steps as a pause command). It fires once
//! per outage and re-arms when every watched service is back; resuming stays an operator
//! action.

use std::collections::BTreeMap;

use serde::Deserialize;

/// The `[fail_safe]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FailSafeConfig {
    /// Pause locally when a watched service is gone while the laser is on (default true).
    pub enabled: bool,
    /// Services whose liveliness tokens must be present (default the analysis side:
    /// cleaning, inspector, alerting).
    pub watch: Vec<String>,
    /// Nothing fires during this time after start, s (default 15).
    pub grace_s: f64,
    /// How long a service may be gone before the pause, s (default 1).
    pub absent_s: f64,
}

impl Default for FailSafeConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            watch: ["cleaning", "inspector", "alerting"]
                .map(String::from)
                .to_vec(),
            grace_s: 15.0,
            absent_s: 1.0,
        }
    }
}

impl FailSafeConfig {
    /// Refuses a section that would silently disable the fail-safe: an empty `watch`, an
    /// empty name, `grace_s` or `absent_s` not finite, negative, or (`absent_s`) zero.
    /// Disabling it takes `enabled = false`.
    pub fn check(&self) -> anyhow::Result<()> {
        if !self.enabled {
            return Ok(());
        }
        if self.watch.is_empty() || self.watch.iter().any(|w| w.trim().is_empty()) {
            anyhow::bail!(
                "fail_safe.watch = {:?} watches nothing: name the services, or set \
                 fail_safe.enabled = false",
                self.watch
            );
        }
        if !(self.grace_s.is_finite() && self.grace_s >= 0.0) {
            anyhow::bail!(
                "fail_safe.grace_s = {} must be a finite number of seconds >= 0",
                self.grace_s
            );
        }
        if !(self.absent_s.is_finite() && self.absent_s > 0.0) {
            anyhow::bail!(
                "fail_safe.absent_s = {} must be a finite number of seconds > 0",
                self.absent_s
            );
        }
        Ok(())
    }
}

/// The watchdog state.
pub struct Watchdog {
    cfg: FailSafeConfig,
    started: u64,
    /// For each watched service: `None` when present, else since when it is gone.
    gone_since: BTreeMap<String, Option<u64>>,
    fired: bool,
}

impl Watchdog {
    /// A watchdog started at `now_ns`; every watched service counts as gone until seen.
    pub fn new(cfg: FailSafeConfig, now_ns: u64) -> Self {
        let gone_since = cfg
            .watch
            .iter()
            .map(|s| (s.clone(), Some(now_ns)))
            .collect();
        Self {
            cfg,
            started: now_ns,
            gone_since,
            fired: false,
        }
    }

    /// A liveliness change.
    pub fn on_liveliness(&mut self, service: &str, alive: bool, now_ns: u64) {
        if let Some(g) = self.gone_since.get_mut(service) {
            *g = if alive { None } else { g.or(Some(now_ns)) };
        }
        if self.gone_since.values().all(Option::is_none) {
            self.fired = false;
        }
    }

    /// Fires again at the next due check: the last pause was not carried out.
    pub fn rearm(&mut self) {
        self.fired = false;
    }

    /// The reason for a fail-safe pause, when one is due now.
    pub fn check(&mut self, now_ns: u64, laser_on: bool) -> Option<String> {
        let s = 1e9;
        if !self.cfg.enabled
            || self.fired
            || !laser_on
            || ((now_ns.saturating_sub(self.started)) as f64) < self.cfg.grace_s * s
        {
            return None;
        }
        let gone: Vec<&str> = self
            .gone_since
            .iter()
            .filter(|(_, g)| {
                g.is_some_and(|t| (now_ns.saturating_sub(t)) as f64 >= self.cfg.absent_s * s)
            })
            .map(|(name, _)| name.as_str())
            .collect();
        if gone.is_empty() {
            return None;
        }
        self.fired = true;
        Some(format!(
            "fail-safe: {} gone while the laser is on",
            gone.join(", ")
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn dog() -> Watchdog {
        let mut w = Watchdog::new(FailSafeConfig::default(), 0);
        for s in ["cleaning", "inspector", "alerting"] {
            w.on_liveliness(s, true, S);
        }
        w
    }

    #[test]
    fn fires_once_per_outage_while_the_laser_is_on() {
        let mut w = dog();
        assert_eq!(w.check(20 * S, true), None, "all present");
        w.on_liveliness("alerting", false, 20 * S);
        assert_eq!(w.check(20 * S + S / 2, true), None, "not gone long enough");
        assert_eq!(
            w.check(22 * S, false),
            None,
            "laser off: nothing to make safe"
        );
        assert!(w.check(22 * S, true).expect("fires").contains("alerting"));
        assert_eq!(w.check(23 * S, true), None, "once per outage");
        w.on_liveliness("alerting", true, 24 * S);
        w.on_liveliness("inspector", false, 30 * S);
        assert!(w.check(32 * S, true).is_some(), "re-armed after recovery");
    }

    #[test]
    fn a_section_that_would_disable_the_fail_safe_silently_is_refused() {
        let bad = |f: fn(&mut FailSafeConfig), field: &str| {
            let mut c = FailSafeConfig::default();
            f(&mut c);
            let e = c.check().expect_err("refused").to_string();
            assert!(e.contains(field), "{e}");
        };
        bad(|c| c.watch.clear(), "fail_safe.watch");
        bad(|c| c.watch.push(" ".into()), "fail_safe.watch");
        bad(|c| c.absent_s = f64::NAN, "fail_safe.absent_s");
        bad(|c| c.absent_s = f64::INFINITY, "fail_safe.absent_s");
        bad(|c| c.absent_s = 0.0, "fail_safe.absent_s");
        bad(|c| c.grace_s = f64::NAN, "fail_safe.grace_s");
        bad(|c| c.grace_s = -1.0, "fail_safe.grace_s");
        assert!(FailSafeConfig::default().check().is_ok());
        let off = FailSafeConfig {
            enabled: false,
            watch: Vec::new(),
            ..FailSafeConfig::default()
        };
        assert!(off.check().is_ok(), "explicitly disabled");
    }

    #[test]
    fn nothing_during_the_start_up_grace_or_when_disabled() {
        let mut w = Watchdog::new(FailSafeConfig::default(), 0);
        assert_eq!(w.check(10 * S, true), None);
        assert!(
            w.check(16 * S, true).is_some(),
            "never seen after the grace: gone"
        );
        let mut off = Watchdog::new(
            FailSafeConfig {
                enabled: false,
                ..FailSafeConfig::default()
            },
            0,
        );
        assert_eq!(off.check(100 * S, true), None);
    }
}
