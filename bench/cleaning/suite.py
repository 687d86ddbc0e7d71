#!/usr/bin/env python3
"""Cleaning-stage benchmark that cannot flatter us: layerguard vs PCL vs Open3D, whole processes.

The suite writes its own scans (numpy, seeded; not the project's `scan` example), each as a
laser line profiler writes it (binary PCD, HEIGHT 1, profile after profile) and as an
unorganised copy (the same points in a random order, which forces layerguard's general
k-d tree / grid path). For every scan and every k it times, as whole processes pinned to
one core (taskset, OMP_NUM_THREADS=1; wall time measured here around subprocess.run):

- `layerguard clean` on the unorganised file (general path) and on the profile-ordered
  file (profile path, found from the point order: the layout it reports is shown), plus
  the general path on two threads without pinning (the outlier filter's two-core speed-up);
- PCL's `pcl_outlier_removal` -> `pcl_voxel_grid` -> `pcl_sac_segmentation_plane` chain;
- Open3D's remove_statistical_outlier(k + 1) -> voxel_down_sample -> segment_plane in one
  python process;

together with the stage times each tool reports. PCL and Open3D run on both files and the
ratios use their faster run, every measurement is the minimum over `--repeat` rounds (the
same rule for every tool), and layerguard's whole process does more than the others
(its segmentation runs up to three RANSAC planes and a height-field cut where the others
fit one plane).

Identity with PCL, on every scan and k (untimed runs; exit status 1 on a mismatch):
- layerguard's point counts after the outlier filter and after the voxel grid equal PCL's;
- voxel centroids: `layerguard clean -o` writes only the segmented top surface, which is a
  subset of its voxel grid output; every one of those points must be one of PCL's voxel
  centroids (within --voxel-tol mm);
- outlier filter: `layerguard clean` cannot write the filter's output, so it is run again
  with a voxel leaf so small that every kept point is its own voxel (its centroid is the
  point, bit for bit) and the segmented output is raw filtered points; once more on a copy
  with z negated (the filter's result is exactly mirrored: distances do not change), which
  turns the substrate into the top. Every point of both outputs must be, bit for bit, one
  of the points PCL kept; the report gives the share of PCL's kept points so verified.

Usage (from the repository root; needs `taskset`, Debian's pcl-tools, `pip install open3d`):
    python3 bench/cleaning/suite.py [--bin target/release/layerguard] [--k 10,20,30]
        [--sor-std 1.0] [--voxel 0.1] [--ransac-threshold 0.05] [--ransac-iterations 1000]
        [--scans DIR] [--quick] [--repeat 1] [--json FILE]
"""
import argparse
import dataclasses
import json
import os
import pathlib
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time

# The suite's own numpy/Open3D work stays on one thread (the measured tools are pinned).
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
GENERATOR_VERSION = 1
PITCH = 0.04  # mm between points across the laser line
XYZ_BYTES = np.dtype((np.void, 12))


# ----------------------------------------------------------------------------- PCD I/O


def write_pcd(path, xyz):
    """Binary PCD v0.7, x y z float32 little-endian, unorganised (HEIGHT 1)."""
    xyz = np.ascontiguousarray(xyz, dtype="<f4")
    n = len(xyz)
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    )
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(xyz.tobytes())
    tmp.replace(path)


def read_pcd(path, workdir):
    """x, y, z of a PCD file as an (N, 3) float32 array (ascii or binary; a
    binary_compressed file is first turned into binary by PCL's own converter)."""
    raw = pathlib.Path(path).read_bytes()
    head, fields = {}, []
    pos = 0
    while True:
        end = raw.index(b"\n", pos)
        line = raw[pos:end].decode("ascii").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        head[key.upper()] = vals
        if key.upper() == "DATA":
            break
    fields = head["FIELDS"]
    sizes = [int(s) for s in head["SIZE"]]
    types = head["TYPE"]
    counts = [int(c) for c in head.get("COUNT", ["1"] * len(fields))]
    n = int(head["POINTS"][0])
    data = head["DATA"][0].lower()
    if data == "binary_compressed":
        conv = pathlib.Path(workdir) / (pathlib.Path(path).stem + ".bin.pcd")
        sh(["pcl_convert_pcd_ascii_binary", str(path), str(conv), "1"])
        out = read_pcd(conv, workdir)
        conv.unlink()
        return out
    kind = {"F": "f", "I": "i", "U": "u"}
    dt = np.dtype([(f, f"<{kind[t]}{s}", (c,)) if c > 1 else (f, f"<{kind[t]}{s}")
                   for f, s, t, c in zip(fields, sizes, types, counts)])
    if data == "binary":
        arr = np.frombuffer(raw, dtype=dt, count=n, offset=pos)
    elif data == "ascii":
        vals = np.array(raw[pos:].split(), dtype=np.float64).reshape(n, -1)
        names = []
        for f, c in zip(fields, counts):
            names += [f] if c == 1 else [f"{f}{i}" for i in range(c)]
        return np.stack([vals[:, names.index(a)] for a in "xyz"], 1).astype(np.float32)
    else:
        sys.exit(f"{path}: unsupported PCD DATA {data}")
    xyz = np.stack([arr[a].astype(np.float32) for a in "xyz"], 1)
    return xyz[np.isfinite(xyz).all(1)]


