# Unit tests of rules.yml, one or more per alerting rule:
#   promtool test rules deploy/prometheus/rules.test.yml
# Series notation: `a+bxN` is a, a+b, ... (N+1 samples), `_` a missing sample, one sample
# per `interval`.

rule_files:
  - rules.yml

evaluation_interval: 15s

tests:
  # DefectFound: fires for 2 minutes after a defect alert, naming where the defect is;
  # resolves; fires again, with the new place, on the next defect (alerting keeps one
  # series, the newest defect: the first goes stale when the second appears).
  - interval: 15s
    input_series:
      - series: 'layerguard_alerting_last_defect_timestamp_seconds{job="layerguard",instance="alerting:9106",cell="cell-1",service="alerting",class="bulge",layer="7",window="42",x_mm="12.3",y_mm="-4.5",z_mm="3.1"}'
        values: '_x20 300x19 stale'
      - series: 'layerguard_alerting_last_defect_timestamp_seconds{job="layerguard",instance="alerting:9106",cell="cell-1",service="alerting",class="dent",layer="9",window="77",x_mm="-2.0",y_mm="8.0",z_mm="3.9"}'
        values: '_x40 600x40'
      - series: 'layerguard_alerting_alerts_total{job="layerguard",instance="alerting:9106",cell="cell-1",service="alerting",kind="paused",severity="critical"}'
        values: '_x20 1x80'
    alert_rule_test:
      - eval_time: 4m
        alertname: DefectFound
        exp_alerts: []
      - eval_time: 6m
        alertname: DefectFound
        exp_alerts:
          - exp_labels: {severity: critical, cell: cell-1}
            exp_annotations:
              summary: "Surface defect found in cell cell-1"
              location: "x 12.3 mm, y -4.5 mm, z 3.1 mm (workpiece frame), layer 7"
              description: >-
                A bulge defect in window 42, layer 7, at x 12.3 mm, y -4.5 mm.
                The pause decision and its acknowledgement are in the `alerts` messages and on
                the dashboard.
      - eval_time: 8m
        alertname: DefectFound
        exp_alerts: []
      - eval_time: 11m
        alertname: DefectFound
        exp_alerts:
          - exp_labels: {severity: critical, cell: cell-1}
            exp_annotations:
              summary: "Surface defect found in cell cell-1"
              location: "x -2.0 mm, y 8.0 mm, z 3.9 mm (workpiece frame), layer 9"
              description: >-
                A dent defect in window 77, layer 9, at x -2.0 mm, y 8.0 mm.
                The pause decision and its acknowledgement are in the `alerts` messages and on
                the dashboard.
      - eval_time: 13m
        alertname: DefectFound
        exp_alerts: []
      # A pause is no pause failure.
      - eval_time: 6m
        alertname: PauseNotAcknowledged
        exp_alerts: []

  # PauseNotAcknowledged: robot-io never answered the pause.
  - interval: 15s
    input_series:
      - series: 'layerguard_alerting_alerts_total{job="layerguard",instance="alerting:9106",cell="cell-1",service="alerting",kind="pause_not_acknowledged",severity="critical"}'
        values: '_x8 1x40'
    alert_rule_test:
      - eval_time: 1m
        alertname: PauseNotAcknowledged
        exp_alerts: []
      - eval_time: 3m
        alertname: PauseNotAcknowledged
        exp_alerts:
          - exp_labels: {severity: critical, cell: cell-1}
            exp_annotations:
              summary: "A pause in cell cell-1 was not acknowledged"
              description: >-
                robot-io did not acknowledge a pause before its deadline: the robot may still be
                printing over a defect. Stop the cell by hand.

  # NoSurfaceInView: alerting's NoSurface warning, the first of its kind.
  - interval: 15s
    input_series:
      - series: 'layerguard_alerting_alerts_total{job="layerguard",instance="alerting:9106",cell="cell-1",service="alerting",kind="no_surface",severity="warning"}'
        values: '_x8 1x40'
    alert_rule_test:
      - eval_time: 1m
        alertname: NoSurfaceInView
        exp_alerts: []
      - eval_time: 3m
        alertname: NoSurfaceInView
        exp_alerts:
          - exp_labels: {severity: warning, cell: cell-1}
            exp_annotations:
              summary: "Cell cell-1 printed with no part top in view"
              description: >-
                The laser was on while the profiler saw no part top for longer than alerting's
                max_blind_s: what was deposited then went uninspected. Check the sensor's
                alignment and window, and the scan path against the part.
      - eval_time: 9m
        alertname: NoSurfaceInView
        exp_alerts: []

  # PipelineDown: while alerting's gauge is 1, and not after.
  - interval: 15s
    input_series:
      - series: 'layerguard_alerting_pipeline_down{job="layerguard",instance="alerting:9106",cell="cell-1",service="alerting"}'
        values: '0x8 1x8 0x8'
    alert_rule_test:
      - eval_time: 1m
        alertname: PipelineDown
        exp_alerts: []
      - eval_time: 3m
        alertname: PipelineDown
        exp_alerts:
          - exp_labels: {severity: critical, cell: cell-1}
            exp_annotations:
              summary: "Pipeline down in cell cell-1"
              description: >-
                A watched service lost its liveliness token (the service died or its link was
                cut) or no defect report came while the laser was on; with the fail-safe on the
                robot is paused. layerguard_alerting_service_up names the missing services.
      - eval_time: 5m
        alertname: PipelineDown
        exp_alerts: []

  # ServiceDown: a target that cannot be scraped for 30 s.
  - interval: 15s
    input_series:
      - series: 'up{job="layerguard",instance="inspector:9105",cell="cell-1",service="inspector"}'
        values: '1x4 0x10'
      - series: 'up{job="layerguard",instance="cleaning:9104",cell="cell-1",service="cleaning"}'
        values: '1x14'
    alert_rule_test:
      - eval_time: 1m15s
        alertname: ServiceDown
        exp_alerts: []
      - eval_time: 2m30s
        alertname: ServiceDown
        exp_alerts:
          - exp_labels:
              severity: critical
              job: layerguard
              instance: "inspector:9105"
              cell: cell-1
              service: inspector
            exp_annotations:
              summary: "inspector of cell cell-1 cannot be scraped"
              description: "Prometheus cannot reach inspector:9105/metrics for 30 s."

  # ProfilesDropped: the sensor's counter shows lost profiles for more than a minute; then
  # pose fusion drops profiles (its counter is labelled by reason).
  - interval: 15s
    input_series:
      - series: 'layerguard_profiler_profiles_missing_total{job="layerguard",instance="profiler:9102",cell="cell-1",service="profiler"}'
        values: '0x20 0+10x20 200x40'
      - series: 'layerguard_profiler_buffers_dropped_total{job="layerguard",instance="profiler:9102",cell="cell-1",service="profiler",reason="garbled"}'
        values: '0x80'
      - series: 'layerguard_pose_fusion_profiles_dropped_total{job="layerguard",instance="pose-fusion:9103",cell="cell-1",service="pose-fusion",reason="no_pose"}'
        values: '0x60 0+3x20'
    alert_rule_test:
      - eval_time: 4m
        alertname: ProfilesDropped
        exp_alerts: []
      - eval_time: 8m
        alertname: ProfilesDropped
        exp_alerts: &dropped
          - exp_labels: {severity: warning, cell: cell-1}
            exp_annotations:
              summary: "Profiles lost in cell cell-1"
              description: >-
                The sensor lost profiles, the profiler dropped buffers or pose fusion dropped
                profiles for a minute: parts of the surface go unchecked.
      - eval_time: 13m
        alertname: ProfilesDropped
        exp_alerts: []
      - eval_time: 18m
        alertname: ProfilesDropped
        exp_alerts: *dropped

  # WindowsDropped: cleaning drops one window; inspector drops none.
  - interval: 15s
    input_series:
      - series: 'layerguard_cleaning_windows_dropped_total{job="layerguard",instance="cleaning:9104",cell="cell-1",service="cleaning",reason="behind"}'
        values: '0x20 1x60'
      - series: 'layerguard_inspector_windows_dropped_total{job="layerguard",instance="inspector:9105",cell="cell-1",service="inspector",reason="behind"}'
        values: '0x80'
    alert_rule_test:
      - eval_time: 4m
        alertname: WindowsDropped
        exp_alerts: []
      - eval_time: 7m
        alertname: WindowsDropped
        exp_alerts:
          - exp_labels: {severity: warning, cell: cell-1}
            exp_annotations:
              summary: "Analysis windows dropped in cell cell-1"
              description: >-
                cleaning or inspector dropped whole windows (behind, incomplete or failed):
                those parts of the surface went unjudged.
      - eval_time: 15m
        alertname: WindowsDropped
        exp_alerts: []

  # EndToEndLatencyHigh: 20 reports a minute, all within 0.25 s for 5 minutes, then all
  # between 0.5 s and 1 s.
  - interval: 15s
    input_series:
      - series: 'layerguard_inspector_latency_seconds_bucket{job="layerguard",instance="inspector:9105",cell="cell-1",service="inspector",le="0.25"}'
        values: '0+5x20 100x20'
      - series: 'layerguard_inspector_latency_seconds_bucket{job="layerguard",instance="inspector:9105",cell="cell-1",service="inspector",le="0.5"}'
        values: '0+5x20 100x20'
      - series: 'layerguard_inspector_latency_seconds_bucket{job="layerguard",instance="inspector:9105",cell="cell-1",service="inspector",le="1"}'
        values: '0+5x20 105+5x19'
      - series: 'layerguard_inspector_latency_seconds_bucket{job="layerguard",instance="inspector:9105",cell="cell-1",service="inspector",le="+Inf"}'
        values: '0+5x20 105+5x19'
    alert_rule_test:
      - eval_time: 4m
        alertname: EndToEndLatencyHigh
        exp_alerts: []
      - eval_time: 9m
        alertname: EndToEndLatencyHigh
        exp_alerts:
          - exp_labels: {severity: warning, cell: cell-1}
            exp_annotations:
              summary: "End-to-end latency high in cell cell-1"
              description: >-
                p99 from a window's newest profile to its defect report has been above 0.5 s
                for a minute (aim 0.25 s): a pause comes that much later.
