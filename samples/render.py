#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Render a phantom scan or a projection set to an image from the command line.

Examples (PYTHONPATH=build/python):
  samples/render.py --phantom ml --views 128 --detector 128 --mode iso --iso 0.5 --out out/ml_iso.png
  samples/render.py --phantom ml --field grid --grid 128 --mode dvr --out out/ml_dvr_grid.png
  samples/render.py --set ../shared/data/savu_image_test --mode mip --out out/savu_mip.png
  samples/render.py --phantom ml --mode dvr --slabs 4 --out out/ml_dvr_slabs.png     (z-slabs, here)
  samples/render.py --phantom ml --mode dvr --workers 2 --out out/ml_dvr_dask.png    (LocalCluster)
  samples/render.py --phantom ml --mode dvr --scheduler tcp://HOST:8786 --slabs 8  (a Dask cluster)
The field is D2VR (straight from the filtered projections) or a grid reconstructed from the same
projections (--field grid). Images: .png (8-bit, or --bits 16) or .exr (float, linear, alpha).
MIP and DRR values are mapped to the image's own range for PNG; EXR keeps the raw values.
Progress goes to stderr; --stats-json writes the renderer's RenderStats and the wall time.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import d2vr
from d2vr import render_cli


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--phantom", choices=["ml", "shepp-logan"], default="ml", help="scan a phantom (default ml)")
    src.add_argument("--set", metavar="PATH", help="a projection set: manifest, folder or HDF5 file")
    ap.add_argument("--views", type=int, default=128, help="phantom scan: number of views (default 128)")
    ap.add_argument("--detector", type=int, default=128, help="phantom scan: detector rows = columns (default 128)")
    ap.add_argument("--field", choices=["d2vr", "grid"], default="d2vr")
    ap.add_argument("--grid", type=int, default=128, help="--field grid: voxels per axis (default 128)")
    # Names from the C++ enum tables (README "API names").
    ap.add_argument("--interpolation", default="linear", help=", ".join(d2vr.enum_names("Interpolation")))
    ap.add_argument("--filter", default="ram-lak", help="ramp window: " + ", ".join(d2vr.enum_names("FilterWindow")))
    ap.add_argument("--mode", choices=d2vr.enum_names("RenderMode"), default="iso")
    ap.add_argument("--iso", type=float, default=None, help="iso value (default 0.5 for ml, else mid-range)")
    ap.add_argument("--window", type=float, nargs=2, metavar=("LO", "HI"), help="DVR value window (default: robust range)")
    ap.add_argument("--sigma", type=float, default=None, help="DVR peak extinction, 1/mm (default 20 / the box's smallest extent)")
    ap.add_argument("--shade", action="store_true", help="DVR: Blinn-Phong shading (evaluates gradients)")
    ap.add_argument("--flat", action="store_true", help="iso: no shading (no gradients)")
    ap.add_argument("--size", type=int, nargs="+", default=[256], metavar="N", help="image size: N or W H")
    ap.add_argument("--camera", choices=d2vr.enum_names("CameraType"), default="perspective")
    ap.add_argument("--azimuth", type=float, default=35.0, help="degrees about z from +x (default 35)")
    ap.add_argument("--elevation", type=float, default=25.0, help="degrees above the xy plane (default 25)")
    ap.add_argument("--zoom", type=float, default=1.0, help="> 1 frames a smaller part of the volume (default 1)")
    ap.add_argument("--step", type=float, default=0.0, help="ray step in mm (default half a texel)")
    ap.add_argument("--culling", choices=d2vr.enum_names("CullingPolicy"), default="auto", help="min-max octree")
    ap.add_argument("--pixel-stride", type=int, default=1, help="draft: cast every N-th pixel, refine where "
                    "neighbours differ, interpolate the rest (default 1: every pixel, exact)")
    ap.add_argument("--refine-threshold", type=float, default=1.0 / 64.0,
                    help="--pixel-stride > 1: refine blocks whose corners differ by more than this (RGBA; "
                    "< 0: never; default 1/64)")
    # Sort-last z-slabs (d2vr.distributed): in this process, on a LocalCluster, or on a scheduler.
    ap.add_argument("--slabs", type=int, default=0, help="render in N z-slabs, composited (default: 1 field; "
                    "with --workers/--scheduler: 2 per worker)")
    dask = ap.add_mutually_exclusive_group()
    dask.add_argument("--workers", type=int, default=0, help="Dask LocalCluster of N worker processes")
    dask.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address (tcp://host:8786)")
    ap.add_argument("--device", choices=d2vr.enum_names("DeviceTarget"), default=None,
                    help="render with d2vr.DeviceRenderer instead: 'cuda' on a GPU (a build with -DD2VR_CUDA=ON), "
                         "'host' its pixel kernel on the CPU; brute force (no octree), any mode of a D2VR field")
    ap.add_argument("--out", default="render.png", help="output image (.png or .exr)")
    ap.add_argument("--bits", type=int, default=None, help="PNG 8/16, EXR 16/32 (default 8 / 32)")
    ap.add_argument("--stats-json", metavar="PATH", help="write RenderStats and the wall time as JSON")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    if len(args.size) not in (1, 2) or min(args.size) < 1:
        ap.error("--size takes N or W H (positive)")
    if (args.slabs or args.workers or args.scheduler) and args.field != "d2vr":
        ap.error("--slabs, --workers and --scheduler render the d2vr field (not --field grid)")
    if args.slabs < 0 or args.workers < 0:
        ap.error("--slabs and --workers take N >= 1")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    return render_cli.run_main("render.py", lambda: run(args))


def run(args) -> int:
    out, bits = render_cli.check_render_outputs(args.out, args.bits, args.stats_json)
    if not args.zoom > 0:
        print("render.py: --zoom must be positive", file=sys.stderr)
        return 2
    t_start = time.perf_counter()
    bar = (lambda label: None) if args.quiet else render_cli.ProgressBar
    extra = {}
    slabbed = bool(args.slabs or args.workers or args.scheduler)
    if args.device and (slabbed or args.field != "d2vr"):
        print("render.py: --device renders a single D2VR field (not --field grid, --slabs, --workers or --scheduler)",
              file=sys.stderr)
        return 2
    if slabbed and args.pixel_stride != 1:
        print("render.py: --pixel-stride applies to a single-field render, not to --slabs/--workers/--scheduler "
              "(slab images are composited pixel by pixel)", file=sys.stderr)
        return 2
    source = None  # slabs: what the tasks read their rows from
    if slabbed:
        from d2vr import distributed as dd
    if args.set and slabbed:
        try:  # a parallel-beam set on disk is never loaded whole: each slab task loads its own rows
            source = dd.FileSource(args.set)
        except d2vr.Error:  # cone beam (its slabs travel as vector geometries cut from the set), or unreadable
            source = None
    if source is not None:
        k, v, _ = source.shape()
        mid = v // 2
        pset = source.make_slab(source.slab_task_input(max(0, mid - 8), min(v, mid + 8)))
        phantom = None
        extra["source"] = os.path.abspath(args.set)
    elif args.set:
        try:
            pset = render_cli.load_set(args.set)
        except RuntimeError as e:
            print(f"render.py: {e}", file=sys.stderr)
            return 2
        phantom = None
        extra["source"] = os.path.abspath(args.set)
    else:
        phantom, pset = render_cli.phantom_set(args.phantom, args.views, args.detector, progress=bar("scanning"))
        extra["source"] = f"{args.phantom} {args.views} views of {args.detector}x{args.detector}"
    if slabbed and source is None:
        # The whole field is never built: a few middle rows give the value range, the geometry the box.
        source = dd.SetSource(pset)
        mid = pset.rows // 2
        pset = d2vr.slab_subset(pset, max(0, mid - 8), min(pset.rows, mid + 8))
    field = d2vr.ProjectionField(pset, interpolation=args.interpolation, filter=args.filter)
    if args.field == "grid":
        field = d2vr.GridField.reconstruct(field, args.grid, interpolation=args.interpolation,
                                           progress=bar(f"grid {args.grid}^3 FBP"))
        extra["grid_reconstruction_seconds"] = field.reconstruction_seconds
    extra["field"] = field.name

    lo, hi = field.bounds
    if slabbed:
        domain = source.domain()
        lo, hi = list(domain.box_lo), list(domain.box_hi)
    # Frame the phantom itself (the scan's detector has a margin around it), or the field's box.
    flo, fhi = phantom.bounds if phantom is not None else (lo, hi)
    mid = [0.5 * (a + b) for a, b in zip(flo, fhi)]
    flo = [m + (a - m) / args.zoom for a, m in zip(flo, mid)]
    fhi = [m + (b - m) / args.zoom for b, m in zip(fhi, mid)]
    w, h = (args.size[0], args.size[0]) if len(args.size) == 1 else args.size
    camera = d2vr.Camera.frame_box(flo, fhi, math.radians(args.azimuth), math.radians(args.elevation), w, h,
                                   args.camera, 50.0, 1.05)
    settings = d2vr.RenderSettings(mode=args.mode, step_mm=args.step, culling=args.culling)
    settings.pixel_stride, settings.refine_threshold = args.pixel_stride, args.refine_threshold
    vmin, vmax = render_cli.value_range(field)
    if args.mode == "iso":
        settings.iso_value = args.iso if args.iso is not None else (0.5 if phantom is not None and args.phantom == "ml"
                                                                   else 0.5 * (vmin + vmax))
        settings.shade = not args.flat
    elif args.mode == "dvr":
        if args.window:
            vmin, vmax = args.window
        sigma = args.sigma if args.sigma is not None else render_cli.default_sigma((lo, hi))
        settings.transfer = render_cli.default_transfer(vmin, vmax, sigma)
        settings.dvr_shade = args.shade
    if args.device:
        return run_device(args, field, camera, settings, out, bits, t_start, extra)
    if not args.quiet and not slabbed and settings.culling != "off" and args.mode != "drr" and d2vr.MinMaxOctree.supports(field):
        print("building the min-max octree (once per field) ...", file=sys.stderr, flush=True)

    if slabbed:
        return run_slabs(args, source, camera, settings, out, bits, t_start, extra)
    t_render = time.perf_counter()
    rgba, stats = d2vr.render(field, camera, settings, progress=bar(f"render {args.mode}"))
    wall = time.perf_counter() - t_render

    _write_image(out, rgba, args.mode, bits)
    if args.stats_json:
        extra["total_wall_seconds"] = time.perf_counter() - t_start
        render_cli.write_text(args.stats_json, render_cli.stats_json(stats, wall, extra))
    if not args.quiet:
        print(f"{out}: {w}x{h} {args.mode} of {field.name} in {wall:.3f} s "
              f"({stats['samples']} samples, {stats['projection_lookups'] / max(wall, 1e-9) / 1e9:.2f} G look-ups/s)",
              file=sys.stderr)
    return 0


def run_device(args, field, camera, settings, out, bits, t_start, extra) -> int:
    """--device: the frame from d2vr.DeviceRenderer (its refusals are user errors: exit status 2)."""
    import json

    dev = d2vr.DeviceRenderer(field, args.device)
    rgba, timing = dev.render(camera, settings)
    _write_image(out, rgba, args.mode, bits)
    if args.stats_json:
        extra.update(device=args.device, total_wall_seconds=time.perf_counter() - t_start, **timing)
        render_cli.write_text(args.stats_json, json.dumps(extra, indent=2, sort_keys=True))
    if not args.quiet:
        print(f"{out}: {camera.resolution_x}x{camera.resolution_y} {args.mode} of {field.name} on {args.device} in "
              f"{timing['total_seconds']:.3f} s (kernel {timing['kernel_seconds']:.3f} s)", file=sys.stderr)
    return 0


def _write_image(out, rgba, mode, bits) -> None:
    """The image as PNG (display-mapped) or EXR (linear, as rendered)."""
    os.makedirs(os.path.dirname(out), exist_ok=True)
    exr = out.lower().endswith(".exr")
    d2vr.write_image(out, rgba if exr else render_cli.to_display(rgba, mode), bits=bits)


def run_slabs(args, source, camera, settings, out, bits, t_start, extra) -> int:
    import json

    from d2vr import distributed as dd
    client = cluster = None
    if args.workers or args.scheduler:
        try:
            import distributed
        except ImportError:
            print("render.py: --workers/--scheduler need Dask distributed (python3-distributed; make deps)",
                  file=sys.stderr)
            return 2
        if args.workers:
            cluster = distributed.LocalCluster(n_workers=args.workers,
                                               threads_per_worker=max(1, (os.cpu_count() or 2) // args.workers),
                                               host="127.0.0.1", dashboard_address=None)
            client = distributed.Client(cluster)
        else:
            client = distributed.Client(args.scheduler)
    n_workers = len(client.scheduler_info()["workers"]) if client else 1
    slabs = args.slabs or 2 * n_workers
    try:
        t_render = time.perf_counter()
        rgba, _ = dd.render(source, camera, settings, client=client, slabs=slabs, interpolation=args.interpolation)
        wall = time.perf_counter() - t_render
    finally:
        if client:
            client.close()
        if cluster:
            cluster.close()
    _write_image(out, rgba, args.mode, bits)
    where = f"{n_workers} Dask worker(s)" if client else "this process"
    if args.stats_json:
        extra.update(slabs=slabs, workers=n_workers, render_wall_seconds=wall,
                     total_wall_seconds=time.perf_counter() - t_start)
        render_cli.write_text(args.stats_json, json.dumps(extra, indent=2))
    if not args.quiet:
        print(f"{out}: {camera.resolution_x}x{camera.resolution_y} {args.mode} in {slabs} z-slabs on {where} "
              f"in {wall:.3f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