def as_keys(xyz):
    """One 12-byte key per float32 triple (for exact set comparisons)."""
    return np.ascontiguousarray(xyz, dtype="<f4").view(XYZ_BYTES).ravel()


# ----------------------------------------------------------------------------- scans


@dataclasses.dataclass
class ScanSpec:
    name: str
    geometry: str  # block | wall | beads
    profiles: int  # profiles in the file (standstill repeats included)
    width: int  # points per profile (before dropouts)
    step: float  # mm along the track between profiles
    noise: float  # sigma of the range noise, mm
    outliers: float  # share of points thrown off the surface
    standstill: float  # share of profiles that repeat one profile exactly
    note: str


def scan_specs(quick):
    """The scans; `quick` keeps their geometry and sampling but scans a shorter track."""
    p = (lambda full, small: small if quick else full)
    return [
        ScanSpec("block_user", "block", p(2000, 120), 1280, 0.0125, 0.01, 0.01, 0.0,
                 "the issue's file: 1 s at 2000 profiles/s, 25 mm/s over a 5 mm block with "
                 "rounded edges that ends in the window, a bulge and a dent; 1 % outliers"),
        ScanSpec("thin_wall", "wall", p(840, 260), 640, 0.05, 0.02, 0.03, 0.0,
                 "a 2 mm thin wall, 8 mm high, rippled crown, at 100 mm/s; the sensor's "
                 "shadow beside it drops points (profiles of varying length); 3 % outliers"),
        ScanSpec("beads_standstill", "beads", p(800, 120), 1280, 0.01, 0.005, 0.0, 0.10,
                 "two overlapping bead tracks on a sloped, slightly curved substrate at "
                 "20 mm/s; the robot stands still for 10 % of the profiles (exact repeats)"),
    ]


def geometry(kind, x, y, length, rng_shape):
    """Surface height z(x, y) and a keep mask (sensor dropouts) for profile arrays."""
    keep = np.ones(x.shape, bool)
    if kind == "block":
        h, half, r = 5.0, 12.0, 1.5
        # The block ends at 80 % of a long window (a short one sees only its middle).
        end = 0.8 * length if length > 10.0 else np.inf
        d = np.minimum(half - np.abs(x), end - y)  # depth inside the block
        dd = np.clip(r - d, 0.0, r)
        z = np.where(d < 0, 0.0, np.where(d >= r, h, h - r + np.sqrt(np.maximum(r * r - dd * dd, 0.0))))
        top = d >= r
        bump = 0.4 * np.exp(-((x - 4.0) ** 2 + (y - 0.4 * length) ** 2) / (2 * 1.0 ** 2))
        dent = -0.3 * np.exp(-((x + 5.0) ** 2 + (y - 0.3 * length) ** 2) / (2 * 0.8 ** 2))
        z = z + np.where(top, bump + dent, 0.0)
    elif kind == "wall":
        h, xc, half = 8.0, -2.0, 1.0
        u = (x - xc) / half
        on = np.abs(u) <= 1.0
        crown = 0.3 * (1.0 - u * u) + 0.15 * np.sin(2 * np.pi * y / 2.5)
        z = np.where(on, h + crown, 0.0)
        # The camera looks from -x: the substrate just past the wall is in its shadow.
        shadow = (x > xc + half) & (x < xc + half + h * np.tan(np.radians(10.0)))
        keep &= ~(shadow & (rng_shape.random(x.shape) < 0.85))
        keep &= rng_shape.random(x.shape) >= 0.003
    elif kind == "beads":
        sub = 0.06 * x + 0.0003 * x * x
        cap = np.zeros(x.shape)
        a, hb = 2.6, 2.0
        big_r = (a * a + hb * hb) / (2 * hb)
        for xc, phase in ((-2.3, 0.0), (2.3, 1.7)):
            dx = x - xc
            c = np.sqrt(np.maximum(big_r * big_r - dx * dx, 0.0)) - (big_r - hb)
            c = np.where(np.abs(dx) < a, c + 0.1 * np.sin(2 * np.pi * y / 1.2 + phase), 0.0)
            cap = np.maximum(cap, c)
        z = sub + np.maximum(cap, 0.0)
    else:
        raise ValueError(kind)
    return z, keep


