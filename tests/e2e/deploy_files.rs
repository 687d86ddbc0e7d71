//! The deployment files, checked without starting the stack: Prometheus's configuration and
//! rule unit tests by `promtool`, the Grafana provisioning by its structure (Grafana itself
//! is not packaged for Debian: see the README, Deployment) with every PromQL expression parsed by
//! `promtool`, every metric the rules and panels use against the metrics the services
//! register, the Zenoh configs loaded by zenoh itself, the systemd units by
//! `systemd-analyze verify`, the compose files against each other and `deploy/`, and every
//! service config in `deploy/config/` loaded and checked as its service would.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, bail};
use layerguard_tests::{bin_dir, free_port, workspace_root};
use serde_json::Value;

type Yaml = serde_yaml::Value;

fn path(rel: &str) -> PathBuf {
    workspace_root().join(rel)
}

fn read(rel: &str) -> anyhow::Result<String> {
    std::fs::read_to_string(path(rel)).with_context(|| format!("cannot read {rel}"))
}

/// A YAML file, with its merge keys (`<<: *anchor`, used by the compose files) applied.
fn yaml(rel: &str) -> anyhow::Result<Yaml> {
    let mut v: Yaml =
        serde_yaml::from_str(&read(rel)?).with_context(|| format!("{rel} is not YAML"))?;
    v.apply_merge()
        .with_context(|| format!("{rel}: merge keys"))?;
    Ok(v)
}

fn seq<'a>(v: &'a Yaml, what: &str) -> anyhow::Result<&'a Vec<Yaml>> {
    v.as_sequence()
        .with_context(|| format!("{what} is not a list: {v:?}"))
}

fn text<'a>(v: &'a Yaml, what: &str) -> anyhow::Result<&'a str> {
    v.as_str()
        .filter(|s| !s.is_empty())
        .with_context(|| format!("{what} is not a non-empty string: {v:?}"))
}

/// Runs a tool; fails with what to install when it is missing.
fn tool(program: &str, package: &str, args: &[&str]) -> anyhow::Result<String> {
    let out = Command::new(program)
        .args(args)
        .current_dir(workspace_root())
        .output()
        .with_context(|| format!("{program} is missing: apt-get install {package}"))?;
    let all = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if !out.status.success() {
        bail!("{program} {args:?} failed:\n{all}");
    }
    Ok(all)
}

/// A Prometheus duration (`30s`, `1m`, `1h30m`), in seconds.
fn duration_s(s: &str) -> Option<u64> {
    let (mut total, mut num) = (0u64, String::new());
    let mut chars = s.chars().peekable();
    while let Some(c) = chars.next() {
        if c.is_ascii_digit() {
            num.push(c);
            continue;
        }
        let unit = match (c, chars.peek()) {
            ('m', Some('s')) => {
                chars.next();
                0
            }
            ('s', _) => 1,
            ('m', _) => 60,
            ('h', _) => 3600,
            ('d', _) => 86400,
            _ => return None,
        };
        total += num.parse::<u64>().ok()? * unit;
        num.clear();
    }
    num.is_empty().then_some(total)
}

// ---------------------------------------------------------------- Prometheus

const ALERTS: [&str; 7] = [
    "DefectFound",
    "PauseNotAcknowledged",
    "NoSurfaceInView",
    "PipelineDown",
    "ProfilesDropped",
    "WindowsDropped",
    "EndToEndLatencyHigh",
];

/// The alerting rules of rules.yml: name to expression.
fn prometheus_alerts() -> anyhow::Result<BTreeMap<String, String>> {
    let rules = yaml("deploy/prometheus/rules.yml")?;
    let mut out = BTreeMap::new();
    for g in seq(&rules["groups"], "groups")? {
        for r in seq(&g["rules"], "rules")? {
            out.insert(
                text(&r["alert"], "alert")?.to_owned(),
                text(&r["expr"], "expr")?.to_owned(),
            );
        }
    }
    Ok(out)
}

#[test]
fn promtool_passes_the_config_and_every_alerting_rule_has_a_firing_unit_test() -> anyhow::Result<()>
{
    let config = tool(
        "promtool",
        "prometheus",
        &["check", "config", "deploy/prometheus/prometheus.yml"],
    )?;
    assert!(config.contains("SUCCESS"), "{config}");
    // Targets carry a `service` label and so does layerguard_alerting_service_up (the
    // watched service): without honor_labels Prometheus renames the scraped one
    // exported_service and the dashboard's Services rows all read the target's.
    let prom = yaml("deploy/prometheus/prometheus.yml")?;
    let job = seq(&prom["scrape_configs"], "scrape_configs")?
        .iter()
        .find(|j| j["job_name"].as_str() == Some("layerguard"))
        .context("the layerguard scrape job")?;
    assert_eq!(job["honor_labels"].as_bool(), Some(true), "honor_labels");
    let tests = tool(
        "promtool",
        "prometheus",
        &["test", "rules", "deploy/prometheus/rules.test.yml"],
    )?;
    assert!(tests.contains("SUCCESS"), "{tests}");

    let alerts = prometheus_alerts()?;
    let names: BTreeSet<&str> = alerts.keys().map(String::as_str).collect();
    for a in ALERTS {
        assert!(names.contains(a), "rules.yml has no {a}: {names:?}");
    }
    // Each rule is tested firing (a non-empty exp_alerts) and quiet (an empty one).
    let t = yaml("deploy/prometheus/rules.test.yml")?;
    let (mut firing, mut quiet) = (BTreeSet::new(), BTreeSet::new());
    for case in seq(&t["tests"], "tests")? {
        for a in seq(&case["alert_rule_test"], "alert_rule_test")? {
            let name = text(&a["alertname"], "alertname")?.to_owned();
            if seq(&a["exp_alerts"], "exp_alerts")?.is_empty() {
                quiet.insert(name);
            } else {
                firing.insert(name);
            }
        }
    }
    for n in &names {
        assert!(firing.contains(*n), "no test sees {n} fire");
        assert!(quiet.contains(*n), "no test sees {n} stay quiet");
    }
    Ok(())
}

