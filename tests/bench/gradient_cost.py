#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Frame time by gradient method: finite differences of f (the default) against spectral dQ/du.

Marschner-Lobb from 128 views of 128^2, 256^2 perspective image, default step, octree auto;
shaded iso, unshaded DVR and shaded DVR (a gradient at every sample), median of 3 frames after
a warm-up frame. The image-quality side of the choice is in `make report` (iso image error).

  PYTHONPATH=build/python /usr/bin/python3 tests/bench/gradient_cost.py
"""
from __future__ import annotations

import math
import statistics
import sys
import time

import d2vr


def main() -> int:
    ml = d2vr.MarschnerLobb()
    s = d2vr.scan(ml, d2vr.uniform_geometry(128, 128, 128, 1.1, -1.1, 1.1), 128, 128)
    cam = d2vr.Camera.frame_box([-1] * 3, [1] * 3, math.radians(35), math.radians(25), 256, 256, "perspective",
                                50.0, 1.05)
    fields = {g: d2vr.ProjectionField(s, gradient=g) for g in ("finite-difference", "spectral")}
    print(f"{'scene':14s} {'finite-difference':>18s} {'spectral':>10s}")
    for mode, shade in (("iso", True), ("dvr", False), ("dvr", True)):
        times = {}
        for g, f in fields.items():
            st = d2vr.RenderSettings(mode=mode, step_mm=0.0, culling="auto")
            st.iso_value = 0.5
            st.transfer = d2vr.TransferFunction(0.0, 1.0, 8.0)
            if mode == "dvr":
                st.dvr_shade = shade
            d2vr.render(f, cam, st)  # warm-up: derivative projections, octree
            ts = []
            for _ in range(3):
                t = time.perf_counter()
                d2vr.render(f, cam, st)
                ts.append(time.perf_counter() - t)
            times[g] = statistics.median(ts)
        name = f"{mode} {'shaded' if shade else 'unshaded'}"
        print(f"{name:14s} {times['finite-difference']:17.3f}s {times['spectral']:9.3f}s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
