#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""An orbit through one field's RenderContext: what the octree policy costs and saves over a
sequence of frames (the first frame builds, later ones reuse, deepen past the automatic depth or
tighten: render_context.hpp).

render_bench's scene (scaling_report.py's scan, camera and settings): Marschner-Lobb from 128
views of 128^2, 256^2 image, the camera orbiting the box [-0.82, 0.82]^3 by 360 / frames degrees
a frame. Per mode, two fields render the same orbit, frame by frame alternately (so both see the
same machine load): one with the automatic depth (the policy) and one held at the automatic
depth (octree_depth fixed: the policy before deeper trees; it still tightens after
RenderContext's kTightenAfter reuses). Prints the total seconds of each (octree stages
included), their ratio, and the frames at which the policy built, deepened or tightened.

  PYTHONPATH=build/python /usr/bin/python3 tests/bench/orbit_bench.py [--frames 60] [--modes iso,dvr,mip]
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import d2vr

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scaling_report  # noqa: E402  (render_bench's scene for every bench script)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--modes", default="iso,dvr,mip")
    args = ap.parse_args(argv)
    pset = d2vr.scan(d2vr.MarschnerLobb(), scaling_report.geometry(d2vr, 128, 128), 128, 128)
    print(f"{'mode':5s} {'policy s':>9s} {'fixed s':>8s} {'ratio':>6s}  policy's octree stages (frame: note)")
    for mode in args.modes.split(","):
        policy, fixed = d2vr.ProjectionField(pset), d2vr.ProjectionField(pset)
        automatic = d2vr.MinMaxOctree.automatic_depth(policy)
        totals = {"policy": 0.0, "fixed": 0.0}
        events = []
        for k in range(args.frames):
            cam = scaling_report.camera(d2vr, 256, 0.6 + 2 * math.pi * k / args.frames)
            for name, field in (("policy", policy), ("fixed", fixed)):
                s = scaling_report.settings_for(d2vr, mode)
                if name == "fixed":
                    s.octree_depth = automatic
                t = time.perf_counter()
                _, st = d2vr.render(field, cam, s)
                totals[name] += time.perf_counter() - t
                stage = st["stages"]["octree build"]
                if name == "policy" and not stage["skipped"]:
                    events.append(f"{k}: {stage['note'].split(',')[0]} ({stage['seconds']:.2f} s)")
        ratio = totals["policy"] / totals["fixed"]
        print(f"{mode:5s} {totals['policy']:9.2f} {totals['fixed']:8.2f} {ratio:6.2f}  " + "; ".join(events), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
