#!/usr/bin/env python3
"""The hostile files of issue 11, made afresh (random bytes drawn anew on every run), each
given to `layerguard clean` (or `analyze --model` for the model file) as a user would.

    python3 bench/hostile/run.py [--bin target/debug/layerguard] [--out out/hostile]
                                 [--timeout 20] [--max-ratio 4]

Run from the repository root with the workspace built. For each file it prints the exit code,
the first line of the error, the wall time and the peak RSS (GNU time's %M), and the peak
RSS above the process's own baseline (the same command on a 3-point file) as a multiple of
the file's size. Exit code 0 when every file ends in exit 0 or 2 (a clear error) within the
timeout, never a signal or a panic, and above 1 MB of input the RSS over the baseline stays
within --max-ratio times the file (for compressed files: times what they declare, the data
they really hold).
"""

import argparse
import os
import random
import struct
import subprocess
import sys
import time
from pathlib import Path


def header(n, fields="x y z", size="4 4 4", types="F F F", count="1 1 1", data="binary", width=None):
    width = n if width is None else width
    return (f"VERSION .7\nFIELDS {fields}\nSIZE {size}\nTYPE {types}\nCOUNT {count}\n"
            f"WIDTH {width}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n").encode()


def binary(points):
    return header(len(points)) + b"".join(struct.pack("<fff", *p) for p in points)


def lzf_bomb(raw_len):
    """Valid LZF of `raw_len` zero bytes at the format's top ratio: one literal, then
    back-references of 264 bytes, one byte back."""
    out = bytearray([0, 0])
    done = 1
    while raw_len - done >= 264:
        out += bytes([0xE0, 255, 0])
        done += 264
    while done < raw_len:
        out += bytes([0, 0])
        done += 1
    return bytes(out)


def compressed(n, body, declared=None):
    declared = 12 * n if declared is None else declared
    return header(n, data="binary_compressed") + struct.pack("<II", len(body), declared) + body


def plate(rng, n, z=0.0):
    return [(rng.uniform(0, 40), rng.uniform(0, 20), z + rng.gauss(0, 0.01)) for _ in range(n)]


