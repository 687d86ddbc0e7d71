"""The dashboard against Grafana's own schema, as the maintained Python types of PyPI's
grafana-foundation-sdk (generated from Grafana's schemas; 11.6.0 as compose's Grafana) read
it: every key of the dashboard, of each panel and of each panel's options and field config
must be one the schema knows and keep its value through the SDK's decoder and encoder.
A key the schema does not know (a typo, a field of another version) is lost on the way:
that is what this reports. Run by tests/e2e/deploy_files.rs; by hand:

    python3 tests/e2e/grafana_schema.py deploy/grafana/dashboards/layerguard.json
"""
import copy
import importlib
import json
import sys

from grafana_foundation_sdk.cog import encoder
from grafana_foundation_sdk.models.dashboard import Dashboard

# Panel type -> the SDK module of its options and field config.
PANELS = {
    "timeseries": "timeseries",
    "stat": "stat",
    "state-timeline": "statetimeline",
    "table": "table",
    "bargauge": "bargauge",
    "gauge": "gauge",
}


def encoded(model):
    return json.loads(json.dumps(model, cls=encoder.JSONEncoder))


def differences(ours, theirs, where):
    out = []
    if isinstance(ours, dict) and isinstance(theirs, dict):
        for k, v in ours.items():
            if k not in theirs:
                out.append(f"{where}/{k}: not in the schema")
            else:
                out += differences(v, theirs[k], f"{where}/{k}")
    elif isinstance(ours, list) and isinstance(theirs, list):
        if len(ours) != len(theirs):
            out.append(f"{where}: {len(ours)} items became {len(theirs)}")
        for i, (a, b) in enumerate(zip(ours, theirs)):
            out += differences(a, b, f"{where}/{i}")
    elif ours != theirs:
        out.append(f"{where}: {ours!r} became {theirs!r}")
    return out


def problems(dashboard):
    out = differences(dashboard, encoded(Dashboard.from_json(dashboard)), "")
    for p in dashboard.get("panels", []):
        kind = p.get("type")
        if kind == "row":
            continue
        if kind not in PANELS:
            out.append(f"panel {p.get('title')!r}: type {kind!r} unknown here")
            continue
        module = importlib.import_module("grafana_foundation_sdk.models." + PANELS[kind])
        if "options" in p:
            out += differences(
                p["options"], encoded(module.Options.from_json(p["options"])),
                f"{p['title']}/options")
        custom = p.get("fieldConfig", {}).get("defaults", {}).get("custom")
        if custom is not None and hasattr(module, "FieldConfig"):
            out += differences(
                custom, encoded(module.FieldConfig.from_json(custom)),
                f"{p['title']}/fieldConfig/defaults/custom")
    return out


def main(path):
    with open(path) as f:
        dashboard = json.load(f)
    found = problems(dashboard)
    # The check itself: a misspelt key of a panel and of its options must be caught.
    typo = copy.deepcopy(dashboard)
    panel = next(p for p in typo["panels"] if p.get("type") in PANELS and "options" in p)
    panel["gridPoss"] = panel["gridPos"]
    panel["options"]["reduceOptionz"] = {}
    caught = problems(typo)
    if not any("gridPoss" in c for c in caught) or not any("reduceOptionz" in c for c in caught):
        print(f"the check misses injected typos: {caught}")
        return 2
    for p in found:
        print(p)
    print(f"{path}: {len(found)} problem(s) against grafana-foundation-sdk's schema")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
