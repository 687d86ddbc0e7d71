# Prometheus for a layerguard cell: scrapes every service's /metrics and evaluates
# rules.yml. As written it is compose.yaml's (targets are the compose service names); on
# an edge box plus analysis server, replace the hosts with the machines' names (robot-io,
# profiler and pose-fusion on the edge box, cleaning, inspector and alerting on the
# server). A second cell is a second set of targets with its own `cell` label.
#
# Check: promtool check config deploy/prometheus/prometheus.yml

global:
  # Short: a defect or a cut link shows within seconds (each scrape is a few kB).
  scrape_interval: 5s
  evaluation_interval: 5s

rule_files:
  - rules.yml

# Firing alerts go to Alertmanager (deploy/alertmanager/alertmanager.yml), which routes them
# to a person. compose.yaml's service name; elsewhere the host that runs it.
alerting:
  alertmanagers:
    - static_configs:
        - targets: ["alertmanager:9093"]

scrape_configs:
  - job_name: prometheus
    static_configs:
      - targets: ["localhost:9090"]

  - job_name: layerguard
    # A scraped label wins over the target's of the same name: alerting's
    # layerguard_alerting_service_up{service="cleaning"} names the watched service, not the
    # target (without this Prometheus renames it exported_service, and every row of the
    # dashboard's Services panel reads "alerting"). Metrics without the label get the
    # target's cell and service.
    honor_labels: true
    static_configs:
      # The edge box.
      - targets: ["robot-io:9101"]
        labels: {cell: cell-1, service: robot-io}
      - targets: ["profiler:9102"]
        labels: {cell: cell-1, service: profiler}
      - targets: ["pose-fusion:9103"]
        labels: {cell: cell-1, service: pose-fusion}
      # The analysis server.
      - targets: ["cleaning:9104"]
        labels: {cell: cell-1, service: cleaning}
      - targets: ["inspector:9105"]
        labels: {cell: cell-1, service: inspector}
      - targets: ["alerting:9106"]
        labels: {cell: cell-1, service: alerting}
      - targets: ["viewer:9108"]
        labels: {cell: cell-1, service: viewer}
