#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Before/after timings of Google Benchmark binaries on a shared machine: N rounds, each round
running every binary once (order alternating between rounds, so a load change hits both alike),
then medians per benchmark of real time and of the benchmark's `cpu_s` counter (process CPU
seconds, where the benchmark reports it), with each binary's ratio to the first. Prints the
median 1-minute load average seen during the runs.

--paired (two binaries, two or more cores): each round runs both at the same time, each pinned
to one core (so one thread each), the cores swapped between rounds: drift in the machine's load
then falls on both at once, which interleaving alone does not give (here single interleaved
figures swung by 15 %, paired ones by 2-5 %). Compare the cpu_s ratios: one core each.

  tests/bench/ab_bench.py --bins before=/old/build/tests/bench/render_bench \\
      after=build/tests/bench/render_bench --filter 'BM_D2vr(Iso|Dvr|Mip)/octree:1' --rounds 5
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bins", nargs="+", required=True, help="label=path, the first is the baseline")
    ap.add_argument("--filter", required=True, help="--benchmark_filter")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--extra", default="", help="more benchmark flags, e.g. --extra=--benchmark_min_time=0.3")
    ap.add_argument("--paired", action="store_true", help="run two binaries at once, one core each (see above)")
    args = ap.parse_args(argv)
    bins = [b.split("=", 1) for b in args.bins]
    if args.paired and (len(bins) != 2 or len(os.sched_getaffinity(0)) < 2):
        ap.error("--paired needs exactly two binaries and two cores")
    res: dict[tuple[str, str], dict[str, list[float]]] = {}
    order_of: list[str] = []
    loads = []

    def record(label, out):
        for b in json.loads(out)["benchmarks"]:
            if b.get("run_type") != "iteration":
                continue
            if b["name"] not in order_of:
                order_of.append(b["name"])
            d = res.setdefault((label, b["name"]), {"real": [], "cpu_s": []})
            d["real"].append(b["real_time"])
            if "cpu_s" in b:
                d["cpu_s"].append(b["cpu_s"])

    def command(path):
        return [path, f"--benchmark_filter={args.filter}", "--benchmark_format=json"] + args.extra.split()

    cores = sorted(os.sched_getaffinity(0))[:2]
    for r in range(args.rounds):
        runs = bins if r % 2 == 0 else bins[::-1]
        if args.paired:
            loads.append(os.getloadavg()[0])
            procs = []
            for (label, path), core in zip(runs, cores):
                cmd = ["taskset", "-c", str(core)] + command(path)
                procs.append((label, subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)))
            for label, p in procs:
                out, _ = p.communicate()
                if p.returncode:
                    raise SystemExit(f"{label} exited with {p.returncode}")
                record(label, out)
            continue
        for label, path in runs:
            loads.append(os.getloadavg()[0])
            record(label, subprocess.run(command(path), capture_output=True, text=True, check=True).stdout)
    print(f"rounds {args.rounds}; load average (1 min) during the runs: median {statistics.median(loads):.2f} "
          f"[{min(loads):.2f}, {max(loads):.2f}]")
    base = bins[0][0]
    for name in order_of:
        cells = [name]
        b0 = res.get((base, name))
        for label, _ in bins:
            d = res.get((label, name))
            if not d:
                continue
            rt = statistics.median(d["real"])
            cell = f"{label}: real {rt:.2f}"
            if d["cpu_s"]:
                cell += f" cpu_s {statistics.median(d['cpu_s']):.4g}"
            if label != base and b0:
                cell += f" (x{rt / statistics.median(b0['real']):.3f} real"
                if d["cpu_s"] and b0["cpu_s"]:
                    cell += f", x{statistics.median(d['cpu_s']) / statistics.median(b0['cpu_s']):.3f} cpu"
                cell += ")"
            cells.append(cell)
        print(" | ".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
