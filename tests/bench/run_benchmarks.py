#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""`make bench`: every Google Benchmark binary (medians of repetitions, JSON per binary) and
the peer comparison with scikit-image, into one folder. The machine is noisy: read medians and
ratios measured in the same run, not single timings."""
from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


# Issue 15's frame-time targets on render_bench's scene (ML from 128 views of 128^2, 256^2 image,
# octree on): benchmark, what it times, target in seconds (wall, all threads).
ISSUE15_TARGETS = [
    ("BM_D2vrIso/octree:1/iterations:2/real_time", "iso frame", 0.10),
    ("BM_D2vrDvr/octree:1/iterations:2/real_time", "DVR frame", 0.25),
    ("BM_D2vrMip/octree:1/iterations:2/real_time", "MIP frame", 0.5),
    ("BM_FirstIsoImage/stride:1/iterations:1/real_time", "first iso image (field, octree, frame)", 0.25),
]

_UNIT_S = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}


def issue15_rows(bench: dict) -> list[tuple[str, float, float, bool]]:
    """(what, median wall seconds, target, met) for each target render_bench's JSON holds."""
    medians = {}
    for b in bench.get("benchmarks", []):
        if b.get("aggregate_name") == "median":
            medians[b["run_name"]] = b["real_time"] * _UNIT_S[b.get("time_unit", "ns")]
        elif b.get("run_type") == "iteration" and b["name"] not in medians:  # run without repetitions
            medians[b["name"]] = b["real_time"] * _UNIT_S[b.get("time_unit", "ns")]
    return [(what, medians[name], target, medians[name] <= target)
            for name, what, target in ISSUE15_TARGETS if name in medians]


def print_issue15(path: str) -> None:
    if not os.path.exists(path):
        return
    with open(path) as f:
        rows = issue15_rows(json.load(f))
    if not rows:
        return
    print(f"issue 15 targets (medians, wall; load average now {os.getloadavg()[0]:.2f}, "
          "a busy machine reads slower: compare builds in one run with tests/bench/before_after.py):")
    for what, sec, target, met in rows:
        print(f"  {what:40s} {sec:7.3f} s  target {target:.2f} s  {'met' if met else 'not met'}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--build", default=os.path.join(ROOT, "build"))
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "bench"))
    ap.add_argument("--repetitions", type=int, default=5)
    ap.add_argument("--filter", default="", help="only binaries whose name contains this")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    ok = True
    binaries = sorted(glob.glob(os.path.join(args.build, "tests", "bench", "*_bench")))
    for exe in binaries:
        name = os.path.basename(exe)
        if args.filter and args.filter not in name:
            continue
        out = os.path.join(args.out, name + ".json")
        print(f"== {name}", flush=True)
        rc = subprocess.call([exe, f"--benchmark_repetitions={args.repetitions}", "--benchmark_report_aggregates_only=true",
                              "--benchmark_display_aggregates_only=true", f"--benchmark_out={out}",
                              "--benchmark_out_format=json"])
        ok &= rc == 0
    if not args.filter or "iradon" in args.filter:
        env = dict(os.environ, PYTHONPATH=os.path.join(args.build, "python"))
        print("== compare_iradon", flush=True)
        rc = subprocess.call(["/usr/bin/python3", os.path.join(HERE, "compare_iradon.py"), "--repeat", "5",
                              "--json", os.path.join(args.out, "compare_iradon.json")], env=env)
        ok &= rc == 0
    extra = os.path.join(HERE, "render_report.py")
    if os.path.exists(extra) and (not args.filter or "render" in args.filter):
        env = dict(os.environ, PYTHONPATH=os.path.join(args.build, "python"))
        rc = subprocess.call(["/usr/bin/python3", extra, "--out", args.out], env=env)
        ok &= rc == 0
    print_issue15(os.path.join(args.out, "render_bench.json"))
    print(f"results in {args.out}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
