#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""How D2VR's frame time scales (issue 15: "the scaling exponents in K, pixels and detector size,
memory per view, and the same ratios against the 256^3 grid").

render_bench's scene (Marschner-Lobb, detector over [-1.1, 1.1] mm, frame_box camera at azimuth
0.6, elevation 0.45 rad; iso 0.5, render_bench's transfer function for DVR; octree on, built once
per field and passed to every render as render_bench does) is rendered in iso, DVR and MIP while
ONE parameter varies from the base point (K = 128 views of 128^2, 256^2 image):

  K           32, 64, 128, 256 views
  pixels      128^2, 256^2, 512^2 image
  detector    64^2, 128^2, 256^2 (the default step is half a detector pixel, so the samples per
              ray grow with the edge), and again at the 128^2 set's step ("fixed step": only the
              tables' size changes)

The frame time is RenderStats' "render" stage (median of --repeats after one warm-up render); the
exponent is the least-squares slope of log(time) against log(parameter), the parameter being the
view count or the pixel count (rows x cols). Samples and projection look-ups per second show what
the time follows. One-time costs against K and detector: the field build (filtering into the
tables) and the octree build. Memory per view: ProjectionField.memory_bytes / K for float32 and
float16 tables, and the peak RSS of the field build in a child process in units of the raw set
(the method of tests/native/peak_memory_test.cpp). Grid baseline: a 256^3 FBP (GridField.reconstruct)
of the base field, its octree, and its frames at its own default step (half a voxel) and at D2VR's;
"grid overtakes from frame N": the first frame of an orbit from which the grid's total (field build +
FBP + octree + N frames) stays below D2VR's (field build + octree + N frames).

