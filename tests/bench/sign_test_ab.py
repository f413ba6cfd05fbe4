#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Paired A/B of the sign tests on partial sums (README "Sign tests on partial sums"): render_bench's
scene (ML, 128 views of 128², 256² frames, depth-7 octree) rendered by two processes at the same
time, each pinned to one core, one over the tree with view-stage codes and one over the same tree
without them; the cores are swapped for a second pass. Load drift then falls on both arms alike
(on this shared machine, interleaved runs of one process swung by ±20 %). Prints, per scene, the
median frame of each arm and the median of the per-round ratios (with / without), and whether
the images are identical.

  PYTHONPATH=build/python tests/bench/sign_test_ab.py --rounds 10 --scenes iso,dvr,dvr-ramp

Scenes: iso (iso 0.5), dvr (render_bench's transfer function: transparent below 0.4, constant
from 0.6), dvr-ramp (a grey ramp: nothing but values <= 0 decidable), dvr-ramp0.3 (transparent
below 0.3, then a ramp).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def arm(with_stages: bool, rounds: int, scenes: list[str]) -> dict:
    import numpy as np

    import d2vr

    sys.path.insert(0, HERE)
    import scaling_report as sr

    pset = d2vr.scan(d2vr.MarschnerLobb(), sr.geometry(d2vr, 128, 128), 128, 128)
    field = d2vr.ProjectionField(pset, interpolation="linear")
    tree = d2vr.MinMaxOctree.build(field, 7, view_stages=with_stages)
    cam = sr.camera(d2vr, 256)
    tfs = {"dvr": sr.ml_transfer(d2vr), "dvr-ramp": d2vr.TransferFunction(0.0, 1.0, 20.0),
           "dvr-ramp0.3": d2vr.TransferFunction.from_points([(0.0, 0, 0, 0, 0), (0.3, 0, 0, 0, 0), (1.0, 1, 1, 1, 20)])}
    out = {m: {"s": []} for m in scenes}
    time.sleep(5 - time.time() % 5)  # both arms start together
    for _ in range(rounds):
        for m in scenes:
            s = sr.settings_for(d2vr, "iso" if m == "iso" else "dvr")
            if m != "iso":
                s.transfer = tfs[m]
            img, st = d2vr.render(field, cam, s, octree=tree)
            out[m]["s"].append(st["stages"]["render"]["seconds"])
            out[m]["digest"] = hashlib.sha1(np.ascontiguousarray(img).tobytes()).hexdigest()
            out[m]["lookups"] = st["projection_lookups"]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--scenes", default="iso,dvr,dvr-ramp")
    ap.add_argument("--arm", choices=["with", "without"], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    scenes = args.scenes.split(",")
    if args.arm:
        print(json.dumps(arm(args.arm == "with", args.rounds, scenes)))
        return 0
    cores = sorted(os.sched_getaffinity(0))[:2]
    if len(cores) < 2:
        ap.error("needs two cores")
    res = {"with": [], "without": []}
    for swap in (0, 1):
        procs = {}
        for k, label in enumerate(("with", "without")):
            core = cores[(k + swap) % 2]
            cmd = ["taskset", "-c", str(core), sys.executable, os.path.abspath(__file__), "--arm", label,
                   "--rounds", str(args.rounds), "--scenes", args.scenes]
            procs[label] = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        for label, p in procs.items():
            stdout, _ = p.communicate()
            if p.returncode != 0:
                raise SystemExit(f"{label} arm failed ({p.returncode})")
            res[label].append(json.loads(stdout))
    print(f"load {os.getloadavg()[0]:.2f}; one core each, {2 * args.rounds} rounds")
    for m in scenes:
        a = [x for r in res["with"] for x in r[m]["s"]]
        b = [x for r in res["without"] for x in r[m]["s"]]
        same = all(r[m]["digest"] == res["without"][0][m]["digest"] for r in res["with"] + res["without"])
        ratio = statistics.median(x / y for x, y in zip(a, b))
        lk = res["with"][0][m]["lookups"] / res["without"][0][m]["lookups"]
        print(f"{m:12s} with {statistics.median(a):.3f} s  without {statistics.median(b):.3f} s  "
              f"ratio {ratio:.3f}  look-ups {lk:.3f}  images {'identical' if same else 'DIFFER'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