def files(rng):
    """(name, bytes, declared data size or None, command kind)."""
    out = []
    one = b"1 2 3 4\n"
    for name, width, count, ty in [
        ("ascii WIDTH 4000000000", "4000000000", "1", "U"),
        ("ascii COUNT 4000000000", "1", "4000000000", "U"),
        ("ascii WIDTH 2^61, U1", str(2**61), "1", "U"),
    ]:
        text = header(int(width), fields="x y z i", size="4 4 4 1", types=f"F F F {ty}",
                      count=f"1 1 1 {count}", data="ascii") + one
        out.append((name, text, None, "clean"))
    n = 33_333_333
    out.append(("4.5 MB binary_compressed declaring 400 MB", compressed(n, os.urandom(4_500_000)), None, "clean"))
    n = 357_913_941
    out.append(("48.8 MB binary_compressed declaring 4.29 GB",
                compressed(n, os.urandom(48_800_000), 12 * n), None, "clean"))
    n = 199_999_999
    out.append(("48.8 MB binary_compressed declaring 2.4 GB (under the caps)",
                compressed(n, os.urandom(48_800_000)), None, "clean"))
    n = 3_000_000
    bomb = lzf_bomb(12 * n)
    out.append((f"{len(bomb) / 1e6:.2f} MB valid LZF holding 36 MB of zeros", compressed(n, bomb), 12 * n, "clean"))
    out.append(("200 k identical points", binary([(1.5, -2.0, 3.25)] * 200_000), None, "clean"))
    n = 50_000_000 // 12
    out.append(("valid header, 50 MB of random floats", header(n) + os.urandom(12 * n), None, "clean"))
    for gap in (1e6, 3e3):
        pts = plate(rng, 1000) + [(gap + x, y, z) for x, y, z in plate(rng, 1000)]
        out.append((f"2000 points in two clusters {gap / 1e3:g} m apart", binary(pts), None, "clean"))
    pts = plate(rng, 20_000)
    pts[rng.randrange(len(pts))] = (1e30, 0.0, 0.0)
    out.append(("one point at 1e30 in a good plate", binary(pts), None, "clean"))
    # A crowd below f32's resolution off the median of a cloud no grid suits.
    pts = ([(1e6 + rng.uniform(0, 5), rng.uniform(0, 5), 0.0) for _ in range(6000)]
           + [(rng.uniform(0, 5), 1e6 + rng.uniform(0, 5), 0.0) for _ in range(6000)]
           + [(rng.uniform(0, 0.1), rng.uniform(0, 0.1), rng.uniform(0, 0.1)) for _ in range(5000)])
    out.append(("a crowd of 5000 within 0.1 mm, two patches 1 km out", binary(pts), None, "clean"))
    model = Path("deploy/models/default.json").read_text()
    import json
    m = json.loads(model)

    def empty_machines(v):
        if isinstance(v, dict):
            return {k: ([] if k == "machines" else empty_machines(x)) for k, x in v.items()}
        if isinstance(v, list):
            return [empty_machines(x) for x in v]
        return v
    out.append(("model file with machines: []", json.dumps(empty_machines(m)).encode(), None, "model"))
    out.append(("model file cut in half", model[: len(model) // 2].encode(), None, "model"))
    return out


def run(cmd, timeout):
    t = time.monotonic()
    try:
        p = subprocess.run(["/usr/bin/time", "-f", "RSS %M"] + cmd, capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, "timeout", time.monotonic() - t, 0
    lines = p.stderr.strip().splitlines()
    rss = int(lines[-1].split()[1]) * 1024 if lines and lines[-1].startswith("RSS") else 0
    rc = p.returncode
    err = next((l for l in lines if l.startswith("error") or "panicked" in l), "")
    if "Command terminated by signal" in p.stderr:
        rc = -1
    return rc, err, time.monotonic() - t, rss


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/debug/layerguard")
    ap.add_argument("--out", default="out/hostile")
    ap.add_argument("--timeout", type=float, default=20.0)
    ap.add_argument("--max-ratio", type=float, default=4.0)
    ap.add_argument("--seed", type=int, default=None)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = random.Random(a.seed)
    small = out / "small.pcd"
    small.write_bytes(binary([(0, 0, 0), (1, 0, 0), (0, 1, 0)]))
    cloud = out / "window.pcd"
    cloud.write_bytes(binary(plate(rng, 5000)))

    def command(kind, path):
        if kind == "model":
            return [a.bin, "analyze", str(cloud), "--layer-thickness", "0.5", "--model", str(path)]
        return [a.bin, "clean", str(path), "-o", str(out / "cleaned.pcd")]

    base = {k: run(command(k, small if k == "clean" else Path("deploy/models/default.json")), a.timeout)[3]
            for k in ("clean", "model")}
    bad = 0
    print(f"{'file':58} {'MB':>7} {'exit':>4} {'s':>6} {'RSS MB':>7} {'over':>6}  error")
    for name, data, declared, kind in files(rng):
        path = out / "input.bin"
        path.write_bytes(data)
        rc, err, took, rss = run(command(kind, path), a.timeout)
        size = declared or len(data)
        over = max(0, rss - base[kind]) / size
        ok = rc in (0, 2) and "panicked" not in err and (size < 1e6 or over <= a.max_ratio)
        bad += not ok
        print(f"{name:58} {len(data) / 1e6:7.2f} {str(rc):>4} {took:6.2f} {rss / 1e6:7.1f} "
              f"{over:5.2f}x  {'' if ok else 'FAIL '}{err[:110]}")
    path.unlink(missing_ok=True)
    print(f"baseline RSS: clean {base['clean'] / 1e6:.1f} MB, analyze {base['model'] / 1e6:.1f} MB")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
