#!/usr/bin/env python3
"""scansim: an independent simulator of laser-line-profiler windows over a DED part top.

Written from first principles (ray casting of a fan-shaped laser line, triangulation camera
occlusion, sensor artefacts) and independent of the project's own generator. Every range is
read from a JSON configuration (uniform draws unless noted), so that a tuning and a holdout
configuration can differ.

    python3 bench/identify/scansim.py --config bench/identify/scansim-tune.json \
        --out /tmp/tune --n 400 --seed 1 [--jobs 2] [--first 0]

Writes DIR/window_00000.pcd ... (PCD v0.7, binary, x y z float32, mm, workpiece frame, z up,
substrate top z = 0, points in acquisition order) and DIR/labels.jsonl (one object per window).
Each window depends only on (seed, index) and the configuration.
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np

CLASSES = ["none", "bulge", "dent", "wavy"]

# --------------------------------------------------------------------------------------------
# random helpers


def U(rng, r):
    lo, hi = r
    return float(rng.uniform(lo, hi))


def LU(rng, r):
    lo, hi = r
    if hi <= lo:
        return float(lo)
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def IU(rng, r):
    lo, hi = r
    return int(rng.integers(int(lo), int(hi) + 1))


def wchoice(rng, weights):
    keys = list(weights.keys())
    w = np.array([float(weights[k]) for k in keys])
    return keys[int(rng.choice(len(keys), p=w / w.sum()))]


# --------------------------------------------------------------------------------------------
# part footprints (signed distance in xy, negative inside)


def sdf_rrect(u, v, a, b, r):
    qx = np.abs(u) - (a - r)
    qy = np.abs(v) - (b - r)
    out = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    ins = np.minimum(np.maximum(qx, qy), 0.0)
    return out + ins - r


class Part:
    def __init__(self, rng, cfg):
        self.kind = wchoice(rng, cfg["part_weights"])
        cr = cfg["part_center_mm"]
        self.cx, self.cy = (float(v) for v in rng.uniform(-cr, cr, 2))
        self.yaw = 0.0
        if self.kind == "block":
            lx, ly = U(rng, cfg["block_side_mm"]), U(rng, cfg["block_side_mm"])
            if rng.random() < cfg.get("block_elongated_prob", 0.3):
                ly = lx / U(rng, cfg["block_aspect"])  # markedly elongated blocks
                ly = max(ly, cfg["block_side_mm"][0] * 0.6)
            self.a, self.b = lx / 2, ly / 2
            self.r = U(rng, cfg["block_corner_frac"]) * min(self.a, self.b)
            self.yaw = float(rng.uniform(0, math.pi))
            self.width = 2 * min(self.a, self.b)
        elif self.kind == "wall":
            w = U(rng, cfg["wall_width_mm"])
            length = U(rng, cfg["wall_length_mm"])
            self.a, self.b = length / 2, w / 2
            self.r = U(rng, [0.3, 1.0]) * self.b
            if rng.random() < cfg["wall_free_yaw_prob"]:
                self.yaw = float(rng.uniform(0, math.pi))
            else:
                self.yaw = float(rng.choice([0.0, math.pi / 2])) + math.radians(
                    U(rng, [-1, 1]) * cfg["wall_axis_jitter_deg"])
            self.width = w
        elif self.kind == "disc":
            self.R = U(rng, cfg["disc_radius_mm"])
            self.width = 2 * self.R
        else:
            ro = U(rng, cfg["ring_outer_radius_mm"])
            w = min(U(rng, cfg["ring_width_mm"]), 0.7 * ro)
            self.R = ro
            self.Rm = ro - w / 2
            self.w = w
            self.width = w

    def sdf(self, x, y):
        dx, dy = x - self.cx, y - self.cy
        if self.kind in ("block", "wall"):
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            u = c * dx + s * dy
            v = -s * dx + c * dy
            return sdf_rrect(u, v, self.a, self.b, self.r)
        rr = np.hypot(dx, dy)
        if self.kind == "disc":
            return rr - self.R
        return np.abs(rr - self.Rm) - self.w / 2

    def grad(self, x, y, h=1e-3):
        gx = (self.sdf(x + h, y) - self.sdf(x - h, y)) / (2 * h)
        gy = (self.sdf(x, y + h) - self.sdf(x, y - h)) / (2 * h)
        n = np.hypot(gx, gy) + 1e-12
        return gx / n, gy / n

    def half_extent(self, dx, dy):
        if self.kind in ("block", "wall"):
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            return self.a * abs(c * dx + s * dy) + self.b * abs(-s * dx + c * dy)
        return self.R

    def area(self):
        if self.kind in ("block", "wall"):
            return 4 * self.a * self.b - (4 - math.pi) * self.r ** 2
        if self.kind == "disc":
            return math.pi * self.R ** 2
        return 2 * math.pi * self.Rm * self.w


# --------------------------------------------------------------------------------------------
# the scene: part top (tilted nominal plane + texture + defects - edge roll-off) and substrate


def se_area_factor(pu, pv):
    return 4 * math.gamma(1 + 1 / pu) * math.gamma(1 + 1 / pv) / math.gamma(1 + 1 / pu + 1 / pv)


class Scene:
    def __init__(self, rng, cfg, part, t):
        self.part = part
        self.t = t
        h = t / 2
        self.top_z = U(rng, cfg["top_z_mm"])
        # tilt of the whole part top (nominal reference plane)
        self.tilt_deg = U(rng, cfg["tilt_deg"]) if rng.random() < cfg["tilt_prob"] else U(
            rng, [0.0, 0.15])
        az = rng.uniform(0, 2 * math.pi)
        g = math.tan(math.radians(self.tilt_deg))
        self.gx, self.gy = g * math.cos(az), g * math.sin(az)
        # track direction (raster) and scallops
        if part.kind in ("block",):
            self.track = part.yaw + float(rng.choice([0.0, math.pi / 2]))
            self.concentric = False
        elif part.kind == "wall":
            self.track = part.yaw
            self.concentric = False
        elif part.kind == "disc":
            self.concentric = rng.random() < 0.5
            self.track = float(rng.uniform(0, math.pi))
        else:
            self.concentric = True
            self.track = 0.0
        sf, rf = U(rng, cfg["scallop_frac"]), U(rng, cfg["rough_frac"])
        cap = cfg.get("texture_cap_frac", 0.58)
        if sf + rf > cap:
            k = cap / (sf + rf)
            sf, rf = sf * k, rf * k
        self.texture_frac = sf + rf
        self.sc_amp = sf * h
        self.sc_period = U(rng, cfg["hatch_mm"])
        self.sc_phase = float(rng.uniform(0, 2 * math.pi))
        nm = 16
        lam = np.exp(rng.uniform(math.log(0.4), math.log(5.0), nm))
        ang = rng.uniform(0, 2 * math.pi, nm)
        kk = 2 * math.pi / lam
        self.rk = np.stack([kk * np.cos(ang), kk * np.sin(ang)], 1)
        w = lam ** 0.8 * rng.uniform(0.3, 1.0, nm)
        self.ramp = rf * h * w / w.sum()  # sum of amplitudes bounds the roughness
        self.rph = rng.uniform(0, 2 * math.pi, nm)
        # edge roll-off
        self.roll_w = U(rng, cfg["rolloff_width_mm"])
        self.roll_d = U(rng, cfg["rolloff_depth_mm"])
        # substrate texture and spatter
        self.sub_amp = U(rng, cfg["substrate_rough_mm"])
        self.sub_k = rng.uniform(1.0, 8.0, (6, 2)) * rng.choice([-1, 1], (6, 2))
        self.sub_ph = rng.uniform(0, 2 * math.pi, 6)
        self.spatter = []
        self.defects = []

    # nominal plane
    def plane(self, x, y):
        return self.top_z + self.gx * (x - self.part.cx) + self.gy * (y - self.part.cy)

    def plane_coeffs(self):
        a, b, c = -self.gx, -self.gy, 1.0
        d = -(self.top_z - self.gx * self.part.cx - self.gy * self.part.cy)
        n = math.sqrt(a * a + b * b + c * c)
        return [a / n, b / n, c / n, d / n]

    def texture(self, x, y):
        p = self.part
        if self.concentric:
            w = np.hypot(x - p.cx, y - p.cy)
        else:
            w = -math.sin(self.track) * (x - p.cx) + math.cos(self.track) * (y - p.cy)
        z = self.sc_amp * np.cos(2 * math.pi * w / self.sc_period + self.sc_phase)
        xr, yr = x - p.cx, y - p.cy
        for j in range(len(self.ramp)):
            z = z + self.ramp[j] * np.cos(self.rk[j, 0] * xr + self.rk[j, 1] * yr + self.rph[j])
        return z

    def defect(self, x, y):
        z = np.zeros(np.shape(x))
        for d in self.defects:
            z = z + eval_defect(d, x, y)
        return z

    def rolloff(self, sd):
        din = np.clip(-sd, 0.0, self.roll_w)
        return self.roll_d * (1 - din / self.roll_w) ** 2

    def top(self, x, y, sd=None, with_defects=True, texture=True):
        if sd is None:
            sd = self.part.sdf(x, y)
        z = self.plane(x, y) - self.rolloff(sd)
        if texture:
            z = z + self.texture(x, y)
        if with_defects and self.defects:
            z = z + self.defect(x, y)
        return z

    def dev(self, x, y):
        return self.texture(x, y) + self.defect(x, y)

    def substrate(self, x, y):
        z = np.zeros(np.shape(x))
        for j in range(6):
            z = z + self.sub_amp / 6 * np.cos(self.sub_k[j, 0] * x + self.sub_k[j, 1] * y
                                              + self.sub_ph[j])
        for (sx, sy, sh, ss) in self.spatter:
            z = z + sh * np.exp(-((x - sx) ** 2 + (y - sy) ** 2) / (2 * ss * ss))
        return z


def eval_defect(d, x, y):
    kind = d["type"]
    dx, dy = x - d["cx"], y - d["cy"]
    c, s = math.cos(d["ang"]), math.sin(d["ang"])
    u = c * dx + s * dy
    v = -s * dx + c * dy
    if kind == "se":
        e = (np.abs(u) / d["su"]) ** d["pu"] + (np.abs(v) / d["sv"]) ** d["pv"]
        return d["amp"] * np.exp(-0.5 * np.minimum(e, 80.0))
    if kind == "ripple":
        e = (np.abs(u) / d["su"]) ** 4 + (np.abs(v) / d["sv"]) ** 4
        w = v if d["axis"] == "across" else u
        return d["amp"] * np.sin(2 * math.pi * w / d["lam"] + d["phase"]) * np.exp(
            -0.5 * np.minimum(e, 80.0))
    if kind == "collapse":
        # u along the border tangent, v inward distance from the tangent line at the border
        along = np.exp(-0.5 * np.minimum((np.abs(u) / d["sl"]) ** 6, 80.0))
        vin = np.clip(v / d["wc"], 0.0, 1.0)
        return -d["depth"] * 0.5 * (1 + np.cos(math.pi * vin)) * along
    raise ValueError(kind)


# --------------------------------------------------------------------------------------------
# sensor geometry and ray casting


class Scan:
    """Fan-shaped laser line from a point source on a robot moving at constant height."""

    def __init__(self, rng, cfg, scene):
        self.scene = scene
        self.speed = U(rng, cfg["speed_mm_s"])
        self.spacing = U(rng, cfg["spacing_mm"])
        self.duration = U(rng, cfg["duration_s"])
        self.npl = int(rng.choice(cfg["points_per_line"]))
        self.standoff = U(rng, cfg["standoff_mm"])
        self.ref_dist = cfg["reference_distance_mm"]
        self.field = cfg["field_width_mm"]
        nprof = max(20, int(round(self.speed * self.duration / self.spacing)))
        maxp = cfg["max_points"]
        self.decim = 1
        # the sensor's point reduction (every 2nd/4th point) keeps the window in the budget,
        # down to a floor; beyond it the window is shortened
        floor = int(rng.choice(cfg["min_points_per_line"]))
        while nprof * (self.npl // self.decim) > maxp and self.npl // (2 * self.decim) >= floor:
            self.decim *= 2
        self.m = self.npl // self.decim
        if nprof * self.m > maxp:
            nprof = maxp // self.m  # window shortened to the point budget
        self.k = nprof
        self.duration = nprof * self.spacing / self.speed
        # travel direction
        mode = wchoice(rng, cfg["travel_mode_weights"])
        base = scene.track if not scene.concentric else float(rng.uniform(0, math.pi))
        if mode == "track":
            psi = base
        elif mode == "cross":
            psi = base + math.pi / 2
        else:
            psi = float(rng.uniform(0, 2 * math.pi))
        psi += math.radians(U(rng, [-1, 1]) * cfg["travel_jitter_deg"])
        if rng.random() < 0.5:
            psi += math.pi
        self.dx, self.dy = math.cos(psi), math.sin(psi)
        self.line_sign = float(rng.choice([-1.0, 1.0]))
        self.ex0, self.ey0 = -self.dy * self.line_sign, self.dx * self.line_sign
        self.fan = rng.random() < cfg["fan_prob"]
        if self.fan:
            self.pitch = math.radians(U(rng, cfg["pitch_deg"]))
            self.yaw0 = math.radians(U(rng, cfg["line_yaw_deg"]))
            self.wob = math.radians(U(rng, cfg["yaw_wobble_deg"]))
        else:
            self.pitch = math.radians(U(rng, [-0.3, 0.3]))
            self.yaw0 = math.radians(U(rng, [-0.3, 0.3]))
            self.wob = 0.0
        self.wob_ph = float(rng.uniform(0, 2 * math.pi))
        self.wob_cyc = U(rng, [0.3, 2.0])
        self.tri = math.radians(U(rng, cfg["triangulation_deg"]))
        self.cam_sign = float(rng.choice([-1.0, 1.0]))
        self.speed_jit = U(rng, [0.0, 0.03])
        self.lat_jit = U(rng, [0.0, 0.08])
        self.jit = rng.uniform(0, 2 * math.pi, 4)
        self.jit_cyc = U(rng, [0.5, 2.0])
        # fan angles: uniform in tan at the reference distance
        i = (np.arange(self.m) + 0.5) / self.m - 0.5
        self.tanphi = i * self.field / self.ref_dist
        self.across_spacing = self.field / self.m

    def place(self, centre_along, lateral):
        """Sensor path: the line centre passes `lateral` beside the part centre, the window
        centred `centre_along` from it along the travel."""
        part = self.scene.part
        kidx = np.arange(self.k)
        K = max(self.k, 1)
        step = self.spacing * (1 + self.speed_jit * np.sin(2 * math.pi * kidx / K * self.jit_cyc
                                                           + self.jit[0]))
        along = np.concatenate([[0.0], np.cumsum(step[:-1])])
        self.length = float(along[-1])
        beta = self.yaw0 + self.wob * np.sin(2 * math.pi * self.wob_cyc * kidx / K + self.wob_ph)
        cb, sb = np.cos(beta), np.sin(beta)
        self.ex = cb * self.ex0 - sb * self.ey0
        self.ey = sb * self.ex0 + cb * self.ey0
        self.nx = cb * self.dx - sb * self.dy
        self.ny = sb * self.dx + cb * self.dy
        self.sz = self.scene.top_z + self.standoff + 0.03 * np.sin(kidx / K * 7.0 + self.jit[1])
        lat = lateral + self.lat_jit * np.sin(kidx / K * 5.0 + self.jit[2])
        start = centre_along - self.length / 2
        # the line centre is wanted on the top: shift the source back by the pitch offset
        shift = math.tan(self.pitch) * self.standoff
        self.sx = part.cx + (start + along) * self.dx + lat * self.ex0 - shift * self.nx
        self.sy = part.cy + (start + along) * self.dy + lat * self.ey0 - shift * self.ny
        base = self.standoff * math.tan(self.tri)
        self.camx = self.sx + self.cam_sign * self.nx * base
        self.camy = self.sy + self.cam_sign * self.ny * base
        return self

    def rays(self, kk=None, ii=None):
        """Flattened per-ray arrays (profile-major): source, horizontal offset per unit depth."""
        k = np.arange(self.k) if kk is None else kk
        i = np.arange(self.m) if ii is None else ii
        K, M = len(k), len(i)
        ta = math.tan(self.pitch)
        ca = math.cos(self.pitch)
        tp = self.tanphi[i][None, :]
        qx = ta * self.nx[k][:, None] + tp / ca * self.ex[k][:, None]
        qy = ta * self.ny[k][:, None] + tp / ca * self.ey[k][:, None]
        rep = lambda a: np.repeat(a[k], M)
        return dict(kidx=np.repeat(k, M), iidx=np.tile(i, K), sx=rep(self.sx), sy=rep(self.sy),
                    sz=rep(self.sz), qx=qx.ravel(), qy=qy.ravel(), cx=rep(self.camx),
                    cy=rep(self.camy))


def cast(scene, R, with_defects=True, occlusion=True):
    """First hit of each ray: type 0 top, 1 side wall, 2 substrate; camera-visibility mask."""
    part = scene.part
    sx, sy, sz, qx, qy = R["sx"], R["sy"], R["sz"], R["qx"], R["qy"]
    n = len(sx)
    z = np.full(n, scene.top_z)
    for it in range(4):
        x = sx + (sz - z) * qx
        y = sy + (sz - z) * qy
        sd = part.sdf(x, y)
        if it < 3:  # the texture (< t/2) moves the hit by microns: added on the last pass
            z = scene.top(x, y, sd, with_defects, texture=False)
    ins = sd < 0
    z = scene.top(x, y, sd, with_defects, texture=False)
    z[ins] += scene.texture(x[ins], y[ins])
    typ = np.where(sd < 0, 0, 2).astype(np.int8)
    out = typ == 2
    if out.any():
        idx = np.flatnonzero(out)
        ztop = scene.plane(x[idx], y[idx])
        found = np.zeros(len(idx), bool)
        zhi = ztop.copy()
        zlo = np.zeros(len(idx))
        prev = ztop.copy()
        for j in range(1, 11):
            zj = ztop * (1 - j / 10)
            xs = sx[idx] + (sz[idx] - zj) * qx[idx]
            ys = sy[idx] + (sz[idx] - zj) * qy[idx]
            ins = (part.sdf(xs, ys) < 0) & ~found
            zhi[ins] = prev[ins]
            zlo[ins] = zj[ins]
            found |= ins
            prev = zj
        w = idx[found]
        if len(w):
            a, b = zlo[found], zhi[found]
            for _ in range(8):
                mid = (a + b) / 2
                xs = sx[w] + (sz[w] - mid) * qx[w]
                ys = sy[w] + (sz[w] - mid) * qy[w]
                ins = part.sdf(xs, ys) < 0
                a = np.where(ins, mid, a)
                b = np.where(ins, b, mid)
            zw = (a + b) / 2
            typ[w] = 1
            z[w] = zw
            x[w] = sx[w] + (sz[w] - zw) * qx[w]
            y[w] = sy[w] + (sz[w] - zw) * qy[w]
        s = idx[~found]
        zs = np.zeros(len(s))
        for _ in range(2):
            xs = sx[s] + (sz[s] - zs) * qx[s]
            ys = sy[s] + (sz[s] - zs) * qy[s]
            zs = scene.substrate(xs, ys)
        x[s], y[s], z[s] = xs, ys, zs
    vis = np.ones(n, bool)
    if occlusion:
        vis = camera_visible(scene, R, x, y, z, typ, with_defects)
    return x, y, z, typ, vis


def camera_visible(scene, R, x, y, z, typ, with_defects):
    """Is the segment from the hit to the camera clear of the part (prism + raised top)?"""
    part = scene.part
    vx, vy = R["cx"] - x, R["cy"] - y
    hd = np.hypot(vx, vy) + 1e-12
    vz = R["sz"] - z
    kh = hd / vz  # horizontal per vertical along the camera segment
    mx, my = vx / hd, vy / hd
    vis = np.ones(len(x), bool)
    zmax = scene.top_z + abs(scene.gx) * 60 + abs(scene.gy) * 60 + 0.5
    # substrate and wall points: sphere tracing horizontally toward the camera
    cand = np.flatnonzero(typ != 0)
    if len(cand):
        px, py, pz = x[cand], y[cand], z[cand]
        tmax = (zmax - pz) * kh[cand]
        sd0 = part.sdf(px, py)
        near = sd0 < tmax
        cand, px, py, pz, tmax = cand[near], px[near], py[near], pz[near], tmax[near]
        cmx, cmy, ckh = mx[cand], my[cand], kh[cand]
        tt = np.full(len(cand), 0.03)
        active = np.ones(len(cand), bool)
        occl = np.zeros(len(cand), bool)
        for _ in range(60):
            a = np.flatnonzero(active)
            if len(a) == 0:
                break
            qx = px[a] + tt[a] * cmx[a]
            qy = py[a] + tt[a] * cmy[a]
            d = part.sdf(qx, qy)
            ins = d < 0.004
            if ins.any():
                ai = a[ins]
                zseg = pz[ai] + tt[ai] / ckh[ai]
                occl[ai] = zseg < scene.plane(qx[ins], qy[ins])
                active[ai] = False
            tt[a] += np.maximum(d, 0.01)
            active[a[tt[a] > tmax[a]]] = False
        vis[cand[occl]] = False
    # top points behind raised defects
    raised = [d for d in scene.defects if with_defects and d.get("amp", 0) > 0.15]
    if raised:
        tpk = np.flatnonzero(typ == 0)
        sel = np.zeros(len(tpk), bool)
        for d in raised:
            ext = 3.5 * max(d.get("su", 1), d.get("sv", 1)) + 2.0
            sel |= np.hypot(x[tpk] - d["cx"], y[tpk] - d["cy"]) < ext
        tpk = tpk[sel]
        if len(tpk):
            peak = max(d["amp"] for d in raised)
            tmax = (peak + 0.1) * kh[tpk] * 1.2
            occl = np.zeros(len(tpk), bool)
            for j in range(1, 15):
                tt = tmax * j / 14
                qx = x[tpk] + tt * mx[tpk]
                qy = y[tpk] + tt * my[tpk]
                occl |= scene.top(qx, qy, texture=False) > z[tpk] + tt / kh[tpk] + 0.005
            vis[tpk[occl]] = False
    return vis


# --------------------------------------------------------------------------------------------
# ground truth regions on a fine grid


def label_runs(mask):
    """8-connected components of a 2D bool mask; returns list of (row, c0, c1, comp)."""
    parent = []

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    runs = []
    prev = []
    rows = np.flatnonzero(mask.any(1))
    last = -10
    for r in rows:
        row = mask[r].astype(np.int8)
        dif = np.diff(np.concatenate(([0], row, [0])))
        st = np.flatnonzero(dif == 1)
        en = np.flatnonzero(dif == -1)
        if r != last + 1:
            prev = []
        cur = []
        for s, e in zip(st.tolist(), en.tolist()):
            i = len(parent)
            parent.append(i)
            for ps, pe, pid in prev:
                if ps <= e and pe >= s:
                    ra, rb = find(i), find(pid)
                    if ra != rb:
                        parent[max(ra, rb)] = min(ra, rb)
            cur.append((s, e, i))
            runs.append((r, s, e, i))
        prev = cur
        last = r
    return [(r, s, e, find(i)) for (r, s, e, i) in runs]


def truth_regions(scene, px, py, occ_cell, t, cell=0.1, min_area=0.5):
    """Regions of the visible part top deviating beyond +-t/2 from the nominal top."""
    h = t / 2
    x0, x1 = px.min() - 0.5, px.max() + 0.5
    y0, y1 = py.min() - 0.5, py.max() + 0.5
    # coarse occupancy of the returned top points
    cx0, cy0 = x0, y0
    nci = int((x1 - x0) / occ_cell) + 2
    ncj = int((y1 - y0) / occ_cell) + 2
    occ = np.zeros((ncj, nci), bool)
    occ[((py - cy0) / occ_cell).astype(int), ((px - cx0) / occ_cell).astype(int)] = True
    nb = np.zeros(occ.shape, np.int8)
    nb[1:, :] += occ[:-1, :]
    nb[:-1, :] += occ[1:, :]
    nb[:, 1:] += occ[:, :-1]
    nb[:, :-1] += occ[:, 1:]
    occ = occ | (nb >= 3)
    xs = np.arange(x0, x1, cell) + cell / 2
    ys = np.arange(y0, y1, cell) + cell / 2
    X, Y = np.meshgrid(xs, ys)
    oi = ((X - cx0) / occ_cell).astype(int)
    oj = ((Y - cy0) / occ_cell).astype(int)
    sd = scene.part.sdf(X, Y)
    vis = occ[oj, oi] & (sd < 0)
    vis_area = float(vis.sum()) * cell * cell
    D = np.where(vis, scene.dev(X, Y), 0.0)
    Z = scene.top(X, Y, sd)
    regions = []
    for kind, m in (("bulge", vis & (D > h)), ("dent", vis & (D < -h))):
        if not m.any():
            continue
        comps = {}
        for r, s, e, c in label_runs(m):
            st = comps.setdefault(c, [0, 0.0, 0.0, 0.0, 0.0, 1e9, -1e9, 1e9, -1e9])
            nrun = e - s
            st[0] += nrun
            st[1] += float(xs[s:e].sum())
            st[2] += ys[r] * nrun
            st[3] += float(Z[r, s:e].sum())
            dv = D[r, s:e]
            st[4] = max(st[4], float(dv.max())) if kind == "bulge" else min(st[4], float(dv.min()))
            st[5], st[6] = min(st[5], xs[s]), max(st[6], xs[e - 1])
            st[7], st[8] = min(st[7], ys[r]), max(st[8], ys[r])
        for st in comps.values():
            area = st[0] * cell * cell
            if area < min_area:
                continue
            regions.append(dict(kind=kind, area=area, cx=st[1] / st[0], cy=st[2] / st[0],
                                cz=st[3] / st[0], peak=st[4],
                                bbox=[[st[5], st[7]], [st[6], st[8]]]))
    regions.sort(key=lambda r: -r["area"])
    return regions, vis_area


# --------------------------------------------------------------------------------------------
# defects


BULGE_SHAPES = ("blob", "flat_blob", "ridge", "multi_blob")
DENT_SHAPES = ("pit", "flat_pit", "trench", "collapsed_edge", "multi_pit")
WAVY_SHAPES = ("ripple_across", "ripple_along", "bulge_dent_pair", "ridge_trench")


def track_angle(scene, x, y):
    if scene.concentric:
        return math.atan2(y - scene.part.cy, x - scene.part.cx) + math.pi / 2
    return scene.track


def se_defect(rng, cfg, scene, sign, area, ratio, pu, pv, q, ang, cx, cy):
    h = scene.t / 2
    R = 2 * math.log(ratio)
    G = se_area_factor(pu, pv)
    sv = math.sqrt(area / (q * R ** (1 / pu + 1 / pv) * G))
    amp = ratio * h
    smin = amp / cfg["max_defect_slope"]
    if sv < smin:
        sv = smin
    su = q * sv
    return dict(type="se", cx=cx, cy=cy, ang=ang, su=su, sv=sv, pu=pu, pv=pv,
                amp=sign * amp, nominal_area=su * sv * R ** (1 / pu + 1 / pv) * G)


def place_defects(rng, cfg, scene, shape, cand, vis_area):
    """Defect primitives for a shape; centres chosen among visible top points `cand`."""
    part = scene.part
    h = scene.t / 2
    cxs, cys, cin = cand  # candidate x, y, inward distance
    amax = max(cfg["area_mm2"][0] * 1.05, min(cfg["area_mm2"][1],
                                                cfg["max_area_frac"] * vis_area))
    area = LU(rng, [cfg["area_mm2"][0], amax])
    rb = lambda: LU(rng, cfg["peak_ratio_bulge"])
    rd = lambda: LU(rng, cfg["peak_ratio_dent"])

    def pick(margin):
        ok = np.flatnonzero(cin >= margin)
        if len(ok) == 0:
            ok = np.flatnonzero(cin >= 0.5 * cin.max())
        j = ok[int(rng.integers(len(ok)))]
        return float(cxs[j]), float(cys[j])

    def margin_for(a):
        return min(0.6 * math.sqrt(a / math.pi), 0.4 * part.width)

    def blob(sign, a, ratio, flat=False, at=None):
        p = U(rng, [4.0, 8.0]) if flat else 2.0
        q = U(rng, [1.0, 2.5])
        if part.kind == "wall":
            ang = part.yaw
        else:
            ang = float(rng.uniform(0, math.pi))
        x, y = at if at else pick(margin_for(a))
        return se_defect(rng, cfg, scene, sign, a, ratio, p, p, q, ang, x, y)

    def ridge(sign, a, ratio, at=None, across_off=0.0):
        q = U(rng, cfg["ridge_aspect"])
        if at is None:
            x, y = pick(min(0.25 * math.sqrt(a / q), 0.4 * part.width))
        else:
            x, y = at
        ang = track_angle(scene, x, y) + math.radians(U(rng, [-4, 4]))
        x += -math.sin(ang) * across_off
        y += math.cos(ang) * across_off
        return se_defect(rng, cfg, scene, sign, a, ratio, 6.0, 2.0, q, ang, x, y)

    D = []
    if shape in ("blob", "pit", "flat_blob", "flat_pit"):
        sign = 1 if shape in ("blob", "flat_blob") else -1
        ratio = rb() if sign > 0 else rd()
        flat = shape.startswith("flat")
        if flat:
            ratio = min(ratio, cfg["flat_max_ratio"])
        D.append(blob(sign, area, ratio, flat))
    elif shape in ("ridge", "trench"):
        sign = 1 if shape == "ridge" else -1
        D.append(ridge(sign, area, rb() if sign > 0 else rd()))
    elif shape in ("multi_blob", "multi_pit"):
        sign = 1 if shape == "multi_blob" else -1
        nd = IU(rng, [2, 3])
        for _ in range(nd):
            a = max(cfg["area_mm2"][0], area / nd * U(rng, [0.6, 1.4]))
            D.append(blob(sign, a, rb() if sign > 0 else rd(), rng.random() < 0.3))
    elif shape == "collapsed_edge":
        near = np.flatnonzero(cin < 0.4)
        if len(near) == 0:
            return None
        j = near[int(rng.integers(len(near)))]
        x, y = float(cxs[j]), float(cys[j])
        sd = float(part.sdf(np.array(x), np.array(y)))
        gx, gy = part.grad(np.array(x), np.array(y))
        gx, gy = float(gx), float(gy)
        bx, by = x - sd * gx, y - sd * gy  # border point
        depth = U(rng, cfg["collapse_depth_mm"])
        depth = max(depth, U(rng, [1.3, 2.0]) * h)
        wc = min(U(rng, cfg["collapse_inward_mm"]), 0.9 * part.width)
        sl = U(rng, cfg["collapse_length_mm"]) / 2
        # inward normal -grad; frame: u along the tangent, v inward
        ang = math.atan2(gx, -gy)  # frame: (1,0) -> tangent, (0,1) -> inward (-grad)
        D.append(dict(type="collapse", cx=bx, cy=by, ang=ang, depth=depth, wc=wc, sl=sl,
                      nominal_area=2 * sl * wc * 0.5))
    elif shape in ("ripple_across", "ripple_along"):
        axis = "across" if shape == "ripple_across" else "along"
        lam = U(rng, cfg["ripple_wavelength_mm"])
        su = U(rng, cfg["ripple_patch_mm"]) / 2
        sv = U(rng, cfg["ripple_patch_mm"]) / 2
        if part.kind in ("wall", "ring"):
            sv = min(sv, 0.6 * part.width)  # across the narrow part
            if axis == "across":
                lam = min(lam, 1.6 * part.width)
        lim = math.sqrt(max(vis_area, 4.0)) * 0.5
        su, sv = min(su, lim * 1.5), min(sv, lim)
        x, y = pick(min(0.5 * sv, 0.4 * part.width))
        ang = track_angle(scene, x, y)
        ratio = LU(rng, cfg["ripple_ratio"])
        D.append(dict(type="ripple", cx=x, cy=y, ang=ang, su=max(su, lam), sv=max(sv, 0.7),
                      lam=lam, phase=float(rng.uniform(0, 2 * math.pi)), axis=axis,
                      amp=ratio * h, nominal_area=0.0))
    elif shape == "bulge_dent_pair":
        a1 = max(cfg["area_mm2"][0], area * U(rng, [0.3, 0.7]))
        a2 = max(cfg["area_mm2"][0], area * U(rng, [0.3, 0.7]))
        b = blob(1, a1, rb(), rng.random() < 0.3)
        r1 = math.sqrt(b["nominal_area"] / math.pi)
        r2 = math.sqrt(a2 / math.pi)
        if part.kind == "wall":
            ang = part.yaw + (0 if rng.random() < 0.5 else math.pi)
        else:
            ang = float(rng.uniform(0, 2 * math.pi))
        dist = (r1 + r2) * U(rng, [1.2, 2.0]) + 0.3
        x2, y2 = b["cx"] + dist * math.cos(ang), b["cy"] + dist * math.sin(ang)
        if part.sdf(np.array(x2), np.array(y2)) > -0.3:
            x2, y2 = b["cx"] - dist * math.cos(ang), b["cy"] - dist * math.sin(ang)
        D.append(b)
        D.append(blob(-1, a2, rd(), rng.random() < 0.3, at=(x2, y2)))
    elif shape == "ridge_trench":
        a1 = max(cfg["area_mm2"][0], area * U(rng, [0.35, 0.65]))
        a2 = max(cfg["area_mm2"][0], area * U(rng, [0.35, 0.65]))
        q = U(rng, cfg["ridge_aspect"])
        x, y = pick(min(0.4 * math.sqrt(a1 / q), 0.4 * part.width))
        r1 = ridge(1, a1, rb(), at=(x, y))
        off = (r1["sv"] * 2.2 + 0.4) * (1 if rng.random() < 0.5 else -1)
        if part.kind == "wall" or rng.random() < 0.3:
            # along the track: the trench continues the ridge (a track shifted in height)
            ang = r1["ang"]
            dist = r1["su"] * 2.2 + 0.5
            sgn = 1 if rng.random() < 0.5 else -1
            x2, y2 = x + sgn * dist * math.cos(ang), y + sgn * dist * math.sin(ang)
            r2 = ridge(-1, a2, rd(), at=(x2, y2))
            r2["ang"] = ang
        else:
            r2 = ridge(-1, a2, rd(), at=(x, y), across_off=off)
            r2["ang"] = r1["ang"]
        D += [r1, r2]
    else:
        raise ValueError(shape)
    return D


# --------------------------------------------------------------------------------------------
# one window


def nuisance_rng(seed, index, attempt, k):
    return np.random.default_rng([seed, index, attempt, 1000 + k])


def class_of(index, seed):
    perm = np.random.default_rng([seed, index // 4, 77]).permutation(4)
    return int(perm[index % 4])


def check_class(label, regions, planted_area, cfg):
    big = cfg["min_region_mm2"]
    tiny = cfg["forbidden_region_mm2"]
    bul = [r["area"] for r in regions if r["kind"] == "bulge"]
    den = [r["area"] for r in regions if r["kind"] == "dent"]
    mb = max(bul) if bul else 0.0
    md = max(den) if den else 0.0
    if label == 0:
        return mb < tiny and md < tiny
    if label == 1:
        return mb >= max(big, 0.3 * planted_area) and md < tiny
    if label == 2:
        return md >= max(big, 0.3 * planted_area) and mb < tiny
    return mb >= big and md >= big


def make_window(cfg, seed, index):
    label = class_of(index, seed)
    cname = CLASSES[label]
    for attempt in range(40):
        rng = np.random.default_rng([seed, index, attempt])
        t = U(rng, cfg["layer_thickness_mm"])
        part = Part(rng, cfg)
        scene = Scene(rng, cfg, part, t)
        if label == 0:
            shape = "none"
        else:
            shape = wchoice(rng, cfg["shape_weights"][cname])
        # window placement along and across the travel
        lat_range = cfg["lateral_offset_mm"]
        ok = False
        for _ in range(8):
            centre_along_frac = U(rng, [-0.85, 0.85])
            lateral = U(rng, [-1, 1])
            scan = Scan(rng, cfg, scene)
            ext_d = part.half_extent(scan.dx, scan.dy)
            ext_l = part.half_extent(scan.ex0, scan.ey0)
            ca = centre_along_frac * ext_d
            la = lateral * min(lat_range, max(ext_l - 3.0, 0.0) + lat_range * 0.3)
            scan.place(ca, la)
            # pass 1: coarse, flat top, to find the visible top
            kk = np.arange(0, scan.k, 4)
            ii = np.arange(0, scan.m, 3)
            R1 = scan.rays(kk, ii)
            x1, y1, z1, ty1, v1 = cast(scene, R1, with_defects=False)
            top1 = (ty1 == 0) & v1
            if top1.sum() < 20:
                continue
            px, py = x1[top1], y1[top1]
            cell = 0.5
            cells = np.unique(np.stack([(px / cell).astype(int), (py / cell).astype(int)], 1),
                              axis=0)
            vis_area = len(cells) * cell * cell
            if vis_area < cfg["min_top_area_mm2"]:
                continue
            if shape == "collapsed_edge":
                cin = -part.sdf(px, py)
                if (cin < 0.4).sum() < 10:
                    continue
            ok = True
            break
        if not ok:
            continue
        cin = -part.sdf(px, py)
        # keep candidates away from the strip ends and the line ends
        alg = (px - part.cx) * scan.dx + (py - part.cy) * scan.dy
        lat = (px - part.cx) * scan.ex0 + (py - part.cy) * scan.ey0
        a0, a1 = np.percentile(alg, [1, 99])
        l0, l1 = np.percentile(lat, [1, 99])
        edge = np.minimum(np.minimum(alg - a0, a1 - alg), np.minimum(lat - l0, l1 - lat))
        # a collapsed edge sits on the border; the other defects keep clear of the window ends
        cin_eff = cin if shape == "collapsed_edge" else np.minimum(cin, edge)
        if shape != "none":
            D = place_defects(rng, cfg, scene, shape, (px, py, cin_eff), vis_area)
            if D is None:
                continue
            scene.defects = D
        # substrate spatter
        for _ in range(IU(rng, cfg["substrate_spatter_count"])):
            j = int(rng.integers(len(x1)))
            if ty1[j] == 2:
                scene.spatter.append((float(x1[j]), float(y1[j]), U(rng, [0.05, 0.3]),
                                      U(rng, [0.1, 0.3])))
        # pass 2: all rays
        R = scan.rays()
        x, y, z, typ, vis = cast(scene, R)
        # acquisition drop-outs
        nrng = nuisance_rng(seed, index, attempt, 0)
        tags = []
        K, M = scan.k, scan.m
        keep = vis.copy()
        prof_ok = np.ones(K, bool)
        if nrng.random() < cfg["gap_prob"]:
            prof_ok &= nrng.random(K) >= U(nrng, cfg["missing_profile_frac"])
            for _ in range(IU(nrng, cfg["gap_count"])):
                g0 = int(nrng.integers(K))
                prof_ok[g0:g0 + IU(nrng, cfg["gap_profiles"])] = False
            grid = keep.reshape(K, M)
            for _ in range(IU(nrng, cfg["dropout_count"])):
                k0 = int(nrng.integers(K))
                i0 = int(nrng.integers(M))
                grid[k0:k0 + IU(nrng, cfg["dropout_profiles"]),
                     i0:i0 + max(1, IU(nrng, cfg["dropout_points"]) // scan.decim)] = False
            tags.append("gaps")
        keep &= np.repeat(prof_ok, M)
        wall_keep = U(nrng, cfg["wall_keep"])
        wall = typ == 1
        keep &= ~wall | (nrng.random(len(x)) < wall_keep)
        if (~vis & (typ == 2)).sum() > 0.005 * len(x):
            tags.append("shadows")
        if (wall & keep).sum() > 30:
            tags.append("side_walls")
        top_keep = (typ == 0) & keep
        if top_keep.sum() < 50:
            continue
        occ_cell = max(0.25, 1.6 * max(scan.spacing * 1.05, scan.across_spacing *
                                       (scan.standoff / scan.ref_dist)))
        regions, vis_area2 = truth_regions(scene, x[top_keep], y[top_keep], occ_cell, t,
                                           min_area=0.5)
        planted = max([d.get("nominal_area", 0.0) for d in scene.defects], default=0.0)
        if shape in ("multi_blob", "multi_pit", "ripple_across", "ripple_along",
                     "bulge_dent_pair", "ridge_trench"):
            planted = 0.0
        if not check_class(label, regions, planted, cfg):
            continue
        # ---- sensor artefacts on the kept points
        sel = np.flatnonzero(keep)
        X, Y, Z = x[sel].copy(), y[sel].copy(), z[sel].copy()
        T = typ[sel]
        n = len(sel)
        rng2 = nuisance_rng(seed, index, attempt, 1)
        if rng2.random() < cfg["mixed_pixel_prob"]:
            wmp = U(rng2, cfg["mixed_pixel_width_mm"])
            rate = U(rng2, cfg["mixed_pixel_rate"])
            sd = part.sdf(X, Y)
            edge = (np.abs(sd) < wmp) & (T != 1) & (rng2.random(n) < rate)
            if edge.any():
                frac = rng2.uniform(0.05, 0.95, edge.sum())
                ztop = scene.top(X[edge], Y[edge])
                Z[edge] = frac * ztop + (1 - frac) * 0.0
                tags.append("mixed_pixels")
        sigma = U(rng2, cfg["noise_mm"])
        noise = rng2.normal(0, sigma, n) * np.where(T == 1, 2.5, 1.0)
        Z += noise
        if sigma >= cfg["high_noise_mm"]:
            tags.append("high_noise")
        kk_sel = R["kidx"][sel]
        ii_sel = R["iidx"][sel]
        if rng2.random() < cfg["streak_prob"]:
            ns = IU(rng2, cfg["streak_count"])
            for _ in range(ns):
                k0 = int(rng2.integers(K))
                nk = IU(rng2, cfg["streak_profiles"])
                i0 = int(rng2.integers(M))
                ni = max(2, IU(rng2, cfg["streak_points"]) // scan.decim)
                off = U(rng2, cfg["streak_offset_mm"]) * (1 if rng2.random() < 0.65 else -1)
                m = (kk_sel >= k0) & (kk_sel < k0 + nk) & (ii_sel >= i0) & (ii_sel < i0 + ni)
                if m.any():
                    ph = (ii_sel[m] - i0 + 0.5) / ni
                    Z[m] += off * np.sin(math.pi * ph) ** 0.5 * (1 + 0.2 * rng2.standard_normal(
                        m.sum()))
            tags.append("streaks")
        ofrac = 0.0
        if rng2.random() < cfg["outlier_prob"]:
            ofrac = U(rng2, cfg["outlier_frac"])
            no = int(round(ofrac * n))
            if no:
                j = rng2.choice(n, no, replace=False)
                near = rng2.random(no) < cfg["outlier_near_share"]
                mag = np.where(near, rng2.uniform(*cfg["outlier_near_mm"], no),
                               rng2.uniform(*cfg["outlier_far_mm"], no))
                sgn = np.where(rng2.random(no) < 0.5, -1.0, 1.0)
                Z[j] += sgn * mag
                tags.append("outliers")
        if scan.fan:
            tags.append("fan")
        if scene.tilt_deg >= cfg["tilt_tag_deg"]:
            tags.append("tilt")
        pts = np.stack([X, Y, Z], 1).astype("<f4")
        defects = []
        for r in regions:
            defects.append(dict(kind=r["kind"], centroid=[round(r["cx"], 4), round(r["cy"], 4),
                                                          round(r["cz"], 4)],
                                peak_mm=round(r["peak"], 4), area_mm2=round(r["area"], 3),
                                bbox=[[round(v, 3) for v in r["bbox"][0]],
                                      [round(v, 3) for v in r["bbox"][1]]]))
        info = dict(label=label, cls=cname, t=t, part=part.kind, tags=sorted(set(tags)),
                    shape=shape, defects=defects, top_z=scene.top_z,
                    plane=[round(v, 8) for v in scene.plane_coeffs()],
                    tilt_deg=round(scene.tilt_deg, 3), noise_mm=round(sigma, 4),
                    outlier_frac=round(ofrac, 4), spacing_mm=round(scan.spacing, 4),
                    speed_mm_s=round(scan.speed, 2), duration_s=round(scan.duration, 3),
                    points_per_line=scan.npl, decimation=scan.decim, profiles=int(prof_ok.sum()),
                    visible_top_mm2=round(vis_area2, 1), texture_frac=round(scene.texture_frac, 3),
                    attempt=attempt)
        return pts, info
    raise RuntimeError(f"window {index}: no valid draw in 40 attempts")


def write_pcd(path, pts):
    n = len(pts)
    head = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n"
            "SIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH %d\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA binary\n" % (n, n))
    with open(path, "wb") as f:
        f.write(head.encode("ascii"))
        f.write(np.ascontiguousarray(pts, dtype="<f4").tobytes())


def run_one(args):
    cfg, seed, index, out = args
    pts, info = make_window(cfg, seed, index)
    name = "window_%05d.pcd" % index
    write_pcd(os.path.join(out, name), pts)
    rec = {"file": name, "label": info["label"], "class": info["cls"],
           "layer_thickness": round(info["t"], 5), "part": info["part"],
           "nuisances": info["tags"], "defect_shape": info["shape"],
           "defects": info["defects"], "top_z": round(info["top_z"], 5),
           "points": int(len(pts))}
    for k in ("plane", "tilt_deg", "noise_mm", "outlier_frac", "spacing_mm", "speed_mm_s",
              "duration_s", "points_per_line", "decimation", "profiles", "visible_top_mm2",
              "texture_frac", "attempt"):
        rec[k] = info[k]
    return rec


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--n", type=int, required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--first", type=int, default=0, help="index of the first window")
    ap.add_argument("--jobs", type=int, default=1)
    a = ap.parse_args()
    with open(a.config) as f:
        cfg = json.load(f)
    os.makedirs(a.out, exist_ok=True)
    jobs = [(cfg, a.seed, i, a.out) for i in range(a.first, a.first + a.n)]
    t0 = time.time()
    if a.jobs > 1:
        import multiprocessing as mp
        with mp.Pool(a.jobs) as pool:
            recs = pool.map(run_one, jobs, chunksize=1)
    else:
        recs = [run_one(j) for j in jobs]
    with open(os.path.join(a.out, "labels.jsonl"), "w") as f:
        for r in recs:
            f.write(json.dumps(r) + "\n")
    npts = [r["points"] for r in recs]
    cls = [r["label"] for r in recs]
    print("%d windows in %.1f s -> %s; points median %d (min %d, max %d); classes %s"
          % (len(recs), time.time() - t0, a.out, int(np.median(npts)), min(npts), max(npts),
             [cls.count(c) for c in range(4)]), file=sys.stderr)


if __name__ == "__main__":
    main()