/// Every metric name the services register (`layerguard_<service>_<what>`, histograms with
/// their `_bucket`, `_sum` and `_count`), read from their sources.
fn exported_metrics() -> anyhow::Result<BTreeSet<String>> {
    let mut names = BTreeSet::new();
    let common = [
        "received_messages_total",
        "decode_errors_total",
        "inbox_dropped_total",
        "published_messages_total",
        "up",
    ];
    for entry in std::fs::read_dir(path("services"))? {
        let dir = entry?.path();
        let service = dir
            .file_name()
            .and_then(|n| n.to_str())
            .context("service dir")?
            .replace('-', "_");
        let prefix = format!("layerguard_{service}_");
        for c in common {
            names.insert(format!("{prefix}{c}"));
        }
        for file in std::fs::read_dir(dir.join("src"))? {
            let file = file?.path();
            if file.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let src = std::fs::read_to_string(&file)?;
            for call in [
                ".counter(",
                ".counter_vec(",
                ".gauge(",
                ".gauge_vec(",
                ".histogram(",
            ] {
                for (i, _) in src.match_indices(call) {
                    let rest = src[i + call.len()..].trim_start();
                    let Some(lit) = rest.strip_prefix('"') else {
                        continue;
                    };
                    let Some(what) = lit.split('"').next() else {
                        continue;
                    };
                    let name = format!("{prefix}{what}");
                    if call == ".histogram(" {
                        for s in ["_bucket", "_sum", "_count"] {
                            names.insert(format!("{name}{s}"));
                        }
                    }
                    names.insert(name);
                }
            }
        }
    }
    Ok(names)
}

/// The `layerguard_...` metric names in a PromQL text (a regex prefix like
/// `layerguard_.+_inbox_dropped_total` leaves `layerguard_`, skipped).
fn metrics_in(expr: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (i, _) in expr.match_indices("layerguard_") {
        if i > 0
            && expr[..i]
                .chars()
                .next_back()
                .is_some_and(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            continue;
        }
        let name: String = expr[i..]
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if name != "layerguard_" {
            out.push(name);
        }
    }
    out
}

// ---------------------------------------------------------------- Grafana

const DATASOURCE: &str = "deploy/grafana/provisioning/datasources/prometheus.yaml";
const PROVIDER: &str = "deploy/grafana/provisioning/dashboards/layerguard.yaml";
const DASHBOARD: &str = "deploy/grafana/dashboards/layerguard.json";
const RULES: &str = "deploy/grafana/provisioning/alerting/rules.yaml";
const CONTACTS: &str = "deploy/grafana/provisioning/alerting/contact-points.yaml";
const POLICIES: &str = "deploy/grafana/provisioning/alerting/policies.yaml";

/// The uid of the provisioned Prometheus datasource, after checking the file.
fn datasource_uid() -> anyhow::Result<String> {
    let d = yaml(DATASOURCE)?;
    assert_eq!(
        d["apiVersion"].as_u64(),
        Some(1),
        "{DATASOURCE}: apiVersion"
    );
    let list = seq(&d["datasources"], "datasources")?;
    assert_eq!(list.len(), 1, "{DATASOURCE}: one datasource");
    let ds = &list[0];
    assert_eq!(ds["type"].as_str(), Some("prometheus"));
    assert_eq!(
        ds["access"].as_str(),
        Some("proxy"),
        "Grafana's server queries"
    );
    assert_eq!(ds["isDefault"].as_bool(), Some(true));
    text(&ds["name"], "datasource name")?;
    // The compose service and port of Prometheus.
    assert_eq!(ds["url"].as_str(), Some("http://prometheus:9090"));
    Ok(text(&ds["uid"], "datasource uid")?.to_owned())
}

/// (panel title, refId, expr) of every query of the dashboard, after checking its layout.
fn dashboard_queries(uid: &str) -> anyhow::Result<Vec<(String, String, String)>> {
    let d: Value = serde_json::from_str(&read(DASHBOARD)?).context("dashboard JSON")?;
    for key in ["uid", "title"] {
        assert!(
            d[key].as_str().is_some_and(|s| !s.is_empty()),
            "dashboard {key}"
        );
    }
    assert!(
        d["schemaVersion"].as_u64().is_some_and(|v| v >= 36),
        "schemaVersion"
    );
    let vars: Vec<&str> = d["templating"]["list"]
        .as_array()
        .map(|l| l.iter().filter_map(|v| v["name"].as_str()).collect())
        .unwrap_or_default();
    assert_eq!(vars, ["cell"], "one variable, the cell");
    let panels = d["panels"].as_array().context("panels")?;
    let mut ids = BTreeSet::new();
    let mut queries = Vec::new();
    let kinds = [
        "row",
        "timeseries",
        "stat",
        "state-timeline",
        "table",
        "bargauge",
        "gauge",
    ];
    for p in panels {
        let title = p["title"].as_str().unwrap_or_default().to_owned();
        assert!(!title.is_empty(), "a panel without title: {p}");
        let id = p["id"].as_u64().context("panel id")?;
        assert!(ids.insert(id), "panel id {id} twice");
        let kind = p["type"].as_str().unwrap_or_default();
        assert!(kinds.contains(&kind), "{title}: panel type {kind:?}");
        let g = &p["gridPos"];
        let (x, w, h) = (g["x"].as_u64(), g["w"].as_u64(), g["h"].as_u64());
        assert!(
            matches!((x, w, h), (Some(x), Some(w), Some(h)) if w >= 1 && x + w <= 24 && h >= 1),
            "{title}: gridPos {g}"
        );
        if kind == "row" {
            continue;
        }
        assert_eq!(
            p["datasource"]["uid"].as_str(),
            Some(uid),
            "{title}: datasource"
        );
        let targets = p["targets"].as_array().context("targets")?;
        assert!(!targets.is_empty(), "{title}: no query");
        let mut refs = BTreeSet::new();
        for t in targets {
            let r = t["refId"].as_str().context("refId")?.to_owned();
            assert!(refs.insert(r.clone()), "{title}: refId {r} twice");
            assert_eq!(t["datasource"]["uid"].as_str(), Some(uid), "{title}/{r}");
            let expr = t["expr"].as_str().unwrap_or_default().to_owned();
            assert!(
                expr.contains("cell=~\"$cell\""),
                "{title}/{r}: not filtered by the cell variable: {expr}"
            );
            queries.push((title.clone(), r, expr));
        }
    }
    Ok(queries)
}

/// Grafana's alert rules (title to expr of the query node), after checking their structure.
fn grafana_rules(uid: &str) -> anyhow::Result<BTreeMap<String, String>> {
    let dashboard: Value = serde_json::from_str(&read(DASHBOARD)?).context("dashboard JSON")?;
    check_grafana_rules(&read(RULES)?, &dashboard, uid)
}

/// `ensure!` for two values, showing both.
macro_rules! ensure_eq {
    ($a:expr, $b:expr, $($msg:tt)+) => {{
        let (a, b) = (&$a, &$b);
        anyhow::ensure!(a == b, "{}: {a:?} is not {b:?}", format!($($msg)+));
    }};
}

