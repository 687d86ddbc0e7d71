#!/usr/bin/env python3
"""The pause's latency budget, stage by stage, over repeated demo runs.

    python3 bench/latency/run.py [--bin target/release/layerguard] [--runs 20]
        [--scenes bulge,dent,wavy] [--clean-runs 0] [--json OUT.json]

Runs `BIN demo --json --scene deploy/sim/SCENE.toml` RUNS times per scene, one at a time
(the demo uses the cell's fixed ports), and prints, per stage of `stages` in its summary,
p50, p90, p99 and the worst run, per scene and over all runs:

- window_wait: from the last robot sample with the line over the defect to the newest
  profile of the window that holds it whole;
- to_segmented: from that profile to the segmented window on the bus (capture, pose fusion,
  windowing, cleaning), of which clean is the cleaning service's own figure;
- inspection: from the segmented window to its defect report (identify: the inspector's own);
- alert_decision: from the report to the pause command;
- controller: from the command to robot-io's OK (robot-io and the controller's round trip);
- end_to_end: from the last sample over the defect to the OK;
- standing: from the OK to the first logger sample showing the robot standing.

Every figure is an arrival on the bus at the demo's observer, on the machine's one clock.
A run that does not end as its scene expects is counted and listed, not timed.
`--clean-runs N` also runs the defect-free scene N times and counts the pauses (the
false-pause check). Exit code 1 if any run failed.
"""

import argparse
import json
import math
import os
import subprocess
import sys

STAGES = ["window_wait_ms", "to_segmented_ms", "clean_ms", "inspection_ms", "identify_ms",
          "alert_decision_ms", "controller_ms", "end_to_end_ms", "standing_ms"]


def quantile(values, q):
    """The q-quantile, nearest rank (p99 of 20 runs is the worst)."""
    v = sorted(values)
    if not v:
        return float("nan")
    return v[min(len(v) - 1, max(0, math.ceil(q * len(v)) - 1))]


def run_demo(binary, scene, root, timeout):
    cmd = [binary, "demo", "--json", "--scene", scene]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=root, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, "timeout after %d s" % timeout
    try:
        return json.loads(p.stdout), None if p.returncode == 0 else "exit %d" % p.returncode
    except json.JSONDecodeError:
        return None, "exit %d, no JSON: %s" % (p.returncode, p.stderr.strip()[-300:])


def table(title, rows):
    print(title)
    print("  %-18s %8s %8s %8s %8s  %s" % ("stage", "p50", "p90", "p99", "worst", "runs"))
    for stage in STAGES:
        v = [r[stage] for r in rows if r.get(stage) is not None]
        if not v:
            continue
        print("  %-18s %8.1f %8.1f %8.1f %8.1f  %d" % (
            stage.removesuffix("_ms"), quantile(v, 0.5), quantile(v, 0.9), quantile(v, 0.99),
            max(v), len(v)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", default="target/release/layerguard")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--scenes", default="bulge,dent,wavy")
    ap.add_argument("--clean-runs", type=int, default=0)
    ap.add_argument("--timeout", type=int, default=180)
    ap.add_argument("--json", help="write every run's stages here")
    a = ap.parse_args()
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    binary = os.path.abspath(os.path.join(root, a.bin)) if not os.path.isabs(a.bin) else a.bin
    runs, failed = [], []
    for scene in a.scenes.split(","):
        for i in range(a.runs):
            v, err = run_demo(binary, "deploy/sim/%s.toml" % scene, root, a.timeout)
            stages = (v or {}).get("stages")
            if err or v is None or v.get("outcome") != "paused_after_defect" or not stages:
                failed.append((scene, i, err or (v or {}).get("outcome")))
                print("run %s %d: %s" % (scene, i, failed[-1][2]), file=sys.stderr)
                continue
            stages["scene"] = scene
            runs.append(stages)
            print("run %s %d: end to end %.0f ms" % (scene, i, stages["end_to_end_ms"]),
                  file=sys.stderr)
    false_pauses = 0
    for i in range(a.clean_runs):
        v, err = run_demo(binary, "deploy/sim/clean.toml", root, a.timeout)
        outcome = (v or {}).get("outcome")
        if outcome != "completed_without_pause":
            false_pauses += outcome is not None and outcome.startswith("paused")
            failed.append(("clean", i, err or outcome))
    for scene in a.scenes.split(","):
        table("scene %s, ms" % scene, [r for r in runs if r["scene"] == scene])
    table("all scenes, ms", runs)
    if a.clean_runs:
        print("defect-free scene: %d of %d runs paused" % (false_pauses, a.clean_runs))
    if failed:
        print("failed runs: %s" % failed)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(dict(runs=runs, failed=failed, false_pauses=false_pauses), f, indent=1)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