def make_scan(spec, seed):
    """The profile-ordered points of one scan, (N, 3) float32."""
    rng = np.random.default_rng([seed, sum(map(ord, spec.name))])
    still = int(round(spec.standstill * spec.profiles))
    moving = spec.profiles - still
    cols = (np.arange(spec.width) - (spec.width - 1) / 2.0) * PITCH
    track = np.arange(moving) * spec.step
    length = moving * spec.step
    x = cols[None, :] + rng.normal(0.0, 0.001, (moving, spec.width))
    # The laser line is yawed 0.3 degrees off the track's normal; the path jitters a little.
    y = (track + rng.normal(0.0, 0.0005, moving))[:, None] + np.sin(np.radians(0.3)) * cols[None, :]
    z, keep = geometry(spec.geometry, x, y, length, rng)
    z = z + rng.normal(0.0, spec.noise, z.shape)
    out = rng.random(z.shape) < spec.outliers
    z = z + np.where(out, rng.uniform(-3.0, 8.0, z.shape), 0.0)
    order = np.arange(moving)
    if still:
        # The robot stops at 40 % of the track: the sensor sees the same line again.
        at = int(0.4 * moving)
        order = np.concatenate([order[: at + 1], np.full(still, at), order[at + 1:]])
    pts = np.stack([x, y, z], -1)[order]
    return pts[keep[order]].astype(np.float32)


def prepare_scans(specs, seed, scans_dir):
    """Writes (or reuses) each scan as <name>.pcd (profile order), <name>_shuffled.pcd
    (random order) and their z-negated copies *_flipz.pcd (identity check only). A scan
    is reused when scans.json records it with the same generator, seed and spec."""
    scans_dir.mkdir(parents=True, exist_ok=True)
    manifest_path = scans_dir / "scans.json"
    try:
        manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    except ValueError:
        manifest = {}
    files, points = {}, {}
    for s in specs:
        f = {v: scans_dir / f"{s.name}{v}.pcd" for v in ("", "_shuffled", "_flipz", "_shuffled_flipz")}
        files[s.name] = f
        want = {"generator": GENERATOR_VERSION, "seed": seed, "spec": dataclasses.asdict(s)}
        have = manifest.get(s.name, {})
        if {k: have.get(k) for k in want} == want and all(p.exists() for p in f.values()):
            points[s.name] = have["points"]
            print(f"reusing {s.name}: {have['points']} points in {scans_dir}", flush=True)
            continue
        t = time.perf_counter()
        pts = make_scan(s, seed)
        perm = np.random.default_rng([seed, 7, len(pts)]).permutation(len(pts))
        shuffled = pts[perm]
        write_pcd(f[""], pts)
        write_pcd(f["_shuffled"], shuffled)
        flip = np.array([1.0, 1.0, -1.0], np.float32)
        write_pcd(f["_flipz"], pts * flip)
        write_pcd(f["_shuffled_flipz"], shuffled * flip)
        points[s.name] = len(pts)
        manifest[s.name] = dict(want, points=len(pts))
        manifest_path.write_text(json.dumps(manifest, indent=1))
        print(f"wrote {s.name}: {len(pts)} points ({s.profiles} profiles x {s.width}) "
              f"in {time.perf_counter() - t:.1f} s", flush=True)
    return files, points


# ----------------------------------------------------------------------------- runs


def sh(cmd, env=None):
    r = subprocess.run(cmd, text=True, capture_output=True, env=env)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} exited with {r.returncode}:\n"
                           f"{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    return r.stdout + r.stderr


def timed(cmd, env):
    """Runs a whole process; its wall time (measured here) and stdout, stderr."""
    t = time.perf_counter()
    r = subprocess.run([str(c) for c in cmd], text=True, capture_output=True, env=env)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} exited with {r.returncode}:\n"
                           f"{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    return wall, r.stdout, r.stderr


