# A simulated layerguard cell in containers: the Zenoh router (`zenohd`, run by
# `layerguard router`), the robot-controller and profiler emulators, the six services,
# Prometheus, Alertmanager, the alert inbox its notifications go to, and Grafana. The
# README (Deployment) has the commands.
#
#   online:  docker compose up --build -d          (builds deploy/docker/Dockerfile, pulls
#                                                   prom/prometheus, prom/alertmanager and
#                                                   grafana/grafana)
#   offline: deploy/docker/build-offline.sh
#            docker-compose -f compose.yaml -f deploy/compose/offline.yaml up -d
#
# The planner streams the layer of the scene (LAYERGUARD_SCENE, default the bulge) into the
# robot emulator once robot-io is up, so the planner starts last. Published ports are on 127.0.0.1 only:
# Grafana 3000, Prometheus 9090, Alertmanager 9093, the alert inbox 9095, the router 7447
# (mutual TLS: a client needs a certificate from the `certs` volume's CA),
# the robot emulator's sim link 5999, the services' /metrics and /health 9101-9106.

x-layerguard: &layerguard
  image: ${LAYERGUARD_IMAGE:-layerguard:latest}
  build:
    context: .
    dockerfile: deploy/docker/Dockerfile
    target: app
  restart: unless-stopped
  environment:
    RUST_LOG: ${RUST_LOG:-info,zenoh=warn}
  # SIGTERM ends every process cleanly; give it time before SIGKILL.
  stop_grace_period: 10s

x-health: &health
  interval: 2s
  timeout: 2s
  retries: 5
  start_period: 30s

