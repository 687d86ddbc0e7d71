# The edge box and the analysis server as two hosts: two Docker networks, `edge` and
# `analysis`, that Docker keeps apart, joined only by the Zenoh router (`zenohd`), which is
# on both. What tests/e2e/deploy_two_host.rs runs, and how to try a cut link by hand:
#
#   deploy/docker/build-offline.sh     # or build layerguard:latest from compose.yaml
#   LAYERGUARD_IMAGE=layerguard:offline \
#     docker-compose -p lg2 -f deploy/compose/two-host.yaml up -d
#   docker network disconnect lg2_edge lg2_zenohd_1                 # cut the link
#   docker network connect --alias zenohd lg2_edge lg2_zenohd_1     # restore it
#
# The scene is the defect-free block (LAYERGUARD_SCENE), so the only pause is the edge
# box's own fail-safe. Published on 127.0.0.1: the robot emulator's sim link 5999,
# robot-io 9101, cleaning 9104 and alerting 9106 (/metrics, /health).

x-layerguard: &layerguard
  image: ${LAYERGUARD_IMAGE:-layerguard:latest}
  build:
    context: ../..
    dockerfile: deploy/docker/Dockerfile
    target: app
  restart: unless-stopped
  environment:
    RUST_LOG: ${RUST_LOG:-info,zenoh=warn}
  stop_grace_period: 10s

x-health: &health
  interval: 2s
  timeout: 2s
  retries: 5
  start_period: 30s

networks:
  edge: {}
  analysis: {}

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

  # On the analysis server in a real cell; here the one container on both networks.
  zenohd:
    <<: *layerguard
    command: [layerguard, router, --zenoh-config, deploy/zenoh/router.json5,
              --listen, quic/0.0.0.0:7447, --certs, /var/lib/layerguard/certs]
    volumes: ["certs:/var/lib/layerguard/certs:ro"]
    depends_on:
      certs: {condition: service_completed_successfully}
    networks: [edge, analysis]
    healthcheck:
      <<: *health
      test: [CMD, listening, "7447", udp]

  # The edge box.
  robot-emulator:
    <<: *layerguard
    command: [layerguard-robot-emulator, --config, deploy/demo/robot-emulator.toml,
              --scene, "${LAYERGUARD_SCENE:-deploy/sim/clean.toml}", --bind, 0.0.0.0]
    networks: [edge]
    ports: ["127.0.0.1:5999:5999"]
    healthcheck:
      <<: *health
      test: [CMD, listening, "5999"]

  profiler-emulator:
    <<: *layerguard
    command: [layerguard-profiler-emulator, --config, deploy/demo/profiler-emulator.toml,
              --scene, "${LAYERGUARD_SCENE:-deploy/sim/clean.toml}",
              --listen, "0.0.0.0:7401", --robot, "robot-emulator:5999",
              --gige, profiler-emulator]
    networks: [edge]
    depends_on:
      robot-emulator: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, listening, "7401"]

  pose-fusion:
    <<: *layerguard
    command: [layerguard-pose-fusion, --config, deploy/config/pose-fusion.toml,
              --cell, "${LAYERGUARD_CELL:-cell-1}", --mode, client,
              --zenoh-config, deploy/zenoh/edge.json5, --connect, "quic/zenohd:7447",
              --certs, /var/lib/layerguard/certs, --metrics, "0.0.0.0:9103"]
    networks: [edge]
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
    networks: [edge]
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
    networks: [edge]
    ports: ["127.0.0.1:9101:9101"]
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

  # The analysis server.
  cleaning:
    <<: *layerguard
    command: [layerguard-cleaning, --config, deploy/config/cleaning.toml,
              --cell, "${LAYERGUARD_CELL:-cell-1}", --mode, client,
              --zenoh-config, deploy/zenoh/server.json5, --connect, "quic/zenohd:7447",
              --certs, /var/lib/layerguard/certs, --metrics, "0.0.0.0:9104"]
    networks: [analysis]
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
    networks: [analysis]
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
    networks: [analysis]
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
    networks: [analysis]
    ports: ["127.0.0.1:9106:9106"]
    volumes: ["certs:/var/lib/layerguard/certs:ro"]
    depends_on:
      zenohd: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: [CMD, curl, -fsS, -o, /dev/null, "http://127.0.0.1:9106/health"]

volumes:
  certs:
