# Grafana-managed alert rules: the same six conditions as deploy/prometheus/rules.yml,
# evaluated by Grafana against the Prometheus datasource and sent to the contact point of
# contact-points.yaml by the policy of policies.yaml. Each rule: A is an instant PromQL
# query per cell, C a threshold on it (C is the condition).
apiVersion: 1
groups:
  - orgId: 1
    name: layerguard
    folder: layerguard
    interval: 10s
    rules:
      - uid: layerguard-defect-found
        title: Defect found
        condition: C
        data:
          - refId: A
            relativeTimeRange: {from: 300, to: 0}
            datasourceUid: layerguard-prometheus
            model:
              refId: A
              instant: true
              range: false
              # Seconds since the newest defect alert: fires for 2 minutes after each.
              expr: 'time() - max by (cell) (layerguard_alerting_last_defect_timestamp_seconds)'
          - refId: C
            datasourceUid: __expr__
            model:
              refId: C
              type: threshold
              expression: A
              conditions:
                - evaluator: {type: lt, params: [120]}
        noDataState: OK
        execErrState: Error
        for: 0s
        labels:
          severity: critical
        annotations:
          summary: "Surface defect found in cell {{ $labels.cell }}"
          description: "alerting raised a defect alert in the last 2 minutes; class, layer, window and location are on the dashboard and in Alertmanager's notification."
          __dashboardUid__: layerguard-cell
          __panelId__: "23"
      - uid: layerguard-pause-not-acknowledged
        title: Pause not acknowledged
        condition: C
        data:
          - refId: A
            relativeTimeRange: {from: 300, to: 0}
            datasourceUid: layerguard-prometheus
            model:
              refId: A
              instant: true
              range: false
              expr: 'sum by (cell) (increase(layerguard_alerting_alerts_total{kind="pause_not_acknowledged"}[5m])) or sum by (cell) (layerguard_alerting_alerts_total{kind="pause_not_acknowledged"} unless layerguard_alerting_alerts_total{kind="pause_not_acknowledged"} offset 5m)'
          - refId: C
            datasourceUid: __expr__
            model:
              refId: C
              type: threshold
              expression: A
              conditions:
                - evaluator: {type: gt, params: [0]}
        noDataState: OK
        execErrState: Error
        for: 0s
        labels:
          severity: critical
        annotations:
          summary: "A pause in cell {{ $labels.cell }} was not acknowledged"
          description: "robot-io did not acknowledge a pause before its deadline: stop the cell by hand."
          __dashboardUid__: layerguard-cell
          __panelId__: "4"
      - uid: layerguard-no-surface
        title: No part top in view
        condition: C
        data:
          - refId: A
            relativeTimeRange: {from: 300, to: 0}
            datasourceUid: layerguard-prometheus
            model:
              refId: A
              instant: true
              range: false
              expr: 'sum by (cell) (increase(layerguard_alerting_alerts_total{kind="no_surface"}[5m])) or sum by (cell) (layerguard_alerting_alerts_total{kind="no_surface"} unless layerguard_alerting_alerts_total{kind="no_surface"} offset 5m)'
          - refId: C
            datasourceUid: __expr__
            model:
              refId: C
              type: threshold
              expression: A
              conditions:
                - evaluator: {type: gt, params: [0]}
        noDataState: OK
        execErrState: Error
        for: 0s
        labels:
          severity: warning
        annotations:
          summary: "Cell {{ $labels.cell }} printed with no part top in view"
          description: "The laser was on with no part top in view for longer than alerting's max_blind_s: what was deposited then went uninspected."
          __dashboardUid__: layerguard-cell
          __panelId__: "21"
      - uid: layerguard-pipeline-down
        title: Pipeline down
        condition: C
        data:
          - refId: A
            relativeTimeRange: {from: 60, to: 0}
            datasourceUid: layerguard-prometheus
            model:
              refId: A
              instant: true
              range: false
              expr: 'max by (cell) (layerguard_alerting_pipeline_down)'
          - refId: C
            datasourceUid: __expr__
            model:
              refId: C
              type: threshold
              expression: A
              conditions:
                - evaluator: {type: gt, params: [0]}
        noDataState: OK
        execErrState: Error
        for: 0s
        labels:
          severity: critical
        annotations:
          summary: "Pipeline down in cell {{ $labels.cell }}"
          description: "A watched service lost its liveliness token (died or link cut) or reports went silent while the laser was on."
          __dashboardUid__: layerguard-cell
          __panelId__: "5"
      - uid: layerguard-profiles-dropped
        title: Profiles dropped
        condition: C
        data:
          - refId: A
            relativeTimeRange: {from: 60, to: 0}
            datasourceUid: layerguard-prometheus
            model:
              refId: A
              instant: true
              range: false
              expr: 'sum by (cell) (increase(layerguard_profiler_profiles_missing_total[1m]) or increase(layerguard_profiler_buffers_dropped_total[1m]) or increase(layerguard_pose_fusion_profiles_dropped_total[1m]))'
          - refId: C
            datasourceUid: __expr__
            model:
              refId: C
              type: threshold
              expression: A
              conditions:
                - evaluator: {type: gt, params: [0]}
        noDataState: OK
        execErrState: Error
        for: 1m
        labels:
          severity: warning
        annotations:
          summary: "Profiles lost in cell {{ $labels.cell }}"
          description: "The sensor lost profiles, the profiler dropped buffers or pose fusion dropped profiles for a minute."
          __dashboardUid__: layerguard-cell
          __panelId__: "16"
      - uid: layerguard-windows-dropped
        title: Windows dropped
        condition: C
        data:
          - refId: A
            relativeTimeRange: {from: 300, to: 0}
            datasourceUid: layerguard-prometheus
            model:
              refId: A
              instant: true
              range: false
              expr: 'sum by (cell) (increase(layerguard_cleaning_windows_dropped_total[5m]) or increase(layerguard_inspector_windows_dropped_total[5m]))'
          - refId: C
            datasourceUid: __expr__
            model:
              refId: C
              type: threshold
              expression: A
              conditions:
                - evaluator: {type: gt, params: [0]}
        noDataState: OK
        execErrState: Error
        for: 0s
        labels:
          severity: warning
        annotations:
          summary: "Analysis windows dropped in cell {{ $labels.cell }}"
          description: "cleaning or inspector dropped whole windows: those parts of the surface went unjudged."
          __dashboardUid__: layerguard-cell
          __panelId__: "16"
      - uid: layerguard-latency-high
        title: End-to-end latency high
        condition: C
        data:
          - refId: A
            relativeTimeRange: {from: 120, to: 0}
            datasourceUid: layerguard-prometheus
            model:
              refId: A
              instant: true
              range: false
              expr: 'histogram_quantile(0.99, sum by (cell, le) (rate(layerguard_inspector_latency_seconds_bucket[2m])))'
          - refId: C
            datasourceUid: __expr__
            model:
              refId: C
              type: threshold
              expression: A
              conditions:
                - evaluator: {type: gt, params: [0.5]}
        noDataState: OK
        execErrState: Error
        for: 1m
        labels:
          severity: warning
        annotations:
          summary: "End-to-end latency high in cell {{ $labels.cell }}"
          description: "p99 from a window's newest profile to its defect report is above 0.5 s (aim 0.25 s)."
          __dashboardUid__: layerguard-cell
          __panelId__: "13"