/// The checks Grafana applies when it provisions the alert rules of `rules` (the text of
/// rules.yaml), against `dashboard` and the datasource `uid`: the first one that fails is
/// the error, as Grafana's start would fail on it.
fn check_grafana_rules(
    rules: &str,
    dashboard: &Value,
    uid: &str,
) -> anyhow::Result<BTreeMap<String, String>> {
    let f: Yaml = serde_yaml::from_str(rules).context("rules YAML")?;
    ensure_eq!(f["apiVersion"].as_u64(), Some(1), "{RULES}: apiVersion");
    let panel_ids: BTreeSet<i64> = dashboard["panels"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|p| p["id"].as_i64())
        .collect();
    let mut out = BTreeMap::new();
    let mut uids = BTreeSet::new();
    for g in seq(&f["groups"], "groups")? {
        anyhow::ensure!(g["orgId"].as_u64().is_some(), "group orgId");
        text(&g["name"], "group name")?;
        text(&g["folder"], "group folder")?;
        let interval = duration_s(text(&g["interval"], "interval")?);
        anyhow::ensure!(
            interval.is_some_and(|s| s > 0 && s % 10 == 0),
            "interval {interval:?}: Grafana needs a multiple of 10 s"
        );
        for r in seq(&g["rules"], "rules")? {
            let title = text(&r["title"], "title")?.to_owned();
            // Grafana's store (pkg/services/ngalert/store/alert_rule.go, validateAlertRule):
            // a title of at most 190 bytes; uids of at most 40 of [A-Za-z0-9_-].
            anyhow::ensure!(
                title.len() <= 190,
                "{title}: title longer than Grafana's 190 bytes"
            );
            let ruid = text(&r["uid"], "uid")?;
            anyhow::ensure!(ruid.len() <= 40, "{title}: uid longer than Grafana's 40");
            anyhow::ensure!(
                ruid.bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_'),
                "{title}: uid {ruid:?} has characters Grafana refuses"
            );
            anyhow::ensure!(uids.insert(ruid.to_owned()), "{title}: uid twice");
            let data = seq(&r["data"], "data")?;
            let mut nodes = BTreeMap::new();
            for n in data {
                let rid = text(&n["refId"], "refId")?.to_owned();
                ensure_eq!(
                    n["model"]["refId"].as_str(),
                    Some(rid.as_str()),
                    "{title}/{rid}: model refId"
                );
                anyhow::ensure!(
                    nodes.insert(rid.clone(), n.clone()).is_none(),
                    "{title}: {rid} twice"
                );
            }
            let mut expr = None;
            for (rid, n) in &nodes {
                match text(&n["datasourceUid"], "datasourceUid")? {
                    "__expr__" => {
                        let kind = text(&n["model"]["type"], "expression type")?;
                        anyhow::ensure!(
                            ["threshold", "reduce", "math", "classic_conditions"].contains(&kind),
                            "{title}/{rid}: expression type {kind}"
                        );
                        let input = text(&n["model"]["expression"], "expression input")?;
                        anyhow::ensure!(
                            nodes.contains_key(input),
                            "{title}/{rid}: input {input} is no node"
                        );
                        if kind == "threshold" {
                            let c = seq(&n["model"]["conditions"], "conditions")?;
                            let ev = &c[0]["evaluator"];
                            anyhow::ensure!(
                                ["gt", "lt", "within_range", "outside_range"]
                                    .contains(&text(&ev["type"], "evaluator")?)
                            );
                            anyhow::ensure!(!seq(&ev["params"], "params")?.is_empty());
                        }
                    }
                    ds => {
                        ensure_eq!(ds, uid, "{title}/{rid}: the provisioned datasource");
                        let from = n["relativeTimeRange"]["from"].as_u64();
                        anyhow::ensure!(
                            from.is_some_and(|f| f > 0),
                            "{title}/{rid}: relativeTimeRange"
                        );
                        expr = Some(text(&n["model"]["expr"], "expr")?.to_owned());
                    }
                }
            }
            // Provisioning maps each rule (pkg/services/provisioning/alerting/rules_types.go,
            // AlertRuleV1.mapToModel): title, uid, condition, data and `for` must be set,
            // noDataState and execErrState parse (NoDataStateFromString, ErrStateFromString in
            // pkg/services/ngalert/models/alert_rule.go); the store then evaluates the
            // condition, which must name a node of `data`.
            let cond = text(&r["condition"], "condition")?;
            ensure_eq!(
                nodes.get(cond).and_then(|n| n["datasourceUid"].as_str()),
                Some("__expr__"),
                "{title}: the condition is an expression node"
            );
            let no_data = text(&r["noDataState"], "noDataState")?;
            anyhow::ensure!(
                ["OK", "NoData", "Alerting", "KeepLast"].contains(&no_data),
                "{title}: noDataState {no_data:?}"
            );
            let exec_err = text(&r["execErrState"], "execErrState")?;
            anyhow::ensure!(
                ["OK", "Error", "Alerting", "KeepLast"].contains(&exec_err),
                "{title}: execErrState {exec_err:?}"
            );
            anyhow::ensure!(
                duration_s(text(&r["for"], "for")?).is_some(),
                "{title}: for"
            );
            let sev = text(&r["labels"]["severity"], "severity")?;
            anyhow::ensure!(
                ["critical", "warning"].contains(&sev),
                "{title}: severity {sev}"
            );
            text(&r["annotations"]["summary"], "summary")?;
            // Grafana links a rule to a panel by two annotations, both or none; one alone
            // fails alerting provisioning and with it Grafana's start
            // (`SetDashboardAndPanelFromAnnotations`, pkg/services/ngalert/models/alert_rule.go:
            // "both annotations __dashboardUid__ and __panelId__ must be specified"; the panel
            // id parsed by strconv.ParseInt, "annotation __panelId__ must be a valid integer
            // Panel ID"). Grafana does not look the panel up; here it must be a real one.
            let dash = r["annotations"]["__dashboardUid__"].as_str();
            let panel = r["annotations"]["__panelId__"].as_str();
            ensure_eq!(
                dash.is_some(),
                panel.is_some(),
                "{title}: __dashboardUid__ and __panelId__ go together"
            );
            if let (Some(dash), Some(panel)) = (dash, panel) {
                let id: i64 = panel
                    .parse()
                    .with_context(|| format!("{title}: __panelId__ {panel:?} is no integer"))?;
                ensure_eq!(
                    Some(dash),
                    dashboard["uid"].as_str(),
                    "{title}: dashboard uid"
                );
                anyhow::ensure!(
                    panel_ids.contains(&id),
                    "{title}: panel {id} is not in the dashboard"
                );
            }
            out.insert(title, expr.with_context(|| "a rule without a query node")?);
        }
    }
    Ok(out)
}

