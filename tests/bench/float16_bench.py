#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""storage="float16" against float32: memory, image error, speed (docs/memory_model.md).

Shepp-Logan (modified) scanned with V views of N x N pixels over [-1.1, 1.1] mm. Per kernel:
the bytes each field holds (and the model's prediction), the RMS error at random points inside
the phantom against its analytic value for float32 and float16 (the FBP error) and the RMS and
largest |f16 - f32| (the storage error); then the process CPU time (all threads) of 400k point
look-ups and of a 256^2 iso and DVR frame (octree auto), medians of 5 runs, float32 and float16
interleaved, and how far the images differ.

  PYTHONPATH=build/python /usr/bin/python3 tests/bench/float16_bench.py [--views 256 --detector 256]
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import numpy as np

import d2vr
from d2vr import render_cli


def cpu_time(fn):
    # Process CPU seconds (all threads): on a shared machine the wall time swings with other
    # people's load, the CPU time much less.
    t = time.process_time()
    fn()
    return time.process_time() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--views", type=int, default=256)
    ap.add_argument("--detector", type=int, default=256)
    ap.add_argument("--points", type=int, default=20000, help="random points for the error")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--kernels", default="linear,catmull-rom")
    ap.add_argument("--no-frames", action="store_true")
    args = ap.parse_args(argv)

    phantom, pset = render_cli.phantom_set("shepp-logan", args.views, args.detector)
    rng = np.random.default_rng(1)
    # Inside the phantom's head ellipse (semi-axes 0.69, 0.92, 0.81), where the reference is known.
    p = rng.uniform(-1.0, 1.0, (4 * args.points, 3)) * np.array([0.69, 0.92, 0.81])
    p = p[np.sum(p ** 2 / np.array([0.69, 0.92, 0.81]) ** 2, axis=1) < 0.95][: args.points].astype(np.float32)
    ref = phantom.values(p)
    print(f"Shepp-Logan (modified), {args.views} views of {args.detector}^2, {len(p)} points inside the head")
    print(f"{'kernel':12s} {'storage':8s} {'MiB held':>9s} {'model':>9s} {'RMS vs analytic':>16s} "
          f"{'RMS f16-f32':>12s} {'max |f16-f32|':>14s}")
    fields = {}
    for kernel in args.kernels.split(","):
        vals = {}
        for storage in ("float32", "float16"):
            f = d2vr.ProjectionField(pset, interpolation=kernel, storage=storage)
            fields[kernel, storage] = f
            est = d2vr.ProjectionField.estimate_bytes(pset, interpolation=kernel, storage=storage)
            v = f.values(p)
            vals[storage] = v
            rms = float(np.sqrt(np.nanmean((v - ref) ** 2)))
            extra = ""
            if storage == "float16":
                d = vals["float16"].astype(np.float64) - vals["float32"]
                extra = f"{np.sqrt(np.nanmean(d ** 2)):12.3g} {np.nanmax(np.abs(d)):14.3g}"
            print(f"{kernel:12s} {storage:8s} {f.memory_bytes / 2**20:9.2f} {est['held'] / 2**20:9.2f} "
                  f"{rms:16.5f} {extra}")

    print(f"\nprocess CPU seconds, medians of {args.reps} (float32, float16 interleaved): compare ratios")
    q = rng.uniform(-0.6, 0.6, (400000, 3)).astype(np.float32)
    cam = d2vr.Camera.frame_box([-1] * 3, [1] * 3, math.radians(35), math.radians(25), 256, 256, "perspective",
                                50.0, 1.05)
    for kernel in args.kernels.split(","):
        rows = {}
        for storage in ("float32", "float16"):
            fields[kernel, storage].values(q[:1000])  # warm
        # Interleave: a rep of each storage in turn.
        ts = {s: [] for s in ("float32", "float16")}
        for _ in range(args.reps):
            for s in ts:
                ts[s].append(cpu_time(lambda: fields[kernel, s].values(q)))
        rows["400k look-ups"] = {s: statistics.median(v) for s, v in ts.items()}
        if not args.no_frames:
            vmin, vmax = render_cli.value_range(fields[kernel, "float32"])
            for mode in ("iso", "dvr"):
                settings = d2vr.RenderSettings(mode=mode)
                if mode == "iso":
                    settings.iso_value = 0.5 * (0.2 + 0.3)  # between the brain (0.2) and the ventricles' rim
                else:
                    settings.transfer = render_cli.default_transfer(vmin, vmax, render_cli.default_sigma(
                        fields[kernel, "float32"].bounds))
                for s in ts:
                    d2vr.render(fields[kernel, s], cam, settings)  # warm: builds the octree
                ts = {s: [] for s in ("float32", "float16")}
                for _ in range(args.reps):
                    for s in ts:
                        ts[s].append(cpu_time(lambda: d2vr.render(fields[kernel, s], cam, settings)))
                rows[f"{mode} frame"] = {s: statistics.median(v) for s, v in ts.items()}
                img = {s: d2vr.render(fields[kernel, s], cam, settings)[0] for s in ts}
                d = np.abs(img["float16"] - img["float32"])
                rows[f"{mode} frame"]["image max |d|"] = float(np.max(d))
                rows[f"{mode} frame"]["pixels > 1/255"] = float(np.mean(np.max(d, axis=2) > 1 / 255))
        for what, r in rows.items():
            diff = (f"   image max |f16 - f32| {r['image max |d|']:.3g}, pixels > 1/255: {100 * r['pixels > 1/255']:.2f} %"
                    if "image max |d|" in r else "")
            print(f"{kernel:12s} {what:14s} float32 {r['float32']:7.2f} cpu-s  float16 {r['float16']:7.2f} cpu-s"
                  f"  ratio {r['float16'] / r['float32']:.3f}{diff}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
