#!/usr/bin/env python3
"""Soak the whole simulated cell: `layerguard demo` on a defect-free part large enough to
print for MINUTES, every emulator at its configured full rate, while this script samples each
process's resident memory and open file descriptors and, at the end, every drop counter.

    python3 bench/soak/run.py [--minutes 10] [--bin target/debug/layerguard] [--every 10]

Run from the repository root, with the workspace built and nothing else on the demo's ports.
It writes the scene to out/soak/soak.toml (deploy/sim/clean.toml with the part and its raster
stretched to last MINUTES) and the demo's output to out/soak/. It prints one line per sample,
then per process: RSS after the first minute and at the end (growth in %), file descriptors
(min and max), and every non-zero counter whose name says dropped, rejected or failed.
Exit code 0 when the demo printed the whole layer with no pause, every service's RSS grew
less than 5 % over the second half of the run (the growth since the first minute is printed
too: the allocator's warm-up) and no service's file descriptor count grew.
"""

import argparse
import os
import re
import subprocess
import sys
import time
import urllib.request

PROCS = ["robot-io", "profiler", "pose-fusion", "cleaning", "inspector", "alerting",
         "robot-emulator", "profiler-emulator"]
METRICS = {"robot-io": 9101, "profiler": 9102, "pose-fusion": 9103, "cleaning": 9104,
           "inspector": 9105, "alerting": 9106}
DROPS = re.compile(r"^(layerguard_\w*(dropped|rejected|failed|failures|over_deadline)\w*)(\{[^}]*\})? (\S+)$")


def scene(minutes):
    """clean.toml with as many 40 mm passes at 25 mm/s as fill `minutes` (the part up to 140 mm wide)."""
    text = open("deploy/sim/clean.toml").read()
    length, overrun, speed = 40.0, 40.0, 25.0
    passes = max(2, int(minutes * 60 * speed / (length + 2 * overrun)))
    width = min(140.0, 2.5 * passes)
    pitch = width / passes
    for key, value in [("length", length), ("width", width), ("track_pitch", pitch),
                       ("overrun", overrun), ("speed", speed)]:
        text, n = re.subn(r"(?m)^%s\s*=\s*[0-9.]+" % key, "%s = %r" % (key, value), text)
        assert n == 1, key
    return text, passes


def pid_of(name):
    program = "layerguard-" + name
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            argv0 = open("/proc/%s/cmdline" % entry, "rb").read().split(b"\0")[0].decode()
        except OSError:
            continue
        if os.path.basename(argv0) == program:
            return int(entry)
    return None


def sample(pid):
    try:
        rss = next(int(l.split()[1]) for l in open("/proc/%d/status" % pid)
                   if l.startswith("VmRSS:"))
        fds = len(os.listdir("/proc/%d/fd" % pid))
        return rss, fds
    except (OSError, StopIteration):
        return None


def drops(port):
    try:
        text = urllib.request.urlopen("http://127.0.0.1:%d/metrics" % port, timeout=3).read().decode()
    except OSError:
        return {}
    out = {}
    for line in text.splitlines():
        m = DROPS.match(line)
        if m and float(m.group(4)) != 0.0:
            out[m.group(1) + (m.group(3) or "")] = float(m.group(4))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--bin", default="target/debug/layerguard")
    ap.add_argument("--every", type=float, default=10.0, help="seconds between samples")
    a = ap.parse_args()
    os.makedirs("out/soak", exist_ok=True)
    text, passes = scene(a.minutes)
    open("out/soak/soak.toml", "w").write(text)
    print("soak: %d passes, about %.1f min of printing" % (passes, a.minutes), flush=True)
    demo = subprocess.Popen(
        [a.bin, "demo", "--scene", "out/soak/soak.toml", "--out", "out/soak/run", "--json",
         "--timeout-s", str(a.minutes * 60 * 1.5 + 120)],
        stdout=open("out/soak/demo.json", "w"), stderr=open("out/soak/demo.log", "w"))
    t0 = time.time()
    series = {p: [] for p in PROCS}
    last_drops = {}
    while demo.poll() is None:
        time.sleep(a.every)
        now = time.time() - t0
        line = []
        for p in PROCS:
            pid = pid_of(p)
            s = sample(pid) if pid else None
            if s:
                series[p].append((now, pid, s[0], s[1]))
                line.append("%s %.0fM/%dfd" % (p, s[0] / 1024, s[1]))
        for p, port in METRICS.items():
            d = drops(port)
            if d:
                last_drops[p] = d
        print("%6.0f s  %s" % (now, "  ".join(line)), flush=True)
    print()
    ok = True
    for p in PROCS:
        pts = series[p]
        if not pts:
            print("%-18s never seen" % p)
            ok = False
            continue
        pids = {x[1] for x in pts}
        warm = [x for x in pts if x[0] >= 60.0] or pts
        half = [x for x in pts if x[0] >= pts[-1][0] / 2] or pts
        fds = [x[3] for x in warm]
        # RSS at a point: the median of three samples (a window's buffers come and go).
        at = lambda xs: sorted(x[2] for x in xs)[len(xs) // 2]
        first, mid, last = at(warm[:3]), at(half[:3]), at(half[-3:])
        growth = 100.0 * (last - first) / max(first, 1)
        leak = 100.0 * (last - mid) / max(mid, 1)
        verdict = ""
        # A leak grows all along; the allocator's warm-up stops: judged on the second half.
        if p in METRICS and (leak >= 5.0 or fds[-1] > fds[0] or len(pids) > 1):
            verdict = "  <- over the limits" if len(pids) == 1 else "  <- restarted"
            ok = False
        print("%-18s RSS %6.1f (1 min) %6.1f (half) %6.1f MiB (end): %+5.1f %% since 1 min, %+5.1f %% "
              "over the second half  fds %d..%d%s" % (
                  p, first / 1024, mid / 1024, last / 1024, growth, leak, min(fds), max(fds), verdict))
    for p, d in sorted(last_drops.items()):
        for k, v in sorted(d.items()):
            print("%-18s %s %g" % (p, k, v))
    summary = open("out/soak/demo.json").read()
    outcome = re.search(r'"outcome":\s*"(\w+)"', summary)
    print("demo exit %d, outcome %s, %.1f min" % (
        demo.returncode, outcome.group(1) if outcome else "?", (time.time() - t0) / 60))
    if not outcome or outcome.group(1) != "completed_without_pause":
        ok = False
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