Sets: the K = 256 set is scanned once and every 2nd/4th/8th view taken for smaller K (the angles
k pi / K coincide exactly); the 64^2 set is scanned; the 256^2 set is the 128^2 scan interpolated
bilinearly onto the finer pixel centres (an analytic scan of it takes minutes on 2 cores; the
frame's work depends on the geometry and on where the surfaces lie, not on the fine detail), or
scanned with --exact-scans.

Run: PYTHONPATH=build/python /usr/bin/python3 tests/bench/scaling_report.py [--json PATH] [--quick]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time

MODES = ("iso", "dvr", "mip")

# The sweeps (--quick: the same shape at a size that runs in seconds).
FULL = {"K": [32, 64, 128, 256], "pixels": [128, 256, 512], "detector": [64, 128, 256],
        "base_K": 128, "base_image": 256, "base_detector": 128, "grid": 256, "repeats": 3}
QUICK = {"K": [32, 64, 128], "pixels": [64, 128, 256], "detector": [32, 64, 128],
         "base_K": 64, "base_image": 128, "base_detector": 64, "grid": 96, "repeats": 1}


# ---- arithmetic (tests/python/test_scaling_report.py checks it without rendering)

def fit_power_law(xs, ys) -> tuple[float, float]:
    """Least-squares fit of log y = log c + e log x: returns (e, c)."""
    if len(xs) != len(ys) or len(xs) < 2:
        raise ValueError(f"fit_power_law: need >= 2 points of equal count; got {len(xs)} x and {len(ys)} y")
    if any(not (v > 0 and math.isfinite(v)) for v in list(xs) + list(ys)):
        raise ValueError(f"fit_power_law: every x and y must be positive and finite; got x {list(xs)}, y {list(ys)}")
    if len(set(xs)) == 1:
        raise ValueError(f"fit_power_law: every x is the same ({xs[0]}); expected at least two values")
    log_c, e = fit_affine([math.log(x) for x in xs], [math.log(y) for y in ys])
    return e, math.exp(log_c)


def fit_affine(xs, ys) -> tuple[float, float]:
    """Least-squares fit of y = a + b x: returns (a, b) (the K sweep's fixed and per-view parts)."""
    if len(xs) != len(ys) or len(xs) < 2:
        raise ValueError(f"fit_affine: need >= 2 points of equal count; got {len(xs)} x and {len(ys)} y")
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    if sxx == 0:
        raise ValueError(f"fit_affine: every x is the same ({xs[0]}); expected at least two values")
    b = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx
    return my - b * mx, b


def overtake_frame(grid_once: float, grid_frame: float, d2vr_once: float, d2vr_frame: float):
    """First frame N >= 1 of an orbit from which grid_once + N grid_frame < d2vr_once + N d2vr_frame
    holds for every later frame; None if the grid never stays ahead (its frame is not cheaper)."""
    def ahead(n: int) -> bool:
        return grid_once + n * grid_frame < d2vr_once + n * d2vr_frame

    saving = d2vr_frame - grid_frame  # what each grid frame saves
    if saving < 0 or (saving == 0 and not ahead(1)):
        return None
    if saving == 0:
        return 1
    n = max(1, math.floor((grid_once - d2vr_once) / saving) + 1)
    # The closed form in floating point can be one off where the totals tie; the inequality decides.
    while n > 1 and ahead(n - 1):
        n -= 1
    while not ahead(n):
        n += 1
    return n


# ---- measurement

def ml_transfer(d2vr):
    # render_bench's ml_transfer: transparent below 0.4, a ramp to 20 / mm at 0.6, warm to white.
    return d2vr.TransferFunction.from_points([(0.0, 0, 0, 0, 0), (0.4, 0.8, 0.3, 0.1, 0), (0.5, 1.0, 0.7, 0.3, 8),
                                              (0.6, 1, 1, 1, 20), (1.0, 1, 1, 1, 20)], 256, "extinction", 1.0, 0.0, 1.0)


def settings_for(d2vr, mode: str, step_mm: float = 0.0):
    s = d2vr.RenderSettings(mode=mode, culling="on")
    s.iso_value = 0.5
    s.transfer = ml_transfer(d2vr)
    s.step_mm = step_mm
    return s


def camera(d2vr, size: int, azimuth: float = 0.6):
    # render_bench's camera: the box [-0.82, 0.82]^3 at azimuth 0.6, elevation 0.45 rad.
    return d2vr.Camera.frame_box([-0.82] * 3, [0.82] * 3, azimuth, 0.45, size, size, "perspective", 50.0, 1.0)


def geometry(d2vr, views: int, det: int):
    return d2vr.uniform_geometry(views, det, det, 1.1, -1.1, 1.1)


def upsample2(data):
    """(K, n, n) -> (K, 2n, 2n) bilinear at the finer detector's pixel centres (edges clamped)."""
    import numpy as np

    def axis(a, ax):
        n = a.shape[ax]
        x = (np.arange(2 * n) + 0.5) / 2.0 - 0.5  # fine centres in coarse pixel units
        i0 = np.clip(np.floor(x).astype(int), 0, n - 1)
        i1 = np.clip(i0 + 1, 0, n - 1)
        w = np.clip(x - np.floor(x), 0.0, 1.0)
        shape = [1] * a.ndim
        shape[ax] = 2 * n
        w = w.reshape(shape).astype(np.float32)
        return np.take(a, i0, axis=ax) * (1 - w) + np.take(a, i1, axis=ax) * w

    return np.ascontiguousarray(axis(axis(data, 1), 2), dtype=np.float32)


class Sets:
    """The projection sets of the sweeps, made once each (see the module's docstring)."""

    def __init__(self, d2vr, cfg, exact: bool, log):
        self.d2vr, self.cfg, self.exact, self.log = d2vr, cfg, exact, log
        self.cache: dict = {}
        self.scan_s: dict = {}

    def _scan(self, views, det):
        t0 = time.perf_counter()
        s = self.d2vr.scan(self.d2vr.MarschnerLobb(), geometry(self.d2vr, views, det), det, det)
        self.scan_s[f"{views}x{det}^2"] = time.perf_counter() - t0
        self.log(f"scanned {views} views of {det}^2 in {time.perf_counter() - t0:.1f} s")
        return s

    def get(self, views: int, det: int):
        key = (views, det)
        if key in self.cache:
            return self.cache[key]
        base_det, kmax = self.cfg["base_detector"], max(self.cfg["K"])
        if det == base_det and views != kmax and kmax % views == 0:
            full = self.get(kmax, det)
            s = self.d2vr.ProjectionSet(full.data[:: kmax // views], geometry(self.d2vr, views, det))
        elif det == 2 * base_det and not self.exact:
            s = self.d2vr.ProjectionSet(upsample2(self.get(views, base_det).data), geometry(self.d2vr, views, det))
        else:
            s = self._scan(views, det)
        self.cache[key] = s
        return s


def render_times(d2vr, field, tree, cam, mode, repeats, step_mm=0.0):
    """Median render-stage seconds over `repeats` (after one warm-up), samples, look-ups."""
    s = settings_for(d2vr, mode, step_mm)
    d2vr.render(field, cam, s, octree=tree)
    secs, st = [], None
    for _ in range(repeats):
        _, st = d2vr.render(field, cam, s, octree=tree)
        secs.append(st["stages"]["render"]["seconds"])
    t = statistics.median(secs)
    return {"render_s": t, "all_s": secs, "samples": int(st["samples"]), "lookups": float(st["projection_lookups"]),
            "samples_per_s": st["samples"] / t, "lookups_per_s": st["projection_lookups"] / t,
            "step_mm": st["step_mm"], "octree_depth": st["octree_depth"]}


def build_field(d2vr, pset, repeats):
    """(field, median field-build seconds, tree, median octree-build seconds)."""
    fs, field = [], None
    for _ in range(max(1, repeats)):
        del field
        t0 = time.perf_counter()
        field = d2vr.ProjectionField(pset, interpolation="linear")
        fs.append(time.perf_counter() - t0)
    ts, tree = [], None
    for _ in range(max(1, min(2, repeats))):
        del tree
        tree = d2vr.MinMaxOctree.build(field)
        ts.append(tree.build_seconds)
    return field, statistics.median(fs), tree, statistics.median(ts)


PEAK_CHILD = r"""
import ctypes, sys, numpy as np, d2vr
k, d, storage = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
def kb(key):
    for line in open('/proc/self/status'):
        if line.startswith(key + ':'):
            return int(line.split()[1])
    return -1
geom = d2vr.uniform_geometry(k, d, d, 1.1, -1.1, 1.1)
data = (np.arange(k * d * d, dtype=np.float32) % 977).reshape(k, d, d) * 1e-3
pset = d2vr.ProjectionSet(data, geom)
del data
# The process's own first-build costs (threads, FFT plans, code pages) made before the mark is reset.
d2vr.ProjectionField(d2vr.ProjectionSet(np.full((4, 8, d), 0.5, np.float32), d2vr.uniform_geometry(4, 8, d, 1.1, -1.1, 1.1)),
                     interpolation='linear', storage=storage)
# Freed temporaries (numpy's, the warm-up's) stay in malloc's heap and a build would reuse them
# unseen: hand them back first.
ctypes.CDLL('libc.so.6').malloc_trim(0)
rss = kb('VmRSS')
try:
    open('/proc/self/clear_refs', 'w').write('5')
except OSError:
    pass
hwm0 = kb('VmHWM')
if rss < 0 or hwm0 < 0 or hwm0 > rss + 1024:
    print('unmeasurable'); sys.exit(0)
f = d2vr.ProjectionField(pset, interpolation='linear', storage=storage)
raw_kb = k * d * d * 4 / 1024.0
print((kb('VmHWM') - (rss - raw_kb)) / raw_kb, f.memory_bytes / 1024.0 / raw_kb)
"""


def peak_ratio(views, det, storage):
    """Peak RSS of a field build (the caller's set included) / raw set, in a child; None if unmeasurable."""
    out = subprocess.run([sys.executable, "-c", PEAK_CHILD, str(views), str(det), storage], check=True,
                         capture_output=True, text=True).stdout.split()
    return None if not out or out[0] == "unmeasurable" else float(out[0])


def measure(d2vr, cfg, exact, log) -> dict:
    t_start = time.perf_counter()
    sets = Sets(d2vr, cfg, exact, log)
    reps = cfg["repeats"]
    bK, bI, bD = cfg["base_K"], cfg["base_image"], cfg["base_detector"]
    # (views, detector) -> images, and the fixed-step detector runs at the base set's step.
    plan: dict = {}
    for k in cfg["K"]:
        plan.setdefault((k, bD), set()).add(bI)
    for p in cfg["pixels"]:
        plan.setdefault((bK, bD), set()).add(p)
    for d in cfg["detector"]:
        plan.setdefault((bK, d), set()).add(bI)
    base_step = 0.5 * geometry(d2vr, bK, bD).du_mm  # half of the base detector's pixel (default_step_mm)
    runs, one_time, memory = [], [], []
    n_cfg = sum(len(v) for v in plan.values()) + sum(1 for d in cfg["detector"] if d != bD)
    i_cfg = 0
    base = {}
    for (k, d) in sorted(plan, key=lambda kd: (kd[1], kd[0])):
        pset = sets.get(k, d)
        field, field_s, tree, tree_s = build_field(d2vr, pset, reps)
        # The first image's one-time work as a fresh field's first render does it (the context picks
        # the octree depth for the scene, which may be coarser than the full one built above).
        fresh = d2vr.ProjectionField(pset, interpolation="linear")
        _, st0 = d2vr.render(fresh, camera(d2vr, bI), settings_for(d2vr, "iso"))
        first_once = sum(v["seconds"] for n, v in st0["stages"].items() if n != "render" and not v["skipped"])
        del fresh
        f16 = d2vr.ProjectionField(pset, interpolation="linear", storage="float16")
        one_time.append({"K": k, "detector": d, "field_build_s": field_s, "octree_build_s": tree_s,
                         "octree_depth": tree.depth, "first_render_one_time_s": first_once,
                         "first_render_octree_depth": st0["octree_depth"], "first_render_s": st0["stages"]["render"]["seconds"]})
        memory.append({"K": k, "detector": d, "raw_bytes": 4 * k * d * d,
                       "field_bytes_float32": field.memory_bytes, "field_bytes_float16": f16.memory_bytes,
                       "per_view_float32": field.memory_bytes / k, "per_view_float16": f16.memory_bytes / k,
                       "model_per_view_float32": d2vr.ProjectionField.estimate_bytes(pset)["per_view_held"],
                       "octree_bytes": tree.memory_bytes})
        del f16
        variants = [(img, 0.0) for img in sorted(plan[(k, d)])]
        if k == bK and d != bD:
            variants.append((bI, base_step))
        for img, step in variants:
            cam = camera(d2vr, img)
            row = {"K": k, "detector": d, "image": img, "fixed_step": step > 0, "modes": {}}
            for mode in MODES:
                row["modes"][mode] = render_times(d2vr, field, tree, cam, mode, reps, step)
            runs.append(row)
            i_cfg += 1
            log(f"[{i_cfg}/{n_cfg}] K={k} detector={d}^2 image={img}^2{' fixed step' if step else ''}: " +
                ", ".join(f"{m} {row['modes'][m]['render_s']:.3f} s" for m in MODES) +
                f" (field {field_s:.3f} s, octree {tree_s:.3f} s; {time.perf_counter() - t_start:.0f} s in, "
                f"load {os.getloadavg()[0]:.1f})")
        if (k, d) == (bK, bD):
            base_field = field
            base = {"field_s": field_s, "tree_s": tree_s}
        else:
            del field, tree

    # Grid baseline from the base field.
    n = cfg["grid"]
    t0 = time.perf_counter()
    grid = d2vr.GridField.reconstruct(base_field, n)
    fbp_s = time.perf_counter() - t0
    gtree = d2vr.MinMaxOctree.build(grid)
    cam = camera(d2vr, bI)
    grid_rows = {}
    for label, step in (("grid_default_step", 0.0), ("d2vr_step", base_step)):
        grid_rows[label] = {m: render_times(d2vr, grid, gtree, cam, m, reps, step) for m in MODES}
    log(f"grid {n}^3: FBP {fbp_s:.2f} s, octree {gtree.build_seconds:.3f} s; frames " +
        ", ".join(f"{m} {grid_rows['grid_default_step'][m]['render_s']:.3f} s" for m in MODES))
    return {"config": cfg, "exact_scans": exact, "runs": runs, "one_time": one_time, "memory": memory,
            "scan_s": sets.scan_s, "base_step_mm": base_step,
            "grid": {"size": n, "fbp_s": fbp_s, "reconstruction_seconds": grid.reconstruction_seconds,
                     "octree_build_s": gtree.build_seconds, "octree_depth": gtree.depth,
                     "bytes": 4 * n ** 3, "frames": grid_rows},
            "base_one_time": base, "wall_s": time.perf_counter() - t_start}


def add_peaks(res, log):
    for m in res["memory"]:
        for storage in ("float32", "float16"):
            m[f"peak_ratio_{storage}"] = peak_ratio(m["K"], m["detector"], storage)
        log(f"peak RSS K={m['K']} detector={m['detector']}^2: float32 {m['peak_ratio_float32']}, "
            f"float16 {m['peak_ratio_float16']} x raw")


# ---- analysis and report

def sweep_rows(res, sweep):
    cfg = res["config"]
    bK, bI, bD = cfg["base_K"], cfg["base_image"], cfg["base_detector"]
    pick = {"K": lambda r: r["detector"] == bD and r["image"] == bI and not r["fixed_step"],
            "pixels": lambda r: r["K"] == bK and r["detector"] == bD and not r["fixed_step"],
            "detector": lambda r: r["K"] == bK and r["image"] == bI and not r["fixed_step"],
            "detector_fixed_step": lambda r: r["K"] == bK and r["image"] == bI and (r["fixed_step"] or r["detector"] == bD)}
    x = {"K": lambda r: r["K"], "pixels": lambda r: r["image"] ** 2, "detector": lambda r: r["detector"] ** 2,
         "detector_fixed_step": lambda r: r["detector"] ** 2}
    rows = sorted((r for r in res["runs"] if pick[sweep](r)), key=x[sweep])
    return [x[sweep](r) for r in rows], rows


SWEEPS = (("K", "K (views)"), ("pixels", "image pixels"), ("detector", "detector pixels (step = half a pixel)"),
          ("detector_fixed_step", "detector pixels (fixed step)"))


def analyse(res) -> dict:
    out = {"exponents": {}, "one_time_exponents": {}, "grid": {}}
    cfg = res["config"]
    # The base configuration's run (fixed-step runs exist only off the base detector).
    base = next(r for r in res["runs"] if r["K"] == cfg["base_K"] and r["detector"] == cfg["base_detector"]
                and r["image"] == cfg["base_image"])
    for sweep, _ in SWEEPS:
        xs, rows = sweep_rows(res, sweep)
        if len(xs) < 2:
            continue
        e = {}
        for m in MODES:
            ts = [r["modes"][m]["render_s"] for r in rows]
            e[m] = {"time": fit_power_law(xs, ts)[0],
                    "samples": fit_power_law(xs, [r["modes"][m]["samples"] for r in rows])[0],
                    "lookups": fit_power_law(xs, [r["modes"][m]["lookups"] for r in rows])[0]}
        out["exponents"][sweep] = e
        if sweep == "K":
            # Frame time = fixed part (rays, octree walk, compositing) + K x per-view part (look-ups).
            out["K_affine"] = {}
            for m in MODES:
                a, b = fit_affine(xs, [r["modes"][m]["render_s"] for r in rows])
                out["K_affine"][m] = {"fixed_s": a, "per_view_s": b,
                                      "fixed_fraction_at_base": a / base["modes"][m]["render_s"]}
    for sweep, sel, xk in (("K", lambda o: o["detector"] == cfg["base_detector"], "K"),
                           ("detector", lambda o: o["K"] == cfg["base_K"], "detector")):
        rows = sorted((o for o in res["one_time"] if sel(o)), key=lambda o: o[xk])
        xs = [o[xk] if xk == "K" else o[xk] ** 2 for o in rows]
        out["one_time_exponents"][sweep] = {k: fit_power_law(xs, [o[k] for o in rows])[0]
                                            for k in ("field_build_s", "octree_build_s")}
    b1 = res["base_one_time"]
    g = res["grid"]
    d_once = b1["field_s"] + b1["tree_s"]
    g_once = b1["field_s"] + g["fbp_s"] + g["octree_build_s"]
    for label, frames in g["frames"].items():
        out["grid"][label] = {m: {"d2vr_frame_s": base["modes"][m]["render_s"], "grid_frame_s": frames[m]["render_s"],
                                  "frame_ratio": base["modes"][m]["render_s"] / frames[m]["render_s"],
                                  "overtake_frame": overtake_frame(g_once, frames[m]["render_s"], d_once,
                                                                   base["modes"][m]["render_s"])}
                              for m in MODES}
    out["d2vr_one_time_s"], out["grid_one_time_s"] = d_once, g_once
    return out


def markdown(res, an) -> str:
    cfg = res["config"]
    L = []
    L.append(f"Load average {res['load'][0]:.2f} at start, {res['load'][1]:.2f} at end; {res['wall_s']:.0f} s; "
             f"medians of {cfg['repeats']} renders.")
    L.append("")
    L.append("Exponents e of time ~ parameter^e (least squares over the sweep); look-ups: the same for the "
             "frame's projection look-ups; per look-up: the difference (time per look-up).")
    L.append("")
    L.append("| sweep | iso | DVR | MIP | look-ups (iso / DVR / MIP) | per look-up (iso / DVR / MIP) |")
    L.append("|---|---|---|---|---|---|")
    for sweep, label in SWEEPS:
        if sweep not in an["exponents"]:
            continue
        e = an["exponents"][sweep]
        xs, _ = sweep_rows(res, sweep)
        L.append(f"| {label}, {min(xs)}..{max(xs)} | " + " | ".join(f"{e[m]['time']:.2f}" for m in MODES) + " | " +
                 " / ".join(f"{e[m]['lookups']:.2f}" for m in MODES) + " | " +
                 " / ".join(f"{e[m]['time'] - e[m]['lookups']:.2f}" for m in MODES) + " |")
    if "K_affine" in an:
        L.append("")
        L.append("Against K, time = a + b K (least squares): " + "; ".join(
            f"{m} a = {v['fixed_s'] * 1e3:.0f} ms + {v['per_view_s'] * 1e3:.2f} ms per view "
            f"(a is {100 * v['fixed_fraction_at_base']:.0f} % of the K = {cfg['base_K']} frame)"
            for m, v in an["K_affine"].items()) + ".")
    L.append("")
    L.append("| K | detector | image | step | iso s | DVR s | MIP s | iso / DVR / MIP look-ups per s (1e9) |")
    L.append("|---|---|---|---|---|---|---|---|")
    for r in sorted(res["runs"], key=lambda r: (r["detector"], r["K"], r["image"], r["fixed_step"])):
        md = r["modes"]
        L.append(f"| {r['K']} | {r['detector']}² | {r['image']}² | {md['iso']['step_mm'] * 1e3:.2f} µm | " +
                 " | ".join(f"{md[m]['render_s']:.3f}" for m in MODES) + " | " +
                 " / ".join(f"{md[m]['lookups_per_s'] / 1e9:.2f}" for m in MODES) + " |")
    L.append("")
    L.append("| K | detector | field build s | octree build s (depth) | first iso render's one-time s (depth) | "
             "MiB per view float32 / float16 | octree MiB | peak RSS / raw float32 / float16 |")
    L.append("|---|---|---|---|---|---|---|---|")
    mem = {(m["K"], m["detector"]): m for m in res["memory"]}
    fmt = lambda v: "n/a" if v is None else f"{v:.2f}"
    for o in sorted(res["one_time"], key=lambda o: (o["detector"], o["K"])):
        m = mem[(o["K"], o["detector"])]
        L.append(f"| {o['K']} | {o['detector']}² | {o['field_build_s']:.3f} | {o['octree_build_s']:.3f} "
                 f"({o['octree_depth']}) | {o['first_render_one_time_s']:.3f} ({o['first_render_octree_depth']}) | "
                 f"{m['per_view_float32'] / 2**20:.4f} / {m['per_view_float16'] / 2**20:.4f} | "
                 f"{m['octree_bytes'] / 2**20:.1f} | "
                 f"{fmt(m.get('peak_ratio_float32'))} / {fmt(m.get('peak_ratio_float16'))} |")
    ot = an["one_time_exponents"]
    L.append("")
    L.append("One-time exponents: field build K^%.2f, detector pixels^%.2f; octree build K^%.2f, detector pixels^%.2f."
             % (ot["K"]["field_build_s"], ot["detector"]["field_build_s"], ot["K"]["octree_build_s"],
                ot["detector"]["octree_build_s"]))
    g = res["grid"]
    L.append("")
    L.append(f"Grid {g['size']}³ from the base field: FBP {g['fbp_s']:.2f} s, octree {g['octree_build_s']:.3f} s, "
             f"{g['bytes'] / 2**20:.1f} MiB (D2VR's field: "
             f"{mem[(cfg['base_K'], cfg['base_detector'])]['field_bytes_float32'] / 2**20:.1f} MiB). One-time: grid "
             f"{an['grid_one_time_s']:.2f} s, D2VR {an['d2vr_one_time_s']:.2f} s (both include the field build).")
    L.append("")
    L.append("| grid step | mode | D2VR frame s | grid frame s | D2VR / grid | grid overtakes from frame |")
    L.append("|---|---|---|---|---|---|")
    for label, rows in an["grid"].items():
        for m in MODES:
            x = rows[m]
            L.append(f"| {label.replace('_', ' ')} | {m} | {x['d2vr_frame_s']:.3f} | {x['grid_frame_s']:.3f} | "
                     f"{x['frame_ratio']:.1f} | {x['overtake_frame'] if x['overtake_frame'] is not None else 'never'} |")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes, one repeat (< 60 s)")
    ap.add_argument("--repeats", type=int, default=None, help="renders per median (default 3, quick 1)")
    ap.add_argument("--exact-scans", action="store_true", help="scan the 2x detector instead of interpolating")
    ap.add_argument("--no-peak", action="store_true", help="skip the peak-RSS child processes")
    ap.add_argument("--json", default=None, help="write every figure here (atomically)")
    args = ap.parse_args(argv)
    import d2vr

    cfg = dict(QUICK if args.quick else FULL)
    if args.repeats is not None:
        if args.repeats < 1:
            ap.error(f"--repeats must be >= 1; got {args.repeats}")
        cfg["repeats"] = args.repeats
    log = lambda s: print(s, file=sys.stderr, flush=True)
    load0 = os.getloadavg()[0]
    res = measure(d2vr, cfg, args.exact_scans, log)
    if not args.no_peak:
        add_peaks(res, log)
    res["load"] = [load0, os.getloadavg()[0]]
    res["cpus"] = os.cpu_count()
    an = analyse(res)
    res["analysis"] = an
    text = markdown(res, an)
    print(text, end="")
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        d2vr.write_text(args.json, json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
