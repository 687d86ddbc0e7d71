# Grafana dashboard provider: loads deploy/grafana/dashboards/*.json (mounted at
# /etc/grafana/dashboards by compose.yaml) into the folder "layerguard".
apiVersion: 1
providers:
  - name: layerguard
    orgId: 1
    folder: layerguard
    type: file
    disableDeletion: true
    allowUiUpdates: false
    updateIntervalSeconds: 30
    options:
      path: /etc/grafana/dashboards
      foldersFromFilesStructure: false