class Runner:
    def __init__(self, a, workdir):
        self.a, self.work = a, workdir
        self.pin = ["taskset", "-c", str(a.core)]
        self.env1 = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                         MKL_NUM_THREADS="1")

    def params(self, k, voxel=None):
        a = self.a
        return ["--sor-k", k, "--sor-std", a.sor_std, "--voxel", a.voxel if voxel is None else voxel,
                "--ransac-threshold", a.ransac_threshold,
                "--ransac-iterations", a.ransac_iterations]

    def layerguard(self, path, out, k, threads=1, pinned=True, voxel=None):
        cmd = ([*self.pin] if pinned else []) + [
            self.a.bin, "clean", path, "-o", out, *self.params(k, voxel),
            "--threads", threads, "--binary", "--json"]
        wall, stdout, _ = timed(cmd, self.env1 if pinned else dict(os.environ))
        rep = json.loads(stdout)
        st = {s["stage"]: s for s in rep["stages"]}
        return {
            "wall": wall,
            "sor": st["statistical_outlier_removal"]["seconds"],
            "voxel": st["voxel_grid"]["seconds"],
            "segment": st["segmentation"]["seconds"],
            "stages": rep["total_seconds"],
            "n_in": st["statistical_outlier_removal"]["points_in"],
            "n_sor": st["statistical_outlier_removal"]["points_out"],
            "n_voxel": st["voxel_grid"]["points_out"],
            "n_out": st["segmentation"]["points_out"],
            "layout": rep["profile_layout"],
            "profile_path": rep["profile_path"],
            "profiles": rep["profiles"],
            "threads": rep["threads"],
        }

    def pcl(self, path, tag, k):
        a, w = self.a, self.work
        sor, vox, pl = w / f"{tag}_pcl_sor.pcd", w / f"{tag}_pcl_voxel.pcd", w / f"{tag}_pcl_plane.pcd"
        num = r"([\d.]+(?:[eE][+-]?\d+)?)"
        w1, o1, e1 = timed(self.pin + ["pcl_outlier_removal", path, sor, "-method", "statistical",
                                       "-mean_k", k, "-std_dev_mul", a.sor_std], self.env1)
        out = o1 + e1
        m = re.search(r"Computing filtered cloud.*?\[done, " + num + r" ms : (\d+) points", out, re.S)
        w2, o2, e2 = timed(self.pin + ["pcl_voxel_grid", sor, vox,
                                       "-leaf", f"{a.voxel},{a.voxel},{a.voxel}"], self.env1)
        m2 = re.search(r"Computing \[done, " + num + r" ms : (\d+) points", o2 + e2)
        w3, o3, e3 = timed(self.pin + ["pcl_sac_segmentation_plane", vox, pl, "-thresh",
                                       a.ransac_threshold, "-max_it", a.ransac_iterations], self.env1)
        m3 = re.search(r"\[done, " + num + r" ms, plane has : (\d+) points", o3 + e3)
        if not (m and m2 and m3):
            raise RuntimeError(f"could not read PCL's times from its output:\n{out}\n{o2}{e2}\n{o3}{e3}")
        return {
            "wall": w1 + w2 + w3, "wall_sor": w1, "wall_voxel": w2, "wall_plane": w3,
            "sor": float(m.group(1)) / 1e3, "voxel": float(m2.group(1)) / 1e3,
            "plane": float(m3.group(1)) / 1e3,
            "stages": (float(m.group(1)) + float(m2.group(1)) + float(m3.group(1))) / 1e3,
            "n_sor": int(m.group(2)), "n_voxel": int(m2.group(2)), "n_plane": int(m3.group(2)),
            "files": {"sor": str(sor), "voxel": str(vox)},
        }

    def open3d(self, path, tag, k):
        a = self.a
        out = self.work / f"{tag}_o3d_plane.pcd"
        wall, stdout, _ = timed(self.pin + [sys.executable, "-c", OPEN3D_CODE, path, out, k,
                                            a.sor_std, a.voxel, a.ransac_threshold,
                                            a.ransac_iterations], self.env1)
        rep = json.loads(stdout.strip().splitlines()[-1])
        rep["wall"] = wall
        rep["stages"] = rep["sor"] + rep["voxel"] + rep["plane"]
        return rep


OPEN3D_CODE = r"""
import json, sys, time
t0 = time.perf_counter()
import open3d as o3d
t_import = time.perf_counter() - t0
path, out, k, std, leaf, thr, it = sys.argv[1:]
o3d.utility.random.seed(0)
t = time.perf_counter(); pc = o3d.io.read_point_cloud(path); t_read = time.perf_counter() - t
t = time.perf_counter(); sor, _ = pc.remove_statistical_outlier(int(k) + 1, float(std)); t_sor = time.perf_counter() - t
t = time.perf_counter(); vox = sor.voxel_down_sample(float(leaf)); t_vox = time.perf_counter() - t
t = time.perf_counter(); plane, inl = vox.segment_plane(float(thr), 3, int(it)); t_pl = time.perf_counter() - t
t = time.perf_counter(); o3d.io.write_point_cloud(out, vox.select_by_index(inl)); t_write = time.perf_counter() - t
print(json.dumps({"import": t_import, "read": t_read, "sor": t_sor, "voxel": t_vox, "plane": t_pl,
                  "write": t_write, "n_in": len(pc.points), "n_sor": len(sor.points),
                  "n_voxel": len(vox.points), "n_plane": len(inl)}))
"""


# ----------------------------------------------------------------------------- checks


