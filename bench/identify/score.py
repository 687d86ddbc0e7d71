#!/usr/bin/env python3
"""Score `layerguard analyze` on a scansim data set (labels.jsonl + window_*.pcd).

    python3 bench/identify/score.py --data DIR [--bin target/release/layerguard] [--jobs 2]
        [--json OUT.json] [--cad-plane] [--min-area 3] [--radius 2]

Runs `BIN analyze DIR/FILE --layer-thickness T --json` for every window (with `--cad-plane`
also `--plane a,b,c,d`, the nominal top plane of the labels) and prints the overall accuracy,
the confusion matrix, the accuracy by part, nuisance tag and defect shape, the localisation
recall and precision, the false-alarm rate on defect-free windows and the analyze times.
A failed run counts as a wrong answer; the exit code is 1 if any run failed, else 0.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

CLASSES = ["none", "bulge", "dent", "wavy"]
MIN_GROUP = 2  # a group needs this many windows to be named the worst


def run_one(binary, data, rec, cad_plane, cwd, timeout):
    cmd = [binary, "analyze", os.path.join(data, rec["file"]), "--layer-thickness",
           repr(float(rec["layer_thickness"])), "--json"]
    if cad_plane:
        cmd += ["--plane=" + ",".join(repr(float(v)) for v in rec["plane"])]
    t0 = time.time()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=timeout)
    except subprocess.TimeoutExpired:
        return dict(ok=False, error="timeout after %ds" % timeout, wall_ms=timeout * 1e3)
    wall = (time.time() - t0) * 1e3
    if p.returncode != 0:
        return dict(ok=False, error="exit %d: %s" % (p.returncode, p.stderr.strip()[-300:]),
                    wall_ms=wall)
    try:
        out = json.loads(p.stdout)
        label = int(out["label"])
        defects = [dict(kind=d["kind"], centroid=[float(v) for v in d["centroid"]])
                   for d in out.get("defects", [])]
        total = float(out.get("timings", {}).get("total_ms", float("nan")))
    except Exception as e:  # noqa: BLE001 - any malformed output is a failed run
        return dict(ok=False, error="bad JSON output: %s" % e, wall_ms=wall)
    return dict(ok=True, label=label, defects=defects, total_ms=total, wall_ms=wall)


def pct(a, b):
    return "%5.1f%%" % (100.0 * a / b) if b else "   - "


def median(v):
    v = sorted(v)
    if not v:
        return float("nan")
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def group_table(title, groups):
    """groups: name -> [correct, total]; prints and returns the worst group."""
    print("\naccuracy by %s:" % title)
    worst = None
    for name in sorted(groups, key=lambda k: (-groups[k][1], k)):
        c, n = groups[name]
        print("  %-18s %4d/%-4d %s" % (name, c, n, pct(c, n)))
        if n >= MIN_GROUP and (worst is None or c / n < worst[1]):
            worst = (name, c / n, n)
    if worst:
        print("  worst %s: %s (%.1f%% of %d)" % (title, worst[0], 100 * worst[1], worst[2]))
    return worst


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--bin", default="target/release/layerguard")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", help="write the per-window results and the summary here")
    ap.add_argument("--cad-plane", action="store_true",
                    help="pass the nominal top plane of the labels as --plane")
    ap.add_argument("--min-area", type=float, default=3.0,
                    help="true regions smaller than this (mm2) do not count for the recall")
    ap.add_argument("--radius", type=float, default=2.0, help="xy match radius, mm")
    ap.add_argument("--timeout", type=int, default=120)
    ap.add_argument("--limit", type=int, default=0, help="only the first N windows")
    ap.add_argument("--min-group", type=int, default=2,
                    help="windows a group needs to be named the worst of its table")
    a = ap.parse_args()
    global MIN_GROUP
    MIN_GROUP = a.min_group

    with open(os.path.join(a.data, "labels.jsonl")) as f:
        recs = [json.loads(l) for l in f if l.strip()]
    if a.limit:
        recs = recs[:a.limit]
    binary = os.path.abspath(a.bin)
    if not os.path.isfile(binary):
        print("error: no binary at %s" % binary, file=sys.stderr)
        return 2
    # run from the repository root (the binary finds deploy/models/default.json there)
    cwd = os.path.dirname(os.path.dirname(os.path.dirname(binary)))
    if not os.path.isdir(os.path.join(cwd, "deploy")):
        cwd = os.getcwd()
    t0 = time.time()
    with ThreadPoolExecutor(max(1, a.jobs)) as ex:
        res = list(ex.map(lambda r: run_one(binary, a.data, r, a.cad_plane, cwd, a.timeout),
                          recs))
    elapsed = time.time() - t0

    n = len(recs)
    conf = [[0] * 4 for _ in range(4)]
    failed = []
    by_part, by_tag, by_shape = {}, {}, {}
    correct = 0
    rec_found = {"bulge": [0, 0], "dent": [0, 0]}
    dist3 = {"bulge": [], "dent": []}
    prec = {"bulge": [0, 0], "dent": [0, 0]}
    clean_alarm = [0, 0]
    totals, walls = [], []
    r2 = a.radius ** 2
    for rec, r in zip(recs, res):
        y = rec["label"]
        ok = r["ok"]
        pred = r["label"] if ok else -1
        if not ok:
            failed.append((rec["file"], r["error"]))
        else:
            conf[y][pred] += 1
            totals.append(r["total_ms"])
            walls.append(r["wall_ms"])
        hit = int(pred == y)
        correct += hit
        r["true_label"] = y
        r["file"] = rec["file"]
        for key, table in ((rec["part"], by_part), (rec["defect_shape"], by_shape)):
            g = table.setdefault(key, [0, 0])
            g[0] += hit
            g[1] += 1
        tags = rec.get("nuisances") or ["(no nuisance)"]
        for tg in tags:
            g = by_tag.setdefault(tg, [0, 0])
            g[0] += hit
            g[1] += 1
        pdef = r.get("defects", []) if ok else []
        if y == 0:
            clean_alarm[1] += 1
            clean_alarm[0] += int(len(pdef) > 0)
        # localisation recall: each true region of at least min-area
        for td in rec["defects"]:
            if td["area_mm2"] < a.min_area:
                continue
            k = td["kind"]
            rec_found[k][1] += 1
            best2, best3 = float("inf"), float("inf")
            for pd in pdef:
                if pd["kind"] != k:
                    continue
                dx = pd["centroid"][0] - td["centroid"][0]
                dy = pd["centroid"][1] - td["centroid"][1]
                dz = pd["centroid"][2] - td["centroid"][2]
                d2 = dx * dx + dy * dy
                if d2 < best2:
                    best2, best3 = d2, math.sqrt(d2 + dz * dz)
            if best2 <= r2:
                rec_found[k][0] += 1
                dist3[k].append(best3)
        # localisation precision: each located region against all true regions (any size)
        for pd in pdef:
            k = pd["kind"]
            prec[k][1] += 1
            for td in rec["defects"]:
                if td["kind"] != k:
                    continue
                dx = pd["centroid"][0] - td["centroid"][0]
                dy = pd["centroid"][1] - td["centroid"][1]
                if dx * dx + dy * dy <= r2:
                    prec[k][0] += 1
                    break

    print("scansim score: %s, %d windows, binary %s%s" % (a.data, n, binary,
                                                         ", CAD plane" if a.cad_plane else ""))
    print("\noverall accuracy: %d/%d = %s   (failed runs: %d)" % (correct, n, pct(correct, n),
                                                                 len(failed)))
    print("\nconfusion matrix (rows true, columns predicted):")
    print("  %-8s" % "" + "".join("%8s" % c for c in CLASSES) + "   recall")
    for i in range(4):
        row = conf[i]
        tot = sum(row) + sum(1 for rec, r in zip(recs, res) if not r["ok"] and rec["label"] == i)
        print("  %-8s" % CLASSES[i] + "".join("%8d" % v for v in row) + "   " + pct(row[i], tot))
    colsum = [sum(conf[i][j] for i in range(4)) for j in range(4)]
    print("  %-8s" % "precis." + "".join("%8s" % pct(conf[j][j], colsum[j]).strip()
                                         for j in range(4)))
    worst_part = group_table("part", by_part)
    worst_tag = group_table("nuisance tag (a window counts in each of its tags)", by_tag)
    worst_shape = group_table("defect shape", by_shape)

    print("\nlocalisation (match: same kind, centroid within %.1f mm in x,y; true regions >= %.1f "
          "mm2 for the recall):" % (a.radius, a.min_area))
    for k in ("bulge", "dent"):
        f_, t_ = rec_found[k]
        print("  recall    %-5s %4d/%-4d %s   3D distance of the matches: median %.2f mm, max "
              "%.2f mm" % (k, f_, t_, pct(f_, t_), median(dist3[k]) if dist3[k] else float("nan"),
                           max(dist3[k]) if dist3[k] else float("nan")))
    allf = sum(v[0] for v in rec_found.values())
    allt = sum(v[1] for v in rec_found.values())
    print("  recall    all   %4d/%-4d %s" % (allf, allt, pct(allf, allt)))
    for k in ("bulge", "dent"):
        print("  precision %-5s %4d/%-4d %s" % (k, prec[k][0], prec[k][1], pct(*prec[k])))
    pa = sum(v[0] for v in prec.values())
    pt = sum(v[1] for v in prec.values())
    print("  precision all   %4d/%-4d %s" % (pa, pt, pct(pa, pt)))
    print("  defect-free windows with any located region: %d/%d = %s"
          % (clean_alarm[0], clean_alarm[1], pct(*clean_alarm)))
    if totals:
        print("\nanalyze time (timings.total_ms): median %.0f ms, max %.0f ms; wall per run median "
              "%.0f ms, max %.0f ms; %d runs in %.1f s with %d jobs"
              % (median(totals), max(totals), median(walls), max(walls), len(totals), elapsed,
                 a.jobs))
    if failed:
        print("\nFAILED RUNS (%d, counted as wrong):" % len(failed))
        for f_, e in failed[:20]:
            print("  %s: %s" % (f_, e))
    if a.json:
        summary = dict(
            data=a.data, windows=n, accuracy=correct / n if n else None, failed=len(failed),
            confusion=conf, by_part=by_part, by_nuisance=by_tag, by_shape=by_shape,
            worst=dict(part=worst_part, nuisance=worst_tag, shape=worst_shape),
            recall={k: v for k, v in rec_found.items()}, precision=prec,
            clean_false_alarm=clean_alarm,
            median_dist3_mm={k: (median(v) if v else None) for k, v in dist3.items()},
            total_ms=dict(median=median(totals) if totals else None,
                          max=max(totals) if totals else None),
            cad_plane=a.cad_plane, min_area=a.min_area, radius=a.radius)
        with open(a.json, "w") as f:
            json.dump(dict(summary=summary, windows=res), f, indent=1)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
