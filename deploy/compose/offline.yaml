# The offline images (deploy/docker/build-offline.sh) for compose.yaml, on a machine with
# no image registry:
#
#   deploy/docker/build-offline.sh
#   docker-compose -f compose.yaml -f deploy/compose/offline.yaml up -d
#
# Same services, same commands; only the images differ. Grafana has no Debian package, so
# it cannot be built offline: it gets a profile here and starts only when asked for
# (--profile grafana) on a machine that can pull grafana/grafana.

x-offline: &offline
  image: ${LAYERGUARD_IMAGE:-layerguard:offline}

services:
  certs: *offline
  zenohd: *offline
  robot-emulator: *offline
  profiler-emulator: *offline
  cleaning: *offline
  inspector: *offline
  alerting: *offline
  viewer: *offline
  pose-fusion: *offline
  profiler: *offline
  robot-io: *offline
  planner: *offline
  alert-webhook: *offline
  prometheus:
    image: ${LAYERGUARD_PROMETHEUS_IMAGE:-layerguard-prometheus:offline}
  alertmanager:
    image: ${LAYERGUARD_ALERTMANAGER_IMAGE:-layerguard-alertmanager:offline}
  grafana:
    profiles: [grafana]
