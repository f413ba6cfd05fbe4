#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Peak memory and frame time of one DVR frame of a synthetic parallel-beam scan (issue 14):
  single   d2vr.scan of the whole set, one ProjectionField, d2vr.render
  slabs    d2vr.distributed.render in this process, N z-slabs (each scans its own rows, builds its
           field, renders its segment; one slab's field alive at a time)
  cluster  the same tasks on a Dask LocalCluster of W worker processes (loopback)
Each runs in a fresh child process; peak RSS is the child's ru_maxrss (cluster: the client's and
each worker's). Frame time covers making the rows (the scan), filtering and rendering.
--budget-mb sets D2VR_MEMORY_LIMIT in the children: the single field is then refused up front
(ResourceError) while the slabs fit. Example (PYTHONPATH=build/python):
  tests/bench/slab_bench.py --views 180 --detector 384 --size 96 --slabs 4 --workers 2 --budget-mb 200
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np


BLOBS = [((0.2, 0.0, 0.1), 0.3, 1.0), ((-0.3, 0.2, -0.4), 0.25, 0.8)]


def phantom():
    import functools

    import d2vr.distributed as dd
    return functools.partial(dd.gaussian_phantom, BLOBS, (-1, -1, -1), (1, 1, 1))


def scene(a):
    import d2vr
    g = d2vr.uniform_geometry(a.views, a.detector, a.detector, 1.0, -1.0, 1.0)
    lo, hi = [-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]
    cam = d2vr.Camera.frame_box(lo, hi, 0.7, 0.4, a.size, a.size, "perspective")
    s = d2vr.RenderSettings(mode="dvr", early_termination=1.0, transfer=d2vr.TransferFunction(0.0, 1.2, 6.0),
                            step_mm=1.0 / a.detector)
    return g, cam, s


def max_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def child(a):
    import d2vr
    import d2vr.distributed as dd
    g, cam, s = scene(a)
    out = {"config": a.child}
    t0 = time.perf_counter()
    if a.child == "single":
        try:
            pset = d2vr.scan(phantom()(), g, a.detector, a.detector)
            t1 = time.perf_counter()
            field = d2vr.ProjectionField(pset)
            t2 = time.perf_counter()
            rgba, _ = d2vr.render(field, cam, s)
            t3 = time.perf_counter()
            out.update(scan_s=t1 - t0, field_s=t2 - t1, render_s=t3 - t2)
        except d2vr.ResourceError as e:
            out["refused"] = str(e).splitlines()[0][:300]
            rgba = None
    else:
        src = dd.PhantomSource(phantom(), g, a.detector, a.detector)
        if a.child == "slabs":
            rgba, _ = dd.render(src, cam, s, slabs=a.slabs)
        else:
            import distributed
            cluster = distributed.LocalCluster(n_workers=a.workers, threads_per_worker=max(1, (os.cpu_count() or 2) // a.workers),
                                               processes=True, host="127.0.0.1", dashboard_address=None, silence_logs=40)
            client = distributed.Client(cluster)
            t0 = time.perf_counter()  # the cluster's start-up is not the frame's
            rgba, _ = dd.render(src, cam, s, client=client, slabs=a.slabs)
            out["worker_peak_rss_mb"] = sorted(v / 1024.0 for v in client.run(
                lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss).values())
            client.close()
            cluster.close()
    out["frame_s"] = time.perf_counter() - t0
    out["peak_rss_mb"] = max_rss_mb()
    if rgba is not None:
        np.save(a.image, rgba)
    print(json.dumps(out))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--views", type=int, default=180)
    ap.add_argument("--detector", type=int, default=384, help="rows = columns")
    ap.add_argument("--size", type=int, default=96, help="image side (pixels)")
    ap.add_argument("--slabs", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--budget-mb", type=float, default=0.0, help="D2VR_MEMORY_LIMIT for the children (0: none)")
    ap.add_argument("--configs", default="single,slabs,cluster")
    ap.add_argument("--out", default="out/bench/slab_bench.json")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--image", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        return child(a)
    env = dict(os.environ)
    if a.budget_mb > 0:
        env["D2VR_MEMORY_LIMIT"] = str(int(a.budget_mb * 1024 * 1024))
    set_mb = a.views * a.detector * a.detector * 4 / 2 ** 20
    results, images = [], {}
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    for cfg in a.configs.split(","):
        img = os.path.abspath(a.out) + f".{cfg}.npy"
        argv = [sys.executable, __file__, "--child", cfg, "--image", img] + [
            f"--{k}={getattr(a, k)}" for k in ("views", "detector", "size", "slabs", "workers")]
        r = subprocess.run(argv, env=env, capture_output=True, text=True, check=False)
        if r.returncode != 0:
            print(r.stderr, file=sys.stderr)
            return r.returncode
        res = json.loads(r.stdout.strip().splitlines()[-1])
        results.append(res)
        if os.path.exists(img) and "refused" not in res:
            images[cfg] = np.load(img)
            os.remove(img)
        print(json.dumps(res), flush=True)
    ref = images.get("single")
    for res in results:
        if ref is not None and res["config"] in images and res["config"] != "single":
            res["max_abs_delta_vs_single"] = float(np.max(np.abs(images[res["config"]] - ref)))
    summary = {"views": a.views, "detector": a.detector, "set_mb": set_mb, "image": a.size, "slabs": a.slabs,
               "workers": a.workers, "budget_mb": a.budget_mb, "results": results}
    from d2vr import render_cli

    render_cli.write_text(a.out, json.dumps(summary, indent=2))  # complete or not at all
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