def nearest_distances(points, ref):
    """Distance from each point to the nearest of `ref` (Open3D's k-d tree)."""
    import open3d as o3d

    if len(points) == 0:
        return np.zeros(0)
    if len(ref) == 0:
        return np.full(len(points), np.inf)
    a = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    b = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(ref.astype(np.float64)))
    return np.asarray(a.compute_point_cloud_distance(b))


def tiny_leaf(path):
    """A voxel leaf small enough that distinct points of this scan never share a voxel,
    and large enough that the grid's 64-bit voxel index does not overflow."""
    hdr = path.read_bytes()[:400].decode("ascii", "replace")
    n = int(re.search(r"POINTS (\d+)", hdr).group(1))
    xyz = np.memmap(path, dtype="<f4", mode="r", offset=hdr.index("DATA binary\n") + 12,
                    shape=(n, 3))
    ext = np.asarray(xyz.max(0), np.float64) - np.asarray(xyz.min(0), np.float64) + 1.0
    return float(max(2e-5, 2.0 * (np.prod(ext) / 1e18) ** (1.0 / 3.0)))


def check_path(runner, a, k, path, flipped, lg, pcl, tag):
    """Identity of one layerguard path with PCL on the same file."""
    work = runner.work
    res = {"ok": True, "problems": []}

    def bad(msg):
        res["ok"] = False
        res["problems"].append(msg)

    if lg["n_sor"] != pcl["n_sor"]:
        bad(f"outlier filter kept {lg['n_sor']} points, PCL {pcl['n_sor']}")
    if lg["n_voxel"] != pcl["n_voxel"]:
        bad(f"voxel grid gave {lg['n_voxel']} voxels, PCL {pcl['n_voxel']}")
    pcl_sor = read_pcd(pcl["files"]["sor"], work)
    pcl_vox = read_pcd(pcl["files"]["voxel"], work)
    if len(pcl_sor) != pcl["n_sor"] or len(pcl_vox) != pcl["n_voxel"]:
        bad("PCL's files do not hold the points it printed")
    # Voxel centroids: the segmented output is a subset of layerguard's voxel grid output.
    top = read_pcd(work / f"{tag}_lg.pcd", work)
    d = nearest_distances(top, pcl_vox)
    far = int((d > a.voxel_tol).sum())
    res["voxel_checked"] = len(top)
    res["voxel_share"] = len(top) / max(1, len(pcl_vox))
    res["voxel_max_dev_mm"] = float(d.max()) if len(d) else 0.0
    res["voxel_exact"] = int((d == 0).sum())
    if far:
        bad(f"{far} of {len(top)} voxel centroids are more than {a.voxel_tol} mm from every "
            f"PCL centroid (max {d.max():.3g} mm)")
    # Outlier filter, bit for bit, through the tiny-leaf runs (raw kept points out).
    if a.deep_check:
        ref = np.unique(as_keys(pcl_sor))
        seen = []
        for variant, src, sign in (("", path, 1.0), ("_flipz", flipped, -1.0)):
            leaf = tiny_leaf(src)
            out = work / f"{tag}_lg_sor{variant}.pcd"
            r = runner.layerguard(src, out, k, voxel=f"{leaf:.3g}")
            if r["n_sor"] != pcl["n_sor"]:
                bad(f"outlier filter ({variant or 'as is'}) kept {r['n_sor']}, PCL {pcl['n_sor']}")
            pts = read_pcd(out, work) * np.array([1.0, 1.0, sign], np.float32)
            keys = as_keys(pts)
            miss = int((~np.isin(keys, ref)).sum())
            if miss:
                bad(f"{miss} of {len(keys)} points layerguard kept ({variant or 'as is'}, "
                    f"tiny-leaf run) are not among PCL's kept points")
            seen.append(keys)
            res[f"sor_checked{variant}"] = len(keys)
        both = np.unique(np.concatenate(seen)) if seen else np.zeros(0, XYZ_BYTES)
        res["sor_share"] = int(np.isin(ref, both).sum()) / max(1, len(ref))
    return res


# ----------------------------------------------------------------------------- report


def fmt(v, w=7, p=3):
    return f"{v:{w}.{p}f}" if isinstance(v, (int, float)) and v == v else f"{'-':>{w}}"


def ratio(num, den):
    return num / den if den else float("nan")


def summarise(rows):
    """Ratios of one (scan, k)."""
    g, p, t2, pc, o3 = rows["lg_general"], rows["lg_profile"], rows["lg_general_2t"], rows["pcl_best"], rows["o3d_best"]
    return {
        "pcl_lg_sor_general": ratio(pc["sor"], g["sor"]),
        "pcl_lg_sor_profile": ratio(pc["sor"], p["sor"]),
        "pcl_lg_whole_general": ratio(pc["wall"], g["wall"]),
        "pcl_lg_whole_profile": ratio(pc["wall"], p["wall"]),
        "o3d_lg_sor_general": ratio(o3["sor"], g["sor"]),
        "o3d_lg_sor_profile": ratio(o3["sor"], p["sor"]),
        "o3d_lg_whole_general": ratio(o3["wall"], g["wall"]),
        "o3d_lg_whole_profile": ratio(o3["wall"], p["wall"]),
        "two_core_sor_speedup": ratio(g["sor"], t2["sor"]),
        "two_core_whole_speedup": ratio(g["wall"], t2["wall"]),
    }