/// Parses `exprs` with promtool, as recording rules of a scratch rule file.
fn promtool_parses(exprs: &[(String, String)]) -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let file = dir.path().join("exprs.yml");
    let mut rules = Vec::new();
    for (i, (what, e)) in exprs.iter().enumerate() {
        // Grafana's variables, as Grafana fills them in.
        let e = e.replace("$__rate_interval", "1m").replace("$cell", ".*");
        let mut rule = serde_yaml::Mapping::new();
        rule.insert("record".into(), format!("check:expr_{i}").into());
        rule.insert("expr".into(), e.into());
        let mut labels = serde_yaml::Mapping::new();
        labels.insert("from".into(), what.clone().into());
        rule.insert("labels".into(), labels.into());
        rules.push(Yaml::Mapping(rule));
    }
    let mut group = serde_yaml::Mapping::new();
    group.insert("name".into(), "check".into());
    group.insert("rules".into(), Yaml::Sequence(rules));
    let mut top = serde_yaml::Mapping::new();
    top.insert("groups".into(), Yaml::Sequence(vec![Yaml::Mapping(group)]));
    std::fs::write(&file, serde_yaml::to_string(&top)?)?;
    let out = tool(
        "promtool",
        "prometheus",
        &["check", "rules", &file.display().to_string()],
    )?;
    assert!(
        out.contains(&format!("SUCCESS: {} rules found", exprs.len())),
        "{out}"
    );
    Ok(())
}

#[test]
fn the_grafana_provisioning_is_well_formed_and_its_queries_parse() -> anyhow::Result<()> {
    let uid = datasource_uid()?;

    // The dashboard provider reads the directory compose mounts the dashboards into.
    let p = yaml(PROVIDER)?;
    assert_eq!(p["apiVersion"].as_u64(), Some(1));
    let providers = seq(&p["providers"], "providers")?;
    assert_eq!(providers[0]["type"].as_str(), Some("file"));
    let dir = text(&providers[0]["options"]["path"], "provider path")?;
    let compose = yaml("compose.yaml")?;
    let grafana = &compose["services"]["grafana"];
    let mounts: Vec<&str> = seq(&grafana["volumes"], "grafana volumes")?
        .iter()
        .filter_map(Yaml::as_str)
        .collect();
    assert!(
        mounts.contains(&format!("./deploy/grafana/dashboards:{dir}:ro").as_str()),
        "compose mounts deploy/grafana/dashboards at {dir}: {mounts:?}"
    );
    assert!(mounts.contains(&"./deploy/grafana/provisioning:/etc/grafana/provisioning:ro"));
    assert_eq!(
        grafana["environment"]["GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH"].as_str(),
        Some(format!("{dir}/layerguard.json").as_str())
    );

    let queries = dashboard_queries(&uid)?;
    // What the dashboard must show: throughput per stage, end-to-end latency, drops,
    // defects per layer and class, robot and laser state.
    let all: String = queries
        .iter()
        .map(|(_, _, e)| e.as_str())
        .collect::<Vec<_>>()
        .join("\n");
    for needed in [
        "layerguard_profiler_profiles_total",
        "layerguard_pose_fusion_points_total",
        "layerguard_cleaning_windows_cleaned_total",
        "layerguard_inspector_reports_total",
        "layerguard_inspector_latency_seconds_bucket",
        "layerguard_profiler_profiles_missing_total",
        "layerguard_pose_fusion_profiles_dropped_total",
        "layerguard_cleaning_windows_dropped_total",
        "sum by (class) (layerguard_alerting_defects_total",
        "layerguard_robot_io_moving",
        "layerguard_robot_io_laser_on",
        "layerguard_robot_io_failsafe_pauses_total",
        "layerguard_alerting_service_up",
    ] {
        assert!(all.contains(needed), "no panel shows {needed}");
    }

    // Grafana-managed rules: the same seven conditions as Prometheus's rules.
    let rules = grafana_rules(&uid)?;
    let prom = prometheus_alerts()?;
    assert_eq!(rules.len(), ALERTS.len(), "{:?}", rules.keys());
    for a in ALERTS {
        let uses: BTreeSet<String> = metrics_in(&prom[a]).into_iter().collect();
        assert!(
            rules
                .values()
                .any(|e| metrics_in(e).into_iter().collect::<BTreeSet<_>>() == uses),
            "no Grafana rule evaluates what {a} does ({uses:?})"
        );
    }

    // Contact point and policy: every receiver exists, env variables are passed by compose.
    let c = yaml(CONTACTS)?;
    assert_eq!(c["apiVersion"].as_u64(), Some(1));
    let mut receivers = BTreeSet::new();
    for cp in seq(&c["contactPoints"], "contactPoints")? {
        let name = text(&cp["name"], "contact point name")?;
        for r in seq(&cp["receivers"], "receivers")? {
            text(&r["uid"], "receiver uid")?;
            let kind = text(&r["type"], "receiver type")?;
            if kind == "webhook" {
                let url = text(&r["settings"]["url"], "webhook url")?;
                if let Some(var) = url.strip_prefix('$') {
                    assert!(
                        grafana["environment"][var.trim_matches(['{', '}'])]
                            .as_str()
                            .is_some(),
                        "compose passes {var} to Grafana"
                    );
                }
            }
        }
        receivers.insert(name.to_owned());
    }
    let p = yaml(POLICIES)?;
    assert_eq!(p["apiVersion"].as_u64(), Some(1));
    fn walk(route: &Yaml, receivers: &BTreeSet<String>) -> anyhow::Result<()> {
        let r = text(&route["receiver"], "policy receiver")?;
        assert!(
            receivers.contains(r),
            "policy receiver {r} is no contact point"
        );
        if let Some(ms) = route["object_matchers"].as_sequence() {
            for m in ms {
                let m = seq(m, "matcher")?;
                assert_eq!(m.len(), 3, "matcher {m:?}");
                assert!(["=", "!=", "=~", "!~"].contains(&text(&m[1], "matcher op")?));
            }
        }
        for sub in route["routes"].as_sequence().into_iter().flatten() {
            walk(sub, receivers)?;
        }
        Ok(())
    }
    for policy in seq(&p["policies"], "policies")? {
        walk(policy, &receivers)?;
    }

    // Every query parses, and every metric it names is one a service registers.
    let mut exprs: Vec<(String, String)> = queries
        .into_iter()
        .map(|(t, r, e)| (format!("dashboard {t}/{r}"), e))
        .collect();
    exprs.extend(
        rules
            .into_iter()
            .map(|(t, e)| (format!("grafana rule {t}"), e)),
    );
    promtool_parses(&exprs)?;
    let exported = exported_metrics()?;
    exprs.extend(
        prom.into_iter()
            .map(|(a, e)| (format!("prometheus rule {a}"), e)),
    );
    for (what, e) in &exprs {
        for m in metrics_in(e) {
            assert!(
                exported.contains(&m),
                "{what} uses {m}, which no service registers"
            );
        }
    }
    Ok(())
}

