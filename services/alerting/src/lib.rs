//! layerguard-alerting: turns defect reports and pipeline health into alerts, and decides
//! on a pause. It is the only service that sends commands, and the commands it can send only
//! make the process safer (see `layerguard_wire::msg::SafeCommand`).
//!
//! Layout:
//! - [`rules`]: the synchronous core ([`rules::Alerter`]) and its config.
//! - [`run`]: the service: subscriptions to reports, replies, robot state and the liveliness
//!   tokens of the cell, a 50 ms tick for retries and the watch, and the publishers of
//!   `alerts` and `robot/command`.

pub mod rules;

use std::time::Duration;

use layerguard_runtime::net::Flow;
use layerguard_runtime::{HasRuntime, LivelinessWatch, RuntimeConfig, Service};
use layerguard_wire::keys;
use layerguard_wire::msg::{Alert, AlertKind, RobotCommand};
use layerguard_wire::now_ns;
use serde::Deserialize;

use rules::{Action, Alerter, Rules};

/// Service name.
pub const NAME: &str = "alerting";

/// Service config (`deploy/config/alerting.toml` documents every key).
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Shared runtime section.
    pub runtime: RuntimeConfig,
    /// The rules.
    pub rules: Rules,
}

impl HasRuntime for Config {
    fn runtime_mut(&mut self) -> &mut RuntimeConfig {
        &mut self.runtime
    }
}

