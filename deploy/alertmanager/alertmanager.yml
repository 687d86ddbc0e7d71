# Alertmanager for layerguard cells: Prometheus (deploy/prometheus/prometheus.yml,
# `alerting:`) sends it the alerts of deploy/prometheus/rules.yml; it groups them per cell
# and alert, routes them by severity and posts them to webhooks. The URLs below are the
# cell's alert inbox (compose's `alert-webhook`, `layerguard alert-inbox`), which logs every
# notification: replace them with your pager's and chat's incoming webhooks to reach a phone
# (README, "Alerts on a phone"). Checked by `amtool check-config` and `amtool config routes
# test` in tests/e2e/deploy_files.rs.
route:
  receiver: operator-chat
  group_by: [cell, alertname]
  group_wait: 10s
  group_interval: 1m
  repeat_interval: 4h
  routes:
    # A defect, a pause not acknowledged, a pipeline or service down: a person now, and
    # again every 5 minutes while it lasts.
    - matchers: ['severity="critical"']
      receiver: operator-pager
      group_wait: 0s
      group_interval: 30s
      repeat_interval: 5m

inhibit_rules:
  # When a cell's pipeline is down, its services that cannot be scraped are the same
  # outage: PipelineDown silences that cell's ServiceDown.
  - source_matchers: ['alertname="PipelineDown"']
    target_matchers: ['alertname="ServiceDown"']
    equal: [cell]

receivers:
  - name: operator-pager
    webhook_configs:
      - url: http://alert-webhook:9095/pager
        send_resolved: true
  - name: operator-chat
    webhook_configs:
      - url: http://alert-webhook:9095/chat
        send_resolved: true
