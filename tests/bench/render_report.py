#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Renderer figures from render_bench's Google Benchmark JSON: median frame time per mode with and
without the min-max octree, D2VR against grid DVR at equal image size, projection look-ups per
second inside the renderer, octree build times, against the issue's targets (2-core machine:
Marschner-Lobb from 128 views of 128^2 into 256^2 - isosurface <= 0.5 s, DVR <= 2 s, octree
speed-up >= 3x on the isosurface). Writes render_report.md and render_report.json.

  tests/bench/render_report.py --out out/bench                 # after `make bench`
  tests/bench/render_report.py --build build --out out/bench   # runs render_bench itself
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def medians(path: str) -> dict:
    """{(benchmark, arg): counters of the median aggregate} from a Google Benchmark JSON file."""
    with open(path) as f:
        data = json.load(f)
    out = {}
    for b in data["benchmarks"]:
        if b.get("run_type") == "aggregate" and b.get("aggregate_name") != "median":
            continue
        parts = b["name"].split("/")
        if not parts[0].startswith("BM_"):
            continue
        args = []
        for part in parts[1:]:
            m = re.match(r"(\w+):(\d+)", part)
            if m and m.group(1) not in ("iterations", "repeats", "threads"):
                args.append(int(m.group(2)))
        # One argument: the int; several (BM_D2vrDepth's depth, mode): their tuple.
        key = (parts[0], None if not args else args[0] if len(args) == 1 else tuple(args))
        if b.get("run_type") == "aggregate" or key not in out:
            out[key] = b
    return out, data.get("context", {})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "bench"))
    ap.add_argument("--json", default=None, help="render_bench JSON (default OUT/render_bench.json)")
    ap.add_argument("--build", default=None, help="run BUILD/tests/bench/render_bench first")
    ap.add_argument("--repetitions", type=int, default=7)
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    path = args.json or os.path.join(args.out, "render_bench.json")
    cmd = None
    if args.build:
        exe = os.path.join(args.build, "tests", "bench", "render_bench")
        cmd = [exe, f"--benchmark_repetitions={args.repetitions}", "--benchmark_enable_random_interleaving=true",
               "--benchmark_report_aggregates_only=true", f"--benchmark_out={path}", "--benchmark_out_format=json"]
        if subprocess.call(cmd) != 0:
            return 1
    if not os.path.exists(path):
        print(f"render_report: {path} not found; run `make bench` or pass --build", file=sys.stderr)
        return 1
    med, ctx = medians(path)

    def counter(name, arg, key):
        b = med.get((name, arg))
        return None if b is None else b.get(key)

    rows = []
    for label, name in [("D2VR isosurface (iso 0.5)", "BM_D2vrIso"), ("D2VR DVR", "BM_D2vrDvr"),
                        ("D2VR MIP", "BM_D2vrMip"), ("D2VR DRR (line integral)", "BM_D2vrDrr"),
                        ("grid 128^3 isosurface", "BM_GridIso"), ("grid 128^3 DVR", "BM_GridDvr")]:
        off, on = counter(name, 0, "frame_s"), counter(name, 1, "frame_s")
        coff, con = counter(name, 0, "cpu_s"), counter(name, 1, "cpu_s")
        rows.append({
            "scene": label, "benchmark": name,
            "frame_s_octree_off": off, "frame_s_octree_on": on,
            "speedup": (off / on) if off and on else None,
            "cpu_s_octree_off": coff, "cpu_s_octree_on": con,
            "cpu_speedup": (coff / con) if coff and con else None,
            "samples_off": counter(name, 0, "samples"), "samples_on": counter(name, 1, "samples"),
            "glookups_per_s_off": (counter(name, 0, "lookups_per_s") or 0) / 1e9 or None,
            "glookups_per_s_on": (counter(name, 1, "lookups_per_s") or 0) / 1e9 or None,
        })
    setup = med.get(("BM_SceneSetup", None), {})
    build_d2vr = med.get(("BM_OctreeBuildD2vr", 0), {})
    build_grid = med.get(("BM_OctreeBuildGrid", 0), {})
    iso = rows[0]
    dvr = rows[1]
    targets = {
        "iso_frame_s": {"target": "<= 0.5", "octree_off": iso["frame_s_octree_off"], "octree_on": iso["frame_s_octree_on"]},
        "dvr_frame_s": {"target": "<= 2.0", "octree_off": dvr["frame_s_octree_off"], "octree_on": dvr["frame_s_octree_on"]},
        "iso_octree_speedup": {"target": ">= 3", "measured": iso["speedup"], "measured_cpu": iso["cpu_speedup"]},
    }
    depth_rows = []
    for d in range(1, 10):
        by_mode = [med.get(("BM_D2vrDepth", (d, m))) for m in range(3)]  # iso, DVR, MIP
        if by_mode[0]:
            depth_rows.append({"depth": d, "build_s": by_mode[0].get("build_s"),
                               **{f"{k}_s": (b or {}).get("frame_s") for k, b in zip(("iso", "dvr", "mip"), by_mode)},
                               "iso_samples": by_mode[0].get("samples")})
    summary = {"rows": rows, "targets": targets, "frames_by_depth": depth_rows, "scan_s": setup.get("scan_s"),
               "grid_fbp_s": setup.get("grid_fbp_s"), "octree_depth": setup.get("octree_depth"),
               "octree_build_d2vr_s": (build_d2vr.get("real_time") or 0) / 1e3 or None,
               "octree_build_grid_s": (build_grid.get("real_time") or 0) / 1e3 or None,
               "context": {k: ctx.get(k) for k in ("date", "host_name", "num_cpus", "mhz_per_cpu", "load_avg")},
               "command": " ".join(cmd) if cmd else f"render_bench JSON {path}"}
    with open(os.path.join(args.out, "render_report.json"), "w") as f:
        json.dump(summary, f, indent=2)

    def half(x):
        return None if x is None else 0.5 * x

    def fmt(x, spec=".3f"):
        return "-" if x is None else format(x, spec)

    load = ctx.get("load_avg")
    lines = ["# Renderer figures", "",
             "Marschner-Lobb (f_M = 6, alpha = 0.25) scanned with 128 views of 128 x 128, rendered into 256 x 256",
             "(perspective, the cylinder framed), step = half a detector pixel. Medians of the benchmark",
             f"repetitions (randomly interleaved); machine: {ctx.get('num_cpus')} CPUs, load average at the end {load}.",
             "Wall time swings with other users of the machine; CPU time (all threads) much less, and CPU / 2 is",
             "the wall time of an idle 2-core machine. The octree is per-field data built once (time below) and",
             "reused by every frame; frame times exclude it.", "",
             "| scene | wall off (s) | wall on (s) | speed-up | CPU off (s) | CPU on (s) | CPU speed-up | samples off | samples on | G look-ups/s (off / on, wall) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {fmt(r['frame_s_octree_off'])} | {fmt(r['frame_s_octree_on'])} | "
                     f"{fmt(r['speedup'], '.2f')} | {fmt(r['cpu_s_octree_off'])} | {fmt(r['cpu_s_octree_on'])} | "
                     f"{fmt(r['cpu_speedup'], '.2f')} | {fmt(r['samples_off'], '.0f')} | {fmt(r['samples_on'], '.0f')} | "
                     f"{fmt(r['glookups_per_s_off'], '.2f')} / {fmt(r['glookups_per_s_on'], '.2f')} |")
    if depth_rows:
        lines += ["", "Frames with the octree against its depth (leaves of 2^-depth of the box; 7 = one detector pixel, "
                  "the automatic depth; 8 = what RenderContext deepens to once renders reuse the field), wall seconds:",
                  "", "| depth | build (s, once) | iso | DVR | MIP | iso samples |", "|---|---|---|---|---|---|"]
        for r in depth_rows:
            lines.append(f"| {r['depth']} | {fmt(r['build_s'])} | {fmt(r['iso_s'])} | {fmt(r['dvr_s'])} | "
                         f"{fmt(r['mip_s'])} | {fmt(r['iso_samples'], '.0f')} |")
    lines += ["",
              f"Octree build (depth {fmt(summary['octree_depth'], '.0f')}, D2VR, once per field): "
              f"{fmt(summary['octree_build_d2vr_s'])} s; grid octree: {fmt(summary['octree_build_grid_s'])} s. "
              f"Scan (quadrature): {fmt(summary['scan_s'], '.1f')} s; grid FBP 128^3: {fmt(summary['grid_fbp_s'], '.2f')} s.",
              "", "Targets (issue 3), wall (CPU / 2 in brackets): isosurface <= 0.5 s: off "
              f"{fmt(iso['frame_s_octree_off'])} ({fmt(half(iso['cpu_s_octree_off']))}) s, on "
              f"{fmt(iso['frame_s_octree_on'])} ({fmt(half(iso['cpu_s_octree_on']))}) s; DVR <= 2 s: off "
              f"{fmt(dvr['frame_s_octree_off'])} ({fmt(half(dvr['cpu_s_octree_off']))}) s, on "
              f"{fmt(dvr['frame_s_octree_on'])} ({fmt(half(dvr['cpu_s_octree_on']))}) s; octree speed-up on the "
              f"isosurface >= 3x: {fmt(iso['speedup'], '.2f')}x wall, {fmt(iso['cpu_speedup'], '.2f')}x CPU.", "",
              f"Command: `{summary['command']}`", ""]
    with open(os.path.join(args.out, "render_report.md"), "w") as f:
        f.write("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