#[test]
fn the_dashboard_keeps_every_key_through_grafanas_schema_types() -> anyhow::Result<()> {
    // tests/e2e/grafana_schema.py: the dashboard through PyPI grafana-foundation-sdk's types
    // of Grafana 11.6 (installed by .ci/run); it also proves it catches an injected typo.
    let out = tool(
        "python3",
        "python3 and `pip install grafana-foundation-sdk` (see .ci/run)",
        &["tests/e2e/grafana_schema.py", DASHBOARD],
    )?;
    assert!(out.contains(": 0 problem(s)"), "{out}");
    Ok(())
}

#[test]
fn the_grafana_rule_check_refuses_what_stops_grafana_from_starting() -> anyhow::Result<()> {
    let uid = datasource_uid()?;
    let dashboard: Value = serde_json::from_str(&read(DASHBOARD)?).context("dashboard JSON")?;
    let good = read(RULES)?;
    check_grafana_rules(&good, &dashboard, &uid)?;
    // Each a file Grafana's provisioning refuses, so that Grafana does not start; the first
    // is what rules.yaml was before issue 18 (no __panelId__).
    let without_panel: String = good
        .lines()
        .filter(|l| !l.contains("__panelId__"))
        .map(|l| format!("{l}\n"))
        .collect();
    let long_uid = format!("uid: {}", "u".repeat(41));
    let broken = [
        (without_panel, "__panelId__"),
        (
            good.replacen("condition: C", "condition: D", 1),
            "condition",
        ),
        (
            good.replacen("noDataState: OK", "noDataState: Fine", 1),
            "noDataState",
        ),
        (
            good.replacen("execErrState: Error", "execErrState: Ok!", 1),
            "execErrState",
        ),
        (
            good.replacen("uid: layerguard-defect-found", &long_uid, 1),
            "uid longer",
        ),
        (
            good.replacen("uid: layerguard-defect-found", "uid: a/b", 1),
            "characters",
        ),
        (
            good.replacen(
                "datasourceUid: layerguard-prometheus",
                "datasourceUid: nope",
                1,
            ),
            "provisioned datasource",
        ),
        (
            good.replacen("__panelId__: \"23\"", "__panelId__: \"twenty-three\"", 1),
            "no integer",
        ),
        (
            good.replacen("interval: 10s", "interval: 15s", 1),
            "multiple of 10 s",
        ),
    ];
    for (i, (file, why)) in broken.iter().enumerate() {
        assert_ne!(file, &good, "mutation {i} ({why}) changed nothing");
        let e = check_grafana_rules(file, &dashboard, &uid)
            .err()
            .with_context(|| format!("mutation {i} ({why}) passed the check"))?;
        let msg = format!("{e:#}");
        assert!(msg.contains(why), "mutation {i}: {msg} (wanted {why})");
    }
    Ok(())
}

#[test]
fn the_metric_scan_finds_what_the_services_register() -> anyhow::Result<()> {
    // The oracle of the check above must itself see the metrics: a few known ones.
    let m = exported_metrics()?;
    for known in [
        "layerguard_alerting_alerts_total",
        "layerguard_alerting_pipeline_down",
        "layerguard_inspector_latency_seconds_bucket",
        "layerguard_robot_io_failsafe_pauses_total",
        "layerguard_cleaning_received_messages_total",
    ] {
        assert!(m.contains(known), "{known} not found");
    }
    assert!(!m.contains("layerguard_inspector_latency_seconds_total"));
    assert_eq!(
        metrics_in(r#"rate(layerguard_a_b[1m]) / {__name__=~"layerguard_.+_x"} + xlayerguard_c"#),
        ["layerguard_a_b"]
    );
    assert_eq!(duration_s("1m30s"), Some(90));
    assert_eq!(duration_s("10x"), None);
    Ok(())
}

// ---------------------------------------------------------------- Zenoh

#[test]
fn the_zenoh_configs_load_and_agree_on_explicit_endpoints_and_the_lease() -> anyhow::Result<()> {
    let get = |file: &str, key: &str| -> anyhow::Result<Value> {
        let c = zenoh::Config::from_file(path(file)).map_err(|e| anyhow::anyhow!("{file}: {e}"))?;
        let j = c
            .get_json(key)
            .map_err(|e| anyhow::anyhow!("{file} {key}: {e}"))?;
        Ok(serde_json::from_str(&j)?)
    };
    let router = "deploy/zenoh/router.json5";
    assert_eq!(get(router, "mode")?, "router");
    assert_eq!(
        get(router, "listen/endpoints")?,
        serde_json::json!(["quic/0.0.0.0:7447"])
    );
    let lease = get(router, "transport/link/tx/lease")?;
    assert!(
        lease.as_u64().is_some_and(|l| l < 10_000),
        "a lease shorter than zenoh's 10 s"
    );
    for file in [
        router,
        "deploy/zenoh/edge.json5",
        "deploy/zenoh/server.json5",
    ] {
        assert_eq!(
            get(file, "scouting/multicast/enabled")?,
            false,
            "{file}: no multicast"
        );
        assert_eq!(
            get(file, "transport/link/tx/lease")?,
            lease,
            "{file}: the router's lease"
        );
    }
    for file in ["deploy/zenoh/edge.json5", "deploy/zenoh/server.json5"] {
        assert_eq!(get(file, "mode")?, "client", "{file}");
        let eps = get(file, "connect/endpoints")?;
        let eps = eps.as_array().cloned().unwrap_or_default();
        assert!(
            eps.len() == 1
                && eps[0]
                    .as_str()
                    .is_some_and(|e| e.starts_with("quic/") && e.ends_with(":7447")),
            "{file}: one explicit router endpoint: {eps:?}"
        );
        assert_eq!(
            get(file, "connect/timeout_ms")?,
            -1,
            "{file}: waits for the router"
        );
    }
    Ok(())
}

/// Receives on `sub` for at most `wait`: the payload's length, or `None`.
async fn received(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    wait: std::time::Duration,
) -> Option<usize> {
    tokio::time::timeout(wait, sub.recv_async())
        .await
        .ok()
        .and_then(Result::ok)
        .map(|s| s.payload().len())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_zenoh_configs_drop_a_message_over_their_bound_and_the_bus_goes_on()
-> anyhow::Result<()> {
    use std::time::Duration;
    use zenoh::qos::CongestionControl;
    // The production bus: the router's ACL and mutual TLS (QUIC). The edge side publishes
    // as cleaning on its output key, the server side subscribes as the inspector.
    let dir = tempfile::tempdir()?;
    layerguard_tests::make_certs(dir.path(), "bound")?;
    let open = |file: &str, key: &'static str, endpoint: String, identity: &'static str| {
        let file = path(file);
        let certs = dir.path().to_path_buf();
        async move {
            let mut c = zenoh::Config::from_file(&file).map_err(|e| anyhow::anyhow!("{e}"))?;
            c.insert_json5(key, &format!("[\"{endpoint}\"]"))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            for (k, v) in layerguard_runtime::net::tls_keys(&certs, identity)? {
                c.insert_json5(k, &v)
                    .map_err(|e| anyhow::anyhow!("{k}: {e}"))?;
            }
            let bound = c
                .get_json("transport/link/rx/max_message_size")
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            assert_eq!(
                bound.trim(),
                layerguard_runtime::net::MAX_MESSAGE_BYTES.to_string(),
                "{}: the runtime's bound",
                file.display()
            );
            zenoh::open(c).await.map_err(|e| anyhow::anyhow!("{e}"))
        }
    };
    let ep = format!("quic/127.0.0.1:{}", free_port());
    let _router = open(
        "deploy/zenoh/router.json5",
        "listen/endpoints",
        ep.clone(),
        "router",
    )
    .await?;
    let edge = open(
        "deploy/zenoh/edge.json5",
        "connect/endpoints",
        ep.clone(),
        "cleaning",
    )
    .await?;
    let server = open(
        "deploy/zenoh/server.json5",
        "connect/endpoints",
        ep,
        "inspector",
    )
    .await?;
    let key = "layerguard/bound/cloud/segmented";
    let sub = server
        .declare_subscriber(key)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let put = |n: usize| {
        let edge = &edge;
        async move {
            edge.put(key, vec![7u8; n])
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))
        }
    };
    // Puts `n` bytes until one arrives, up to 20 times 0.5 s: what arrived.
    let put_until_received = |n: usize| {
        let (put, sub) = (&put, &sub);
        async move {
            for _ in 0..20 {
                put(n).await?;
                if let Some(got) = received(sub, Duration::from_millis(500)).await {
                    return Ok::<_, anyhow::Error>(Some(got));
                }
            }
            Ok(None)
        }
    };
    // The subscription reaches the edge through the router: retry the first message.
    assert_eq!(
        put_until_received(1 << 20).await?,
        Some(1 << 20),
        "1 MiB crosses the router"
    );
    put(20 << 20).await?;
    assert_eq!(
        received(&sub, Duration::from_secs(10)).await,
        Some(20 << 20),
        "20 MiB, under the bound, crosses"
    );
    put(40 << 20).await?;
    assert_eq!(
        received(&sub, Duration::from_secs(3)).await,
        None,
        "40 MiB, over the 32 MiB bound, is dropped"
    );
    // And the bus carries on (a link zenoh closed over it comes back by itself).
    assert_eq!(
        put_until_received(1 << 10).await?,
        Some(1 << 10),
        "the next message crosses"
    );
    Ok(())
}