/// Runs the service until shutdown.
pub async fn run(svc: Service, cfg: Config) -> anyhow::Result<()> {
    let rules = cfg.rules.check()?;
    let watched = rules.watch.services.clone();
    let mut core = Alerter::new(rules, now_ns());

    let m = &svc.metrics;
    let alerts_total = m.counter_vec(
        "alerts_total",
        "Alerts raised, by kind and severity.",
        &["kind", "severity"],
    )?;
    let commands = m.counter(
        "pause_commands_sent_total",
        "Pause commands sent, retries included.",
    )?;
    let acks = m.counter(
        "pause_acknowledged_total",
        "Pauses acknowledged by robot-io.",
    )?;
    let refused = m.counter(
        "command_replies_refused_total",
        "Command replies that were not OK.",
    )?;
    let defects = m.counter_vec(
        "defects_total",
        "Defect windows reported, by class (the layer of the newest is a label of \
         last_defect_timestamp_seconds: one series, not one per layer).",
        &["class"],
    )?;
    let service_up = m.gauge_vec(
        "service_up",
        "1 while a watched service holds its liveliness token.",
        &["service"],
    )?;
    let pipeline_down = m.gauge("pipeline_down", "1 while the pipeline is declared down.")?;
    let paused = m.gauge(
        "paused",
        "1 while the robot is paused by an acknowledged pause.",
    )?;
    let laser_on = m.gauge("laser_on", "Last known laser-on output.")?;
    // One series, the newest defect alert: its labels carry where it is, for the alert
    // annotations (deploy/prometheus/rules.yml, DefectFound) and the dashboard.
    let last_defect = m.gauge_vec(
        "last_defect_timestamp_seconds",
        "Unix time of the newest defect alert; its labels give class, layer, window and the \
         centroid of its largest region in mm.",
        &["class", "layer", "window", "x_mm", "y_mm", "z_mm"],
    )?;
    let pause_latency = m.histogram(
        "pause_latency_seconds",
        "From the newest profile of the window that triggered a pause to its acknowledgement.",
        &[],
    )?;
    let decision_time = m.histogram(
        "decision_seconds",
        "From the arrival of the defect report that triggered a pause to the pause command sent.",
        &[],
    )?;
    for s in &watched {
        service_up.with_label_values(&[s.as_str()]).set(0);
    }

    let mut reports = svc.inbox(keys::DEFECT_REPORT, 256).await?;
    let mut replies = svc.inbox(keys::ROBOT_REPLY, 256).await?;
    let mut states = svc.inbox(keys::ROBOT_STATE, 64).await?;
    let mut alerts = svc.outbox(keys::ALERTS, Flow::Control).await?;
    let mut cmds = svc.outbox(keys::ROBOT_COMMAND, Flow::Control).await?;

    let mut liveliness = LivelinessWatch::declare(&svc.session, &svc.cell).await?;

    let mut tick = tokio::time::interval(Duration::from_millis(50));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    // Newest-profile stamp of the report that caused the pending pause, for the latency metric.
    let mut trigger_stamp: Option<u64> = None;
    // Arrival of the report whose actions hold a pause command, for the decision metric.
    let mut decided_from: Option<u64> = None;

    loop {
        let actions = tokio::select! {
            _ = svc.shutdown.wait() => break,
            r = reports.recv() => {
                let received = now_ns();
                defects.with_label_values(&[r.class.name()]).inc();
                let a = core.on_report(&r, received);
                if a.iter().any(|x| matches!(x, Action::Command { .. })) {
                    trigger_stamp = Some(r.header.stamp_ns);
                    decided_from = Some(received);
                }
                a
            }
            r = replies.recv() => {
                if !r.ok {
                    refused.inc();
                    tracing::warn!("robot-io refused command {}: {}", r.command_id, r.detail);
                }
                let a = core.on_reply(&r);
                if a.iter().any(|x| matches!(x, Action::Alert { kind: AlertKind::Paused { .. }, .. })) {
                    acks.inc();
                    if let Some(t) = trigger_stamp.take() {
                        pause_latency.observe(now_ns().saturating_sub(t) as f64 * 1e-9);
                    }
                }
                a
            }
            s = states.recv() => {
                core.on_robot_state(&s);
                Vec::new()
            }
            Some((service, alive)) = liveliness.changes.recv() => {
                if watched.contains(&service) {
                    service_up.with_label_values(&[service.as_str()]).set(i64::from(alive));
                    if !alive {
                        tracing::warn!("{service} lost its liveliness token.");
                    }
                }
                core.on_liveliness(&service, alive);
                Vec::new()
            }
            _ = tick.tick() => core.tick(now_ns()),
        };
        // The robot first: a pause goes out before the alerts of the same event.
        let mut actions = actions;
        actions.sort_by_key(|a| !matches!(a, Action::Command { .. }));
        for action in actions {
            match action {
                Action::Alert {
                    severity,
                    kind,
                    message,
                } => {
                    let label = match &kind {
                        AlertKind::Defect { .. } => "defect",
                        AlertKind::PauseNotAcknowledged { .. } => "pause_not_acknowledged",
                        AlertKind::Paused { .. } => "paused",
                        AlertKind::PipelineDown { .. } => "pipeline_down",
                        AlertKind::PipelineUp => "pipeline_up",
                        AlertKind::NoSurface { .. } => "no_surface",
                    };
                    alerts_total
                        .with_label_values(&[label, &format!("{severity:?}").to_lowercase()])
                        .inc();
                    tracing::warn!("Alert ({severity:?}): {message}");
                    if let AlertKind::Defect {
                        class,
                        window,
                        layer,
                        regions,
                    } = &kind
                    {
                        let [x, y, z] = regions
                            .iter()
                            .max_by(|a, b| a.area_mm2.total_cmp(&b.area_mm2))
                            .map(|d| d.centroid.map(|c| format!("{c:.1}")))
                            .unwrap_or_else(|| ["".into(), "".into(), "".into()]);
                        last_defect.reset();
                        last_defect
                            .with_label_values(&[
                                class.name(),
                                &layer.to_string(),
                                &window.to_string(),
                                &x,
                                &y,
                                &z,
                            ])
                            .set((now_ns() / 1_000_000_000) as i64);
                    }
                    let alert = Alert {
                        header: alerts.header(now_ns()),
                        severity,
                        kind,
                        message,
                    };
                    alerts.put(&alert).await?;
                }
                Action::Command {
                    id,
                    command,
                    reason,
                } => {
                    commands.inc();
                    tracing::warn!("Requesting {command:?} (command {id}): {reason}.");
                    let msg = RobotCommand {
                        header: cmds.header(now_ns()),
                        id,
                        requester: NAME.into(),
                        command,
                        reason,
                    };
                    cmds.put(&msg).await?;
                    if let Some(t) = decided_from.take() {
                        decision_time.observe(now_ns().saturating_sub(t) as f64 * 1e-9);
                    }
                }
            }
        }
        pipeline_down.set(i64::from(core.pipeline_down()));
        paused.set(i64::from(core.paused()));
        laser_on.set(i64::from(core.laser_on()));
    }
    Ok(())
}
