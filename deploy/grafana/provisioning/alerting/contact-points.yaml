# Grafana contact point of a layerguard cell: a webhook (a chat, pager or ticket system's
# incoming webhook). Grafana replaces $LAYERGUARD_ALERT_WEBHOOK_URL from its environment;
# compose.yaml passes it through, by default the cell's alert inbox
# (http://alert-webhook:9095/grafana, `layerguard alert-inbox`, which logs every alert).
apiVersion: 1
contactPoints:
  - orgId: 1
    name: layerguard-operator
    receivers:
      - uid: layerguard-operator-webhook
        type: webhook
        disableResolveMessage: false
        settings:
          url: $LAYERGUARD_ALERT_WEBHOOK_URL
          httpMethod: POST