// ---------------------------------------------------------------- systemd

const EDGE: [&str; 3] = ["robot-io", "profiler", "pose-fusion"];
const SERVER: [&str; 4] = ["cleaning", "inspector", "alerting", "viewer"];

fn unit_key<'a>(unit: &'a str, key: &str) -> Vec<&'a str> {
    unit.lines()
        .filter_map(|l| l.strip_prefix(key)?.strip_prefix('='))
        .collect()
}

#[test]
fn the_systemd_units_verify_and_point_at_shipped_configs() -> anyhow::Result<()> {
    let dir = path("deploy/systemd");
    let mut units = Vec::new();
    for s in EDGE.iter().chain(&SERVER) {
        let name = format!("layerguard-{s}@.service");
        let unit = std::fs::read_to_string(dir.join(&name)).with_context(|| name.clone())?;
        let exec = unit_key(&unit, "ExecStart");
        assert_eq!(exec.len(), 1, "{name}: one ExecStart");
        let zenoh = if EDGE.contains(s) { "edge" } else { "server" };
        let want = format!(
            "/usr/local/bin/layerguard-{s} --config /etc/layerguard/%i/{s}.toml --cell %i --mode client --zenoh-config /etc/layerguard/zenoh/{zenoh}.json5 --certs /etc/layerguard/certs"
        );
        assert_eq!(exec[0], want, "{name}");
        assert!(path(&format!("deploy/config/{s}.toml")).is_file());
        assert!(path(&format!("deploy/zenoh/{zenoh}.json5")).is_file());
        units.push((name.replace("@.", "@cell-1."), unit));
    }
    let router = std::fs::read_to_string(dir.join("layerguard-router.service"))?;
    assert!(router.contains("--zenoh-config /etc/layerguard/zenoh/router.json5"));
    assert!(router.contains("--listen quic/0.0.0.0:7447 --certs /etc/layerguard/certs"));
    units.push(("layerguard-router.service".into(), router));
    for (name, unit) in &units {
        assert_eq!(unit_key(unit, "User"), ["layerguard"], "{name}");
        assert_eq!(unit_key(unit, "Restart"), ["on-failure"], "{name}");
        assert_eq!(
            unit_key(unit, "WorkingDirectory"),
            ["/opt/layerguard"],
            "{name}"
        );
    }
    let sysusers = std::fs::read_to_string(dir.join("layerguard.sysusers"))?;
    assert!(sysusers.lines().any(|l| l.starts_with("u layerguard ")));

    // systemd-analyze verify in a scratch root holding the units, the system's own units
    // and the binaries at the paths the units name.
    let root = tempfile::tempdir_in(bin_dir())?;
    let r = root.path();
    let bin = r.join("usr/local/bin");
    let units_dir = r.join("etc/systemd/system");
    std::fs::create_dir_all(&bin)?;
    std::fs::create_dir_all(&units_dir)?;
    for b in EDGE
        .iter()
        .chain(&SERVER)
        .map(|s| format!("layerguard-{s}"))
        .chain(["layerguard".into()])
    {
        let from = bin_dir().join(&b);
        std::fs::hard_link(&from, bin.join(&b))
            .or_else(|_| std::fs::copy(&from, bin.join(&b)).map(drop))
            .with_context(|| format!("{} (build the workspace first)", from.display()))?;
    }
    for f in std::fs::read_dir(&dir)? {
        let f = f?.path();
        if f.extension().is_some_and(|e| e == "service") {
            std::fs::copy(&f, units_dir.join(f.file_name().context("name")?))?;
        }
    }
    copy_tree(
        Path::new("/usr/lib/systemd/system"),
        &r.join("usr/lib/systemd/system"),
    )?;
    let mut args = vec!["verify".to_owned(), format!("--root={}", r.display())];
    args.extend(units.iter().map(|(n, _)| n.clone()));
    let out = Command::new("systemd-analyze")
        .args(&args)
        .env("SYSTEMD_LOG_LEVEL", "notice")
        .output()
        .context("systemd-analyze is missing: apt-get install systemd")?;
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && said.trim().is_empty(),
        "systemd-analyze verify:\n{said}"
    );
    Ok(())
}

