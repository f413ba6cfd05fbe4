#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Issue 15's figures for two builds in one run: the first isosurface image (field build, octree
build at the automatic depth, one frame, in a fresh process as a user gets it) and the iso / DVR /
MIP frames of render_bench's scene (ML from 128 views of 128^2, 256^2 image, octree on), through
each build's Python module, all threads.

Each round runs every build once, in a child process, the order alternating between rounds, so a
change in the machine's load falls on both; the table gives medians over the rounds and each
build's ratio to the first. The scan is made once (by the last build named) and cached under
build/bench_cache, since an analytic scan takes about 10 s here.

  PYTHONPATH=build/python /usr/bin/python3 tests/bench/before_after.py \\
      --builds start=/path/to/old/build/python now=build/python --rounds 5
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = os.path.dirname(os.path.abspath(__file__))

MODES = ("iso", "dvr", "mip")
FRAMES_PER_MODE = 3

# The child: only APIs both ends of issue 15 have (ProjectionSet(data, geometry), ProjectionField,
# MinMaxOctree.build(field, 0), render(..., octree=)), and render_bench's scene as scaling_report.py
# defines it. Timed with perf_counter around each call.
CHILD = r"""
import json, sys, time
import numpy as np
import d2vr
sys.path.insert(0, sys.argv[1])
import scaling_report as sr
z = np.load(sys.argv[2])
pset = d2vr.ProjectionSet(np.ascontiguousarray(z["data"]), sr.geometry(d2vr, 128, 128))
cam = sr.camera(d2vr, 256)
out = {}
images = {}
t0 = time.perf_counter()
field = d2vr.ProjectionField(pset, interpolation="linear")
t1 = time.perf_counter()
tree = d2vr.MinMaxOctree.build(field, 0)
t2 = time.perf_counter()
d2vr.render(field, cam, sr.settings_for(d2vr, "iso"), octree=tree)
t3 = time.perf_counter()
out["field_s"], out["octree_s"], out["first_frame_s"] = t1 - t0, t2 - t1, t3 - t2
out["first_image_s"] = t3 - t0
out["depth"] = tree.depth
for mode in %(modes)r:
    s = sr.settings_for(d2vr, mode)
    ts = []
    for _ in range(%(frames)d):
        a = time.perf_counter()
        img, st = d2vr.render(field, cam, s, octree=tree)
        ts.append(time.perf_counter() - a)
    out[mode + "_s"] = sorted(ts)[len(ts) // 2]
    out[mode + "_samples"] = st["samples"]
    images[mode] = np.asarray(img)
if len(sys.argv) > 3:
    np.savez(sys.argv[3], **images)
print("RESULT " + json.dumps(out))
""" % {"modes": MODES, "frames": FRAMES_PER_MODE}

KEYS = ["first_image_s", "field_s", "octree_s", "first_frame_s"] + [m + "_s" for m in MODES]


def make_scan(pythonpath: str, cache: Path) -> None:
    if cache.exists():
        return
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_suffix(".tmp.npz")
    code = (
        "import sys, numpy as np, d2vr\n"
        "sys.path.insert(0, sys.argv[1])\n"
        "import scaling_report as sr\n"
        "p = d2vr.scan(d2vr.MarschnerLobb(), sr.geometry(d2vr, 128, 128), 128, 128)\n"
        "np.savez(sys.argv[2], data=np.asarray(p.data, dtype=np.float32))\n"
    )
    subprocess.run([sys.executable, "-c", code, HERE, str(tmp)], check=True, env=env_for(pythonpath))
    os.replace(tmp, cache)


def env_for(pythonpath: str) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = pythonpath
    return env


def run_child(pythonpath: str, cache: Path, images: Path | None = None) -> dict:
    cmd = [sys.executable, "-c", CHILD, HERE, str(cache)] + ([str(images)] if images else [])
    p = subprocess.run(cmd, capture_output=True, text=True, env=env_for(pythonpath))
    if p.returncode:
        raise SystemExit(f"child for {pythonpath} failed:\n{p.stderr}")
    line = next(l for l in p.stdout.splitlines() if l.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def image_path(cache: Path, label: str) -> Path:
    return cache.parent / f"before_after_{label}.npz"


def compare_images(cache: Path, labels: list[str]) -> None:
    """Each build's last frame per mode against the first build's: whether the images changed."""
    import numpy as np

    base = np.load(image_path(cache, labels[0]))
    for label in labels[1:]:
        other = np.load(image_path(cache, label))
        for mode in MODES:
            d = np.abs(base[mode].astype(np.float64) - other[mode])
            px = int((np.nan_to_num(d, nan=1.0).max(axis=-1) > 0).sum())
            print(f"images {label} against {labels[0]}, {mode}: " + (
                "bit-identical" if px == 0 else
                f"{px} pixels differ, max {np.nanmax(d):.3g}, RMS {np.sqrt(np.nanmean(d ** 2)):.3g}"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--builds", nargs="+", required=True, help="label=python-dir, the first is the baseline")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--cache", default="build/bench_cache/ml_128x128x128.npz")
    ap.add_argument("--json", help="write the medians here")
    args = ap.parse_args(argv)
    builds = [b.split("=", 1) for b in args.builds]
    cache = Path(args.cache)
    make_scan(builds[-1][1], cache)
    res = {label: [] for label, _ in builds}
    loads = []
    for r in range(args.rounds):
        for label, path in (builds if r % 2 == 0 else builds[::-1]):
            loads.append(os.getloadavg()[0])
            first = not res[label]  # the images of each build's first run
            res[label].append(run_child(path, cache, image_path(cache, label) if first else None))
            print(f"round {r + 1}/{args.rounds} {label}: "
                  + ", ".join(f"{k} {res[label][-1][k]:.3f}" for k in KEYS), flush=True)
    print(f"rounds {args.rounds}; load average (1 min): median {statistics.median(loads):.2f} "
          f"[{min(loads):.2f}, {max(loads):.2f}]")
    med = {label: {k: statistics.median(x[k] for x in runs) for k in KEYS} for label, runs in res.items()}
    base = builds[0][0]
    print("| seconds (median) | " + " | ".join(label for label, _ in builds) + " | "
          + " | ".join(f"{label} / {base}" for label, _ in builds[1:]) + " |")
    print("|---" * (1 + 2 * len(builds) - 1) + "|")
    for k in KEYS:
        cells = [f"{med[label][k]:.3f}" for label, _ in builds]
        cells += [f"{med[label][k] / med[base][k]:.2f}" for label, _ in builds[1:]]
        print(f"| {k} | " + " | ".join(cells) + " |")
    for label, runs in res.items():
        print(f"{label}: depth {runs[0]['depth']}, samples "
              + ", ".join(f"{m} {runs[0][m + '_samples']}" for m in MODES))
    compare_images(cache, [label for label, _ in builds])
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"loads": loads, "medians": med, "runs": res}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