LABELS = {
    "pcl_lg_sor_general": "PCL / layerguard, outlier filter, general path",
    "pcl_lg_sor_profile": "PCL / layerguard, outlier filter, profile path",
    "pcl_lg_whole_general": "PCL chain / layerguard whole command, general path",
    "pcl_lg_whole_profile": "PCL chain / layerguard whole command, profile path",
    "o3d_lg_sor_general": "Open3D / layerguard, outlier filter, general path",
    "o3d_lg_sor_profile": "Open3D / layerguard, outlier filter, profile path",
    "o3d_lg_whole_general": "Open3D process / layerguard whole command, general path",
    "o3d_lg_whole_profile": "Open3D process / layerguard whole command, profile path",
    "two_core_sor_speedup": "layerguard two-core speed-up, outlier filter (general path)",
    "two_core_whole_speedup": "layerguard two-core speed-up, whole command (general path)",
}


def print_table(k, results, names):
    groups = [("layerguard general", ["SOR s", "whole s"]),
              ("layerguard profile", ["SOR s", "whole s", "layout"]),
              ("PCL (best file)", ["SOR s", "chain s"]),
              ("Open3D (best file)", ["SOR s", "whole s"]),
              ("PCL/lg SOR", ["general", "profile"]),
              ("PCL/lg whole", ["general", "profile"]),
              ("Open3D/lg SOR", ["general", "profile"]),
              ("2 cores", ["SOR x"])]
    width = {"layout": 19}
    w = lambda c: width.get(c, 9)
    head1 = f"{'scan':<18}" + "".join(f"|{g:^{sum(map(w, cs))}}" for g, cs in groups)
    head2 = f"{'':<18}" + "".join("|" + "".join(f"{c:>{w(c)}}" for c in cs) for _, cs in groups)
    print(f"\nk = {k} (times: minimum of the rounds; ratio > 1: layerguard faster)")
    print(head1)
    print(head2)
    print("-" * len(head2))
    for name in names:
        r = results.get((name, k))
        if r is None:
            print(f"{name:<18}| failed, see above")
            continue
        g, p, pc, o3, q = r["lg_general"], r["lg_profile"], r["pcl_best"], r["o3d_best"], r["ratios"]
        lay = p["layout"] + (f" ({p['profiles']})" if p.get("profiles") else "")
        cells = [[fmt(g["sor"], 9), fmt(g["wall"], 9)],
                 [fmt(p["sor"], 9), fmt(p["wall"], 9), f"{lay[:18]:>19}"],
                 [fmt(pc["sor"], 9), fmt(pc["wall"], 9)],
                 [fmt(o3["sor"], 9), fmt(o3["wall"], 9)],
                 [fmt(q["pcl_lg_sor_general"], 9, 2), fmt(q["pcl_lg_sor_profile"], 9, 2)],
                 [fmt(q["pcl_lg_whole_general"], 9, 2), fmt(q["pcl_lg_whole_profile"], 9, 2)],
                 [fmt(q["o3d_lg_sor_general"], 9, 2), fmt(q["o3d_lg_sor_profile"], 9, 2)],
                 [fmt(q["two_core_sor_speedup"], 9, 2)]]
        print(f"{name:<18}" + "".join("|" + "".join(c) for c in cells))


def best_of(runs, keys):
    """Per-key minimum over rounds (the same rule for every tool)."""
    out = dict(runs[-1])
    for key in keys:
        out[key] = min(r[key] for r in runs)
    return out


# ----------------------------------------------------------------------------- main


