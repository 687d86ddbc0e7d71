# Alerting rules of a layerguard cell. Every rule has a unit test in rules.test.yml:
#   promtool check rules deploy/prometheus/rules.yml
#   promtool test rules deploy/prometheus/rules.test.yml
#
# Counters with labels (alerting's alerts_total{kind,severity}) appear only when first
# incremented, so `increase()` alone would miss the first alert of a kind (no sample at
# 0 before it). Those rules also fire on a series that exists now and did not 5 minutes
# ago: `x unless x offset 5m`.

groups:
  - name: layerguard
    rules:
      # Fires for 2 minutes after each defect alert (alerting's gauge holds the newest
      # one's time, and its labels where it is), then resolves: the robot stays paused
      # until the operator resumes it, whatever the alert's state.
      - alert: DefectFound
        expr: (time() - max by (cell) (layerguard_alerting_last_defect_timestamp_seconds)) < 120
        labels:
          severity: critical
        annotations:
          summary: "Surface defect found in cell {{ $labels.cell }}"
          location: >-
            {{ with printf "topk(1, layerguard_alerting_last_defect_timestamp_seconds{cell=%q})" $labels.cell | query }}{{ with first . }}x {{ .Labels.x_mm }} mm, y {{ .Labels.y_mm }} mm, z {{ .Labels.z_mm }} mm (workpiece frame), layer {{ .Labels.layer }}{{ end }}{{ end }}
          description: >-
            {{ with printf "topk(1, layerguard_alerting_last_defect_timestamp_seconds{cell=%q})" $labels.cell | query }}{{ with first . }}A {{ .Labels.class }} defect in window {{ .Labels.window }}, layer {{ .Labels.layer }}, at x {{ .Labels.x_mm }} mm, y {{ .Labels.y_mm }} mm.{{ end }}{{ end }}
            The pause decision and its acknowledgement are in the `alerts` messages and on
            the dashboard.

      - alert: PauseNotAcknowledged
        expr: >
          sum by (cell) (increase(layerguard_alerting_alerts_total{kind="pause_not_acknowledged"}[5m])) > 0
          or sum by (cell) (layerguard_alerting_alerts_total{kind="pause_not_acknowledged"}
            unless layerguard_alerting_alerts_total{kind="pause_not_acknowledged"} offset 5m) > 0
        labels:
          severity: critical
        annotations:
          summary: "A pause in cell {{ $labels.cell }} was not acknowledged"
          description: >-
            robot-io did not acknowledge a pause before its deadline: the robot may still be
            printing over a defect. Stop the cell by hand.

      # Fires for 5 minutes after alerting's NoSurface warning: the laser was on with no
      # part top in view for longer than its max_blind_s (no pause: the overrun past a
      # part's end is blind by design).
      - alert: NoSurfaceInView
        expr: >
          sum by (cell) (increase(layerguard_alerting_alerts_total{kind="no_surface"}[5m])) > 0
          or sum by (cell) (layerguard_alerting_alerts_total{kind="no_surface"}
            unless layerguard_alerting_alerts_total{kind="no_surface"} offset 5m) > 0
        labels:
          severity: warning
        annotations:
          summary: "Cell {{ $labels.cell }} printed with no part top in view"
          description: >-
            The laser was on while the profiler saw no part top for longer than alerting's
            max_blind_s: what was deposited then went uninspected. Check the sensor's
            alignment and window, and the scan path against the part.

      - alert: PipelineDown
        expr: max by (cell) (layerguard_alerting_pipeline_down) == 1
        labels:
          severity: critical
        annotations:
          summary: "Pipeline down in cell {{ $labels.cell }}"
          description: >-
            A watched service lost its liveliness token (the service died or its link was
            cut) or no defect report came while the laser was on; with the fail-safe on the
            robot is paused. layerguard_alerting_service_up names the missing services.

      - alert: ServiceDown
        expr: up{job="layerguard"} == 0
        for: 30s
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.service }} of cell {{ $labels.cell }} cannot be scraped"
          description: "Prometheus cannot reach {{ $labels.instance }}/metrics for 30 s."

      - alert: ProfilesDropped
        expr: >
          sum by (cell) (
            increase(layerguard_profiler_profiles_missing_total[1m])
            or increase(layerguard_profiler_buffers_dropped_total[1m])
            or increase(layerguard_pose_fusion_profiles_dropped_total[1m])
          ) > 0
        for: 1m
        labels:
          severity: warning
        annotations:
          summary: "Profiles lost in cell {{ $labels.cell }}"
          description: >-
            The sensor lost profiles, the profiler dropped buffers or pose fusion dropped
            profiles for a minute: parts of the surface go unchecked.

      - alert: WindowsDropped
        expr: >
          sum by (cell) (
            increase(layerguard_cleaning_windows_dropped_total[5m])
            or increase(layerguard_inspector_windows_dropped_total[5m])
          ) > 0
        labels:
          severity: warning
        annotations:
          summary: "Analysis windows dropped in cell {{ $labels.cell }}"
          description: >-
            cleaning or inspector dropped whole windows (behind, incomplete or failed):
            those parts of the surface went unjudged.

      - alert: EndToEndLatencyHigh
        expr: >
          histogram_quantile(0.99,
            sum by (cell, le) (rate(layerguard_inspector_latency_seconds_bucket[2m]))) > 0.5
        for: 1m
        labels:
          severity: warning
        annotations:
          summary: "End-to-end latency high in cell {{ $labels.cell }}"
          description: >-
            p99 from a window's newest profile to its defect report has been above 0.5 s
            for a minute (aim 0.25 s): a pause comes that much later.