fn copy_tree(from: &Path, to: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(to)?;
    for e in
        std::fs::read_dir(from).with_context(|| format!("{} (systemd's units)", from.display()))?
    {
        let e = e?;
        let (src, dst) = (e.path(), to.join(e.file_name()));
        let kind = e.file_type()?;
        if kind.is_dir() {
            copy_tree(&src, &dst)?;
        } else if kind.is_symlink() {
            std::os::unix::fs::symlink(std::fs::read_link(&src)?, &dst)?;
        } else {
            std::fs::copy(&src, &dst)?;
        }
    }
    Ok(())
}

// ---------------------------------------------------------------- compose

/// The flag values of a compose service's command.
fn flag<'a>(command: &'a [Yaml], name: &str) -> Option<&'a str> {
    command
        .iter()
        .position(|a| a.as_str() == Some(name))
        .and_then(|i| command.get(i + 1))
        .and_then(Yaml::as_str)
}

#[test]
fn the_compose_files_agree_with_deploy_and_prometheus() -> anyhow::Result<()> {
    let prom = read("deploy/prometheus/prometheus.yml")?;
    let main = yaml("compose.yaml")?;
    let services = main["services"].as_mapping().context("services")?;
    let names: BTreeSet<&str> = services.keys().filter_map(Yaml::as_str).collect();
    for s in EDGE.iter().chain(&SERVER) {
        assert!(names.contains(s), "compose.yaml runs {s}");
    }
    for (file, doc) in [
        ("compose.yaml", &main),
        (
            "deploy/compose/two-host.yaml",
            &yaml("deploy/compose/two-host.yaml")?,
        ),
    ] {
        for (name, svc) in doc["services"].as_mapping().context("services")? {
            let name = name.as_str().context("service name")?;
            assert!(
                svc["restart"].as_str().is_some(),
                "{file} {name}: restart policy"
            );
            // A job that ends by itself (the planner) is never restarted and has no health.
            if svc["restart"].as_str() == Some("no") {
                assert!(svc["healthcheck"].is_null(), "{file} {name}: a job");
            } else {
                assert!(
                    !seq(&svc["healthcheck"]["test"], "healthcheck")?.is_empty(),
                    "{file} {name}"
                );
            }
            let Some(cmd) = svc["command"].as_sequence() else {
                continue;
            };
            // Files named in a command exist in the image's /opt/layerguard, which is the
            // repo's deploy/ tree.
            for f in ["--config", "--zenoh-config", "--scene"] {
                if let Some(p) = flag(cmd, f).filter(|p| !p.starts_with("${")) {
                    assert!(
                        path(p).is_file(),
                        "{file} {name}: {f} {p} is not in the repo"
                    );
                }
            }
            if EDGE.contains(&name) || SERVER.contains(&name) {
                let zenoh = if EDGE.contains(&name) {
                    "edge"
                } else {
                    "server"
                };
                assert_eq!(
                    flag(cmd, "--zenoh-config"),
                    Some(format!("deploy/zenoh/{zenoh}.json5").as_str()),
                    "{file} {name}"
                );
                assert_eq!(
                    flag(cmd, "--connect"),
                    Some("quic/zenohd:7447"),
                    "{file} {name}"
                );
                assert_eq!(
                    flag(cmd, "--certs"),
                    Some("/var/lib/layerguard/certs"),
                    "{file} {name}: mutual TLS"
                );
                let port = flag(cmd, "--metrics")
                    .and_then(|m| m.rsplit(':').next())
                    .context("metrics port")?;
                assert!(
                    prom.contains(&format!("\"{name}:{port}\"")),
                    "prometheus.yml scrapes {name}:{port}"
                );
            }
        }
    }
    // The offline override changes images of existing services only.
    let offline = yaml("deploy/compose/offline.yaml")?;
    for (name, _) in offline["services"]
        .as_mapping()
        .context("offline services")?
    {
        assert!(
            names.contains(name.as_str().unwrap_or_default()),
            "offline.yaml: {name:?}"
        );
    }
    // Two hosts: the edge on `edge`, the server on `analysis`, only the router on both.
    let two = yaml("deploy/compose/two-host.yaml")?;
    for (name, svc) in two["services"].as_mapping().context("services")? {
        let name = name.as_str().unwrap_or_default();
        if name == "certs" {
            // Makes the certificates into their volume: on no network at all.
            assert_eq!(
                svc["network_mode"].as_str(),
                Some("none"),
                "two-host.yaml certs"
            );
            continue;
        }
        let nets: Vec<&str> = seq(&svc["networks"], "networks")?
            .iter()
            .filter_map(Yaml::as_str)
            .collect();
        let want: &[&str] = match name {
            "zenohd" => &["edge", "analysis"],
            "cleaning" | "inspector" | "alerting" | "viewer" => &["analysis"],
            _ => &["edge"],
        };
        assert_eq!(nets, want, "two-host.yaml {name}");
    }
    Ok(())
}

#[test]
fn docker_compose_accepts_every_file_combination() -> anyhow::Result<()> {
    let compose = if tool("docker", "docker.io", &["compose", "version"]).is_ok() {
        vec!["docker", "compose"]
    } else {
        vec!["docker-compose"]
    };
    for files in [
        vec!["compose.yaml"],
        vec!["compose.yaml", "deploy/compose/offline.yaml"],
        vec!["deploy/compose/two-host.yaml"],
    ] {
        let mut args: Vec<&str> = compose[1..].to_vec();
        for f in &files {
            args.extend(["-f", f]);
        }
        args.extend(["config", "-q"]);
        let with_password = Command::new(compose[0])
            .args(&args)
            .current_dir(workspace_root())
            .env("GRAFANA_ADMIN_PASSWORD", "a-test-password")
            .output()
            .context("docker-compose is missing: apt-get install docker-compose")?;
        assert!(
            with_password.status.success(),
            "{files:?}: {}",
            String::from_utf8_lossy(&with_password.stderr)
        );
        // Grafana has no default admin password: compose.yaml refuses to start without one.
        if files[0] == "compose.yaml" {
            let without = Command::new(compose[0])
                .args(&args)
                .current_dir(workspace_root())
                .env_remove("GRAFANA_ADMIN_PASSWORD")
                .output()?;
            assert!(
                !without.status.success(),
                "{files:?} accepted no Grafana password"
            );
            assert!(
                String::from_utf8_lossy(&without.stderr).contains("GRAFANA_ADMIN_PASSWORD"),
                "{}",
                String::from_utf8_lossy(&without.stderr)
            );
        }
    }
    Ok(())
}

