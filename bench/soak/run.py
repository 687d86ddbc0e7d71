#!/usr/bin/env python3
"""Soak the whole simulated cell: `layerguard demo` on a defect-free part large enough to
print for MINUTES, every emulator at its configured full rate, while this script samples each
process's resident memory and open file descriptors and, at the end, every drop counter.

    python3 bench/soak/run.py [--minutes 10] [--bin target/debug/layerguard] [--every 10]

Run from the repository root, with the workspace built and nothing else on the demo's ports.
It writes the scene to out/soak/soak.toml (deploy/sim/clean.toml with the part and its raster
stretched to last MINUTES) and the demo's output to out/soak/. It prints one line per sample,
then per process: its peak RSS in each third of the run after the first minute (growth in
%), file descriptors (min and max), and every non-zero counter whose name says dropped,
rejected or failed.
Exit code 0 when the demo printed the whole layer with no pause, no service's peak RSS in
the last third of the run (after its first minute) is 5 % or more above its peak in the
middle third (a window's buffers swing the RSS between samples; a leak raises the peak all
along), and no service's file descriptor count grew. Each change of a drop counter is
printed with the sample it was seen at, so that every drop can be placed in time.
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
        new = []
        for p, port in METRICS.items():
            d = drops(port)
            for k, v in sorted(d.items()):
                was = last_drops.get(p, {}).get(k, 0.0)
                if v != was:
                    new.append("%s %s %+g" % (p, k.replace("layerguard_", ""), v - was))
            if d:
                last_drops[p] = d
        print("%6.0f s  %s" % (now, "  ".join(line)), flush=True)
        for n in new:
            print("          drop: %s" % n, flush=True)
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
        fds = [x[3] for x in warm]
        # A window's buffers come and go (RSS swings by a window's worth between samples),
        # so the measure is the high-water mark: the highest RSS of the last third of the
        # run against the highest of the middle third. A leak raises it all along; the
        # allocator's warm-up and a window's buffers do not.
        third = len(warm) // 3 or 1
        first = max(x[2] for x in warm[:third])
        mid = max(x[2] for x in warm[third:2 * third] or warm)
        last = max(x[2] for x in warm[2 * third:] or warm)
        growth = 100.0 * (last - first) / max(first, 1)
        leak = 100.0 * (last - mid) / max(mid, 1)
        verdict = ""
        if p in METRICS and (leak >= 5.0 or fds[-1] > fds[0] or len(pids) > 1):
            verdict = "  <- over the limits" if len(pids) == 1 else "  <- restarted"
            ok = False
        print("%-18s peak RSS %6.1f (1st third) %6.1f (2nd) %6.1f MiB (3rd): %+5.1f %% over the run, "
              "%+5.1f %% over the last third  fds %d..%d%s" % (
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