services:
  certs:
    # The cell's CA and a certificate per service (`layerguard certs`), made once into the
    # `certs` volume: the bus is mutual TLS and the router's ACL knows each service by its
    # certificate (deploy/zenoh/router.json5). Kept across `down`/`up`; `down -v` drops it.
    <<: *layerguard
    restart: "no"
    network_mode: none
    environment:
      LAYERGUARD_CELL: ${LAYERGUARD_CELL:-cell-1}
    command: [sh, -c, 'test -f /var/lib/layerguard/certs/ca.pem || exec layerguard certs --out /var/lib/layerguard/certs --cell "$$LAYERGUARD_CELL" --host zenohd']
    volumes: ["certs:/var/lib/layerguard/certs"]

  zenohd:
    <<: *layerguard
    command: [layerguard, router, --zenoh-config, deploy/zenoh/router.json5,
              --listen, quic/0.0.0.0:7447, --certs, /var/lib/layerguard/certs]
    volumes: ["certs:/var/lib/layerguard/certs:ro"]
    depends_on:
      certs: {condition: service_completed_successfully}
    ports: ["127.0.0.1:7447:7447/udp"]
    healthcheck:
      <<: *health
      test: [CMD, listening, "7447", udp]

  robot-emulator:
    <<: *layerguard
    # --streamed: the robot prints what the planner streams (port 5002), not its raster.
    command: [layerguard-robot-emulator, --config, deploy/demo/robot-emulator.toml,
              --scene, "${LAYERGUARD_SCENE:-deploy/sim/bulge.toml}", --bind, 0.0.0.0,
              --streamed, --planner-port, "5002"]
    ports: ["127.0.0.1:5999:5999"]
    healthcheck:
      <<: *health
      # The sim link, not the command port: a client there starts the print.
      test: [CMD, listening, "5999"]

  profiler-emulator:
    <<: *layerguard
    command: [layerguard-profiler-emulator, --config, deploy/demo/profiler-emulator.toml,
              --scene, "${LAYERGUARD_SCENE:-deploy/sim/bulge.toml}",
              --listen, "0.0.0.0:7401", --robot, "robot-emulator:5999",
              --gige, profiler-emulator]
    depends_on:
      robot-emulator: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, listening, "7401"]

  cleaning:
    <<: *layerguard
    command: [layerguard-cleaning, --config, deploy/config/cleaning.toml,
              --cell, "${LAYERGUARD_CELL:-cell-1}", --mode, client,
              --zenoh-config, deploy/zenoh/server.json5, --connect, "quic/zenohd:7447",
              --certs, /var/lib/layerguard/certs, --metrics, "0.0.0.0:9104"]
    ports: ["127.0.0.1:9104:9104"]
    volumes: ["certs:/var/lib/layerguard/certs:ro"]
    depends_on:
      zenohd: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, curl, -fsS, -o, /dev/null, "http://127.0.0.1:9104/health"]

  inspector:
    <<: *layerguard
    command: [layerguard-inspector, --config, deploy/config/inspector.toml,
              --cell, "${LAYERGUARD_CELL:-cell-1}", --mode, client,
              --zenoh-config, deploy/zenoh/server.json5, --connect, "quic/zenohd:7447",
              --certs, /var/lib/layerguard/certs, --metrics, "0.0.0.0:9105"]
    ports: ["127.0.0.1:9105:9105"]
    volumes: ["certs:/var/lib/layerguard/certs:ro"]
    depends_on:
      zenohd: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, curl, -fsS, -o, /dev/null, "http://127.0.0.1:9105/health"]

  viewer:
    # The live 3D view: open ws://localhost:8765 in Foxglove or Lichtblick.
    <<: *layerguard
    command: [layerguard-viewer, --config, deploy/config/viewer.toml,
              --cell, "${LAYERGUARD_CELL:-cell-1}", --mode, client,
              --zenoh-config, deploy/zenoh/server.json5, --connect, "quic/zenohd:7447",
              --certs, /var/lib/layerguard/certs, --metrics, "0.0.0.0:9108"]
    ports: ["127.0.0.1:8765:8765", "127.0.0.1:9108:9108"]
    volumes: ["certs:/var/lib/layerguard/certs:ro"]
    depends_on:
      zenohd: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, curl, -fsS, -o, /dev/null, "http://127.0.0.1:9108/health"]

  alerting:
    <<: *layerguard
    command: [layerguard-alerting, --config, deploy/config/alerting.toml,
              --cell, "${LAYERGUARD_CELL:-cell-1}", --mode, client,
              --zenoh-config, deploy/zenoh/server.json5, --connect, "quic/zenohd:7447",
              --certs, /var/lib/layerguard/certs, --metrics, "0.0.0.0:9106"]
    ports: ["127.0.0.1:9106:9106"]
    volumes: ["certs:/var/lib/layerguard/certs:ro"]
    depends_on:
      zenohd: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, curl, -fsS, -o, /dev/null, "http://127.0.0.1:9106/health"]

  pose-fusion:
    <<: *layerguard
    command: [layerguard-pose-fusion, --config, deploy/config/pose-fusion.toml,
              --cell, "${LAYERGUARD_CELL:-cell-1}", --mode, client,
              --zenoh-config, deploy/zenoh/edge.json5, --connect, "quic/zenohd:7447",
              --certs, /var/lib/layerguard/certs, --metrics, "0.0.0.0:9103"]
    ports: ["127.0.0.1:9103:9103"]
    volumes: ["certs:/var/lib/layerguard/certs:ro"]
    depends_on:
      zenohd: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, curl, -fsS, -o, /dev/null, "http://127.0.0.1:9103/health"]

  profiler:
    <<: *layerguard
    command: [layerguard-profiler, --config, deploy/compose/config/profiler.toml,
              --cell, "${LAYERGUARD_CELL:-cell-1}", --mode, client,
              --zenoh-config, deploy/zenoh/edge.json5, --connect, "quic/zenohd:7447",
              --certs, /var/lib/layerguard/certs, --metrics, "0.0.0.0:9102"]
    ports: ["127.0.0.1:9102:9102"]
    volumes: ["certs:/var/lib/layerguard/certs:ro"]
    depends_on:
      zenohd: {condition: service_healthy}
      profiler-emulator: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, curl, -fsS, -o, /dev/null, "http://127.0.0.1:9102/health"]

  robot-io:
    <<: *layerguard
    command: [layerguard-robot-io, --config, deploy/compose/config/robot-io.toml,
              --cell, "${LAYERGUARD_CELL:-cell-1}", --mode, client,
              --zenoh-config, deploy/zenoh/edge.json5, --connect, "quic/zenohd:7447",
              --certs, /var/lib/layerguard/certs, --metrics, "0.0.0.0:9101"]
    ports: ["127.0.0.1:9101:9101"]
    # Last: its connection to the controller starts the print. pose-fusion is healthy only
    # once robot-io publishes the robot state, so it need only have started.
    volumes: ["certs:/var/lib/layerguard/certs:ro"]
    depends_on:
      robot-emulator: {condition: service_healthy}
      profiler: {condition: service_healthy}
      pose-fusion: {condition: service_started}
      cleaning: {condition: service_healthy}
      inspector: {condition: service_healthy}
      alerting: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, curl, -fsS, -o, /dev/null, "http://127.0.0.1:9101/health"]

  planner:
    # The cell's path planner: streams the layer (the raster over the scene's part) into
    # the controller's 48-slot motion ring on the emulator's planner port, keeping it full,
    # and stops at robot-io's first safe command (a paused print is not resumed by the rest
    # of its job). It ends by itself: after the layer, or at the pause.
    <<: *layerguard
    restart: "no"
    command: [layerguard, job, send, --raster, "${LAYERGUARD_SCENE:-deploy/sim/bulge.toml}",
              --controller, "robot-emulator:5002", --cell, "${LAYERGUARD_CELL:-cell-1}",
              --connect, "quic/zenohd:7447", --certs, /var/lib/layerguard/certs]
    volumes: ["certs:/var/lib/layerguard/certs:ro"]
    depends_on:
      robot-io: {condition: service_healthy}

  prometheus:
    image: ${LAYERGUARD_PROMETHEUS_IMAGE:-prom/prometheus:v2.53.4}
    restart: unless-stopped
    command: [--config.file=/etc/prometheus/prometheus.yml,
              --storage.tsdb.path=/prometheus, --storage.tsdb.retention.time=7d]
    volumes:
      - ./deploy/prometheus:/etc/prometheus:ro
    ports: ["127.0.0.1:9090:9090"]
    healthcheck:
      <<: *health
      test: [CMD, wget, -q, -O, /dev/null, "http://127.0.0.1:9090/-/ready"]

  alertmanager:
    # Routes Prometheus's alerts (deploy/alertmanager/alertmanager.yml) to the operator's
    # webhooks; its UI on http://127.0.0.1:9093. One instance: no cluster port.
    image: ${LAYERGUARD_ALERTMANAGER_IMAGE:-prom/alertmanager:v0.27.0}
    restart: unless-stopped
    command: [--config.file=/etc/alertmanager/alertmanager.yml, --storage.path=/alertmanager,
              --cluster.listen-address=]
    volumes:
      - ./deploy/alertmanager:/etc/alertmanager:ro
      - alertmanager-data:/alertmanager
    ports: ["127.0.0.1:9093:9093"]
    depends_on:
      alert-webhook: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, wget, -q, -O, /dev/null, "http://127.0.0.1:9093/-/healthy"]

  alert-webhook:
    # The default receiver of Alertmanager and Grafana: `layerguard alert-inbox` logs every
    # notification (docker compose logs alert-webhook) and serves the newest on
    # http://127.0.0.1:9095/notifications. Point the receivers at a chat or pager webhook
    # to reach a phone (README, "Alerts on a phone").
    <<: *layerguard
    command: [layerguard, alert-inbox, --listen, "0.0.0.0:9095"]
    ports: ["127.0.0.1:9095:9095"]
    healthcheck:
      <<: *health
      test: [CMD, curl, -fsS, -o, /dev/null, "http://127.0.0.1:9095/health"]

  grafana:
    image: ${LAYERGUARD_GRAFANA_IMAGE:-grafana/grafana:11.6.0}
    restart: unless-stopped
    environment:
      # No default password: set GRAFANA_ADMIN_PASSWORD (compose refuses to start without
      # it). Viewers log in; anonymous access is off (GF_AUTH_ANONYMOUS_ENABLED=true to allow).
      GF_SECURITY_ADMIN_PASSWORD: ${GRAFANA_ADMIN_PASSWORD:?set GRAFANA_ADMIN_PASSWORD, the Grafana admin password (no default)}
      GF_AUTH_ANONYMOUS_ENABLED: ${GRAFANA_ANONYMOUS:-false}
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: /etc/grafana/dashboards/layerguard.json
      # Where the contact point (deploy/grafana/provisioning/alerting) posts alerts: your
      # chat or pager webhook. By default the cell's alert inbox, which logs them.
      LAYERGUARD_ALERT_WEBHOOK_URL: ${LAYERGUARD_ALERT_WEBHOOK_URL:-http://alert-webhook:9095/grafana}
    volumes:
      - ./deploy/grafana/provisioning:/etc/grafana/provisioning:ro
      - ./deploy/grafana/dashboards:/etc/grafana/dashboards:ro
      # Alert state, history, users: kept when the container is recreated.
      - grafana-data:/var/lib/grafana
    ports: ["127.0.0.1:3000:3000"]
    depends_on:
      prometheus: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, wget, -q, -O, /dev/null, "http://127.0.0.1:3000/api/health"]

volumes:
  certs:
  grafana-data:
  alertmanager-data:
