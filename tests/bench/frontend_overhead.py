#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Is there hidden work between a caller and the renderer? (issue 15: "the same frame times through
the Blender engine and samples/render.py").

Renders render_bench's scene (Marschner-Lobb, 128 views of 128^2, 256^2 iso image, octree on)
through the Python binding and compares each call's wall time with the stages the renderer itself
timed (RenderStats): the difference is what the binding adds. Then runs samples/render.py on the
same scan and the same frame size in a subprocess (its own camera framing) and splits its wall
time into interpreter start and imports, scan, field build, the render call and the rest.

Run: PYTHONPATH=build/python python3 tests/bench/frontend_overhead.py [--repeats 3]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import d2vr

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def bench_scene():
    """render_bench's scan and camera (scaling_report.py holds them for every bench script)."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import scaling_report

    t0 = time.perf_counter()
    pset = d2vr.scan(d2vr.MarschnerLobb(), scaling_report.geometry(d2vr, 128, 128), 128, 128)
    scan_s = time.perf_counter() - t0
    return pset, scaling_report.camera(d2vr, 256), scan_s


def stage_sum(stats) -> float:
    return sum(s["seconds"] for s in stats["stages"].values() if not s["skipped"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    pset, cam, scan_s = bench_scene()
    settings = d2vr.RenderSettings(mode="iso", culling="on")
    settings.iso_value = 0.5
    first, steady = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        field = d2vr.ProjectionField(pset, interpolation="linear")
        field_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        _, st = d2vr.render(field, cam, settings)
        call_s = time.perf_counter() - t1
        first.append((field_s, call_s, stage_sum(st), st["stages"]["octree build"]["seconds"],
                      st["stages"]["render"]["seconds"]))
        t2 = time.perf_counter()
        _, st2 = d2vr.render(field, cam, settings)
        steady.append((time.perf_counter() - t2, stage_sum(st2), st2["stages"]["render"]["seconds"]))
        samples = st2["samples"]
    med = lambda rows, k: statistics.median(r[k] for r in rows)
    print(f"load {os.getloadavg()[0]:.1f}; scan {scan_s:.2f} s (not part of any first image)")
    print("binding, first image: field %.3f s, render call %.3f s (its stages %.3f s: octree %.3f, render %.3f)"
          % tuple(med(first, k) for k in range(5)))
    print("binding, next frame:  render call %.3f s (its stages %.3f s, render %.3f)" % tuple(med(steady, k) for k in range(3)),
          f"{samples} samples (render_bench's BM_D2vrIso/octree:1 counter 'samples' should match)")
    print("binding overhead per call: first %.1f ms, next %.1f ms"
          % (1e3 * (med(first, 1) - med(first, 2)), 1e3 * (med(steady, 0) - med(steady, 1))))

    # samples/render.py: its own framing (the phantom's box, azimuth 35, elevation 25), same size.
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            js = os.path.join(tmp, "stats.json")
            cmd = [sys.executable, os.path.join(ROOT, "samples", "render.py"), "--phantom", "ml", "--views", "128",
                   "--detector", "128", "--mode", "iso", "--size", "256", "--culling", "on", "--quiet",
                   "--out", os.path.join(tmp, "ml.png"), "--stats-json", js]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True)
            proc_s = time.perf_counter() - t0
            d = json.load(open(js))
            rows.append((proc_s, d["total_wall_seconds"], d["wall_seconds"], stage_sum(d),
                         d["stages"]["octree build"]["seconds"], d["stages"]["render"]["seconds"]))
    print("samples/render.py: process %.2f s, run() %.2f s, render call %.3f s (its stages %.3f s: octree %.3f, "
          "render %.3f)" % tuple(med(rows, k) for k in range(6)))
    print("  outside run() (interpreter, imports): %.2f s; in run() besides the render call (scan, field, "
          "value range, PNG): %.2f s" % (med(rows, 0) - med(rows, 1), med(rows, 1) - med(rows, 2)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