#[test]
fn alertmanager_routes_critical_alerts_to_the_pager_and_inhibits_service_down() -> anyhow::Result<()>
{
    const AM: &str = "deploy/alertmanager/alertmanager.yml";
    let check = tool("amtool", "prometheus-alertmanager", &["check-config", AM])?;
    assert!(check.contains("SUCCESS"), "{check}");
    // Every alert of rules.yml, with its severity, reaches the receiver its severity routes
    // to, as Alertmanager's own router resolves it.
    let routes = |labels: &[String]| -> anyhow::Result<String> {
        let mut args = vec!["config", "routes", "test", "--config.file", AM];
        args.extend(labels.iter().map(String::as_str));
        Ok(tool("amtool", "prometheus-alertmanager", &args)?
            .lines()
            .filter(|l| !l.starts_with("Warning"))
            .collect::<String>()
            .trim()
            .to_owned())
    };
    let alerts = prometheus_alerts()?;
    assert!(alerts.len() >= 8, "{alerts:?}");
    for (name, severity) in [
        ("DefectFound", "critical"),
        ("PauseNotAcknowledged", "critical"),
        ("PipelineDown", "critical"),
        ("ServiceDown", "critical"),
        ("ProfilesDropped", "warning"),
        ("NoSurfaceInView", "warning"),
    ] {
        assert!(alerts.contains_key(name), "rules.yml has no {name}");
        let receiver = routes(&[
            format!("alertname={name}"),
            format!("severity={severity}"),
            "cell=cell-1".into(),
        ])?;
        let want = if severity == "critical" {
            "operator-pager"
        } else {
            "operator-chat"
        };
        assert_eq!(receiver, want, "{name} ({severity})");
    }
    // Alerts reach Prometheus's Alertmanager, and PipelineDown silences its cell's
    // ServiceDown.
    let prom = yaml("deploy/prometheus/prometheus.yml")?;
    let targets = &prom["alerting"]["alertmanagers"][0]["static_configs"][0]["targets"];
    assert_eq!(
        seq(targets, "alertmanager targets")?[0].as_str(),
        Some("alertmanager:9093")
    );
    let am = yaml(AM)?;
    // Every webhook Alertmanager and Grafana post to by default is a listener of the cell:
    // a compose service listening on that port (the alert inbox), not a dead address.
    let compose = yaml("compose.yaml")?;
    let mut urls: Vec<String> = Vec::new();
    for r in seq(&am["receivers"], "receivers")? {
        for w in r["webhook_configs"].as_sequence().into_iter().flatten() {
            urls.push(text(&w["url"], "webhook url")?.to_owned());
        }
    }
    let grafana = text(
        &compose["services"]["grafana"]["environment"]["LAYERGUARD_ALERT_WEBHOOK_URL"],
        "Grafana's webhook",
    )?;
    urls.push(
        grafana
            .split_once(":-")
            .map(|(_, d)| d.trim_end_matches('}'))
            .context("LAYERGUARD_ALERT_WEBHOOK_URL has a default")?
            .to_owned(),
    );
    for url in &urls {
        let rest = url.strip_prefix("http://").context("an http:// webhook")?;
        let (host, port) = rest
            .split('/')
            .next()
            .and_then(|h| h.split_once(':'))
            .with_context(|| format!("{url}: host:port"))?;
        let cmd = seq(&compose["services"][host]["command"], "command")
            .with_context(|| format!("{url}: no compose service {host}"))?;
        let listen = flag(cmd, "--listen").with_context(|| format!("{host} listens on nothing"))?;
        assert!(
            listen.ends_with(&format!(":{port}")),
            "{url}: {host} listens on {listen}"
        );
    }
    let inhibit = seq(&am["inhibit_rules"], "inhibit_rules")?;
    assert!(
        inhibit.iter().any(|r| {
            format!("{:?}", r["source_matchers"]).contains("PipelineDown")
                && format!("{:?}", r["target_matchers"]).contains("ServiceDown")
                && format!("{:?}", r["equal"]).contains("cell")
        }),
        "{inhibit:?}"
    );
    Ok(())
}

/// `deploy/config/<service>.toml`, loaded as the service loads it (unknown keys refused)
/// and checked as it checks it at start.
fn shipped<C: layerguard_runtime::HasRuntime + serde::de::DeserializeOwned>(
    file: &Path,
) -> anyhow::Result<C> {
    let mut cfg: C = layerguard_runtime::load_toml(Some(file))?;
    assert_eq!(cfg.runtime_mut().cell, "cell-1", "{}", file.display());
    cfg.check()
        .with_context(|| format!("{} is refused", file.display()))?;
    Ok(cfg)
}

#[test]
fn every_file_in_deploy_config_loads_as_its_service_config() -> anyhow::Result<()> {
    let mut seen = BTreeSet::new();
    for entry in std::fs::read_dir(path("deploy/config"))? {
        let file = entry?.path();
        let name = file
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_owned();
        match name.as_str() {
            "robot-io" => {
                let c: layerguard_robot_io::Config = shipped(&file)?;
                // It spells out the stock map, which is the default.
                assert_eq!(
                    c.io_map,
                    layerguard_robot_io::io_map::IoMapConfig::default()
                );
                assert_eq!(
                    c.io.group_outputs,
                    layerguard_robot_io::IoConfig::default().group_outputs
                );
            }
            "profiler" => {
                let c: layerguard_profiler::Config = shipped(&file)?;
                assert_eq!(c.sensor.source, layerguard_profiler::Source::Gige);
            }
            "pose-fusion" => drop(shipped::<layerguard_pose_fusion::Config>(&file)?),
            "cleaning" => drop(shipped::<layerguard_cleaning::Config>(&file)?),
            "inspector" => drop(shipped::<layerguard_inspector::Config>(&file)?),
            "alerting" => drop(shipped::<layerguard_alerting::Config>(&file)?),
            "viewer" => drop(shipped::<layerguard_viewer::Config>(&file)?),
            other => bail!("deploy/config/{other}: no service of that name"),
        }
        seen.insert(name);
    }
    let services = [
        "alerting",
        "cleaning",
        "inspector",
        "pose-fusion",
        "profiler",
        "robot-io",
        "viewer",
    ];
    assert_eq!(seen, BTreeSet::from(services.map(String::from)));
    Ok(())
}