def default_bin():
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    if not target.is_absolute():
        target = pathlib.Path.cwd() / target
    return target / "release" / "layerguard"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", type=pathlib.Path, default=default_bin(),
                    help="layerguard binary (default: $CARGO_TARGET_DIR or target, /release/layerguard)")
    ap.add_argument("--k", default="10,20,30", help="outlier-filter neighbour counts, comma separated")
    ap.add_argument("--sor-std", type=float, default=1.0)
    ap.add_argument("--voxel", type=float, default=0.1, help="voxel leaf, mm")
    ap.add_argument("--ransac-threshold", type=float, default=0.05, help="mm")
    ap.add_argument("--ransac-iterations", type=int, default=1000)
    ap.add_argument("--scans", type=pathlib.Path,
                    help="keep the scans in DIR (reused when they match seed and sizes)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--only", help="run only these scans (comma-separated names)")
    ap.add_argument("--quick", action="store_true", help="short tracks (~150 k points per scan), a smoke run")
    ap.add_argument("--repeat", type=int,
                    help="rounds per measurement, the minimum is kept (default 3, 1 with --quick)")
    ap.add_argument("--core", type=int, default=0, help="the core the pinned runs use")
    ap.add_argument("--voxel-tol", type=float, default=1e-5,
                    help="largest distance of a voxel centroid from PCL's, mm (PCL sums in float32)")
    ap.add_argument("--no-deep-check", dest="deep_check", action="store_false",
                    help="skip the bit-exact outlier-filter check (two extra untimed runs per path)")
    ap.add_argument("--json", type=pathlib.Path, help="dump every raw number to FILE")
    a = ap.parse_args()
    ks = [int(v) for v in a.k.split(",") if v.strip()]
    if a.repeat is None:
        a.repeat = 1 if a.quick else 3
    if not a.bin.exists():
        sys.exit(f"no layerguard binary at {a.bin}: build it (cargo build --release -p layerguard) "
                 "or pass --bin")
    a.bin = a.bin.resolve()
    for tool in ("taskset", "pcl_outlier_removal", "pcl_voxel_grid", "pcl_sac_segmentation_plane",
                 "pcl_convert_pcd_ascii_binary"):
        if shutil.which(tool) is None:
            sys.exit(f"{tool} not found (taskset: util-linux; the others: apt-get install pcl-tools)")

    tmp = tempfile.TemporaryDirectory(prefix="lg_suite_")
    work = pathlib.Path(tmp.name)
    scans_dir = a.scans or (work / "scans")
    specs = scan_specs(a.quick)
    if a.only:
        wanted = set(a.only.split(","))
        unknown = wanted - {sp.name for sp in specs}
        if unknown:
            sys.exit(f"unknown scan(s) {sorted(unknown)}; the scans: {[sp.name for sp in specs]}")
        specs = [sp for sp in specs if sp.name in wanted]
    files, npoints = prepare_scans(specs, a.seed, scans_dir)
    runner = Runner(a, work)
    load_start = os.getloadavg()
    print(f"\nlayerguard {a.bin}; one core ({a.core}) per run except the two-thread run; "
          f"{a.repeat} round(s); load average {load_start[0]:.2f} on {os.cpu_count()} cores", flush=True)
    print(f"params: sor_std {a.sor_std}, voxel {a.voxel} mm, RANSAC threshold {a.ransac_threshold} mm, "
          f"{a.ransac_iterations} iterations; k in {ks}\n", flush=True)

    results, checks, failed = {}, [], False
    lg_keys = ["wall", "sor", "voxel", "segment", "stages"]
    ext_keys = ["wall", "sor", "voxel", "plane", "stages"]
    for k in ks:
        for s in specs:
            f = files[s.name]
            tag = f"{s.name}_k{k}"
            t0 = time.perf_counter()
            rounds = {n: [] for n in ("lg_general", "lg_profile", "lg_general_2t", "pcl_shuffled",
                                      "pcl_ordered", "o3d_shuffled", "o3d_ordered")}
            try:
                for _ in range(a.repeat):
                    # Interleaved, so a change of load hits every tool alike.
                    rounds["lg_general"].append(runner.layerguard(f["_shuffled"], work / f"{tag}_gen_lg.pcd", k))
                    rounds["lg_profile"].append(runner.layerguard(f[""], work / f"{tag}_prof_lg.pcd", k))
                    rounds["pcl_shuffled"].append(runner.pcl(f["_shuffled"], f"{tag}_gen", k))
                    rounds["pcl_ordered"].append(runner.pcl(f[""], f"{tag}_prof", k))
                    rounds["o3d_shuffled"].append(runner.open3d(f["_shuffled"], f"{tag}_gen", k))
                    rounds["o3d_ordered"].append(runner.open3d(f[""], f"{tag}_prof", k))
                    rounds["lg_general_2t"].append(runner.layerguard(
                        f["_shuffled"], work / f"{tag}_gen2_lg.pcd", k, threads=2, pinned=False))
            except RuntimeError as e:
                print(f"{s.name}, k {k}: a run failed: {e}", flush=True)
                failed = True
                checks.append({"scan": s.name, "k": k, "ok": False, "problems": [str(e)]})
                continue
            r = {n: best_of(v, lg_keys if n.startswith("lg") else ext_keys) for n, v in rounds.items()}
            for tool in ("pcl", "o3d"):
                sh_, or_ = r[f"{tool}_shuffled"], r[f"{tool}_ordered"]
                r[f"{tool}_best"] = {key: min(sh_[key], or_[key]) for key in ext_keys}
            r["ratios"] = summarise(r)
            r["rounds"] = rounds
            # Identity with PCL on the same file.
            chk = {"scan": s.name, "k": k}
            for key, src, flipped, lg_run, pcl_run, sub in (
                    ("general", f["_shuffled"], f["_shuffled_flipz"], "lg_general", "pcl_shuffled", "gen"),
                    ("profile", f[""], f["_flipz"], "lg_profile", "pcl_ordered", "prof")):
                try:
                    chk[key] = check_path(runner, a, k, src, flipped, r[lg_run], r[pcl_run], f"{tag}_{sub}")
                except RuntimeError as e:
                    chk[key] = {"ok": False, "problems": [f"a check run failed: {e}"]}
            chk["ok"] = chk["general"]["ok"] and chk["profile"]["ok"]
            warn = []
            if r["lg_general"]["profile_path"]:
                warn.append(f"the unorganised file was taken for a scan ({r['lg_general']['layout']}): "
                            "the general path was not timed")
            if not r["lg_profile"]["profile_path"]:
                warn.append("the profile-ordered file's layout was not found: the profile column "
                            "timed the general path")
            o3_same = r["o3d_ordered"]["n_sor"] == r["pcl_ordered"]["n_sor"]
            chk["warnings"] = warn
            chk["open3d_sor_count_equals_pcl"] = o3_same
            checks.append(chk)
            results[(s.name, k)] = r
            failed |= not chk["ok"]
            g, p = chk["general"], chk["profile"]

            def cov(c):
                if "voxel_checked" not in c:
                    return "; ".join(c["problems"])
                sor = f", SOR points bit-exact {c['sor_share']:.0%} of PCL's" if "sor_share" in c else ""
                return (f"voxels {c['voxel_checked']} ({c['voxel_share']:.0%} of PCL's, max dev "
                        f"{c['voxel_max_dev_mm']:.1e} mm){sor}")

            print(f"{'OK      ' if chk['ok'] else 'MISMATCH'} {s.name} k={k}: {npoints[s.name]} pts, "
                  f"kept {r['pcl_ordered']['n_sor']}, voxels {r['pcl_ordered']['n_voxel']} "
                  f"[{time.perf_counter() - t0:.1f} s]", flush=True)
            print(f"         general: {cov(g)}", flush=True)
            print(f"         profile: {cov(p)}", flush=True)
            for c, nm in ((g, "general"), (p, "profile")):
                for prob in c["problems"]:
                    print(f"         {nm}: MISMATCH {prob}", flush=True)
            for w in warn:
                print(f"         warning: {w}", flush=True)
            if not o3_same:
                print(f"         note: Open3D kept {r['o3d_ordered']['n_sor']} points, PCL "
                      f"{r['pcl_ordered']['n_sor']} (Open3D drops every point whose neighbours all "
                      "lie at distance 0, exact duplicates, and leaves them out of its mean)", flush=True)

    names = [s.name for s in specs]
    for k in ks:
        print_table(k, results, names)
    print("\nworst .. best across scans and k:")
    for key, label in LABELS.items():
        vals = [(r["ratios"][key], name, k) for (name, k), r in results.items()
                if r["ratios"][key] == r["ratios"][key]]
        if not vals:
            continue
        lo, hi = min(vals), max(vals)
        print(f"  {label:<60} {lo[0]:6.2f} ({lo[1]}, k {lo[2]}) .. {hi[0]:6.2f} ({hi[1]}, k {hi[2]})")
    load_end = os.getloadavg()
    print(f"\nload average {load_start[0]:.2f} at the start, {load_end[0]:.2f} at the end, on "
          f"{os.cpu_count()} cores: absolute times move with the load, the ratios are measured "
          "back to back. PCL chain = its three processes (each reads and writes a file); "
          "layerguard whole = one process (read, three stages, write); Open3D whole = one "
          "python process (import included).")
    n_bad = sum(not c["ok"] for c in checks)
    print(f"identity with PCL: {len(checks) - n_bad} of {len(checks)} scan/k cases OK"
          + ("" if not n_bad else f", {n_bad} MISMATCH"))

    if a.json:
        dump = {
            "args": {k_: str(v) if isinstance(v, pathlib.Path) else v for k_, v in vars(a).items()},
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                        "load_start": load_start, "load_end": load_end,
                        "python": sys.version.split()[0], "numpy": np.__version__},
            "scans": [dict(dataclasses.asdict(s), points=npoints[s.name],
                           files={v or "ordered": str(p) for v, p in files[s.name].items()})
                      for s in specs],
            "results": [dict(scan=n, k=k, **r) for (n, k), r in results.items()],
            "checks": checks,
        }
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(dump, indent=1, default=str))
        print(f"raw numbers: {a.json}")
    tmp.cleanup()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
