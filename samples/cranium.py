#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""A real CT volume, scanned virtually, rendered three ways: the seed's Fig. 1 experiment.

The volume is `Cranium.inv3` from Debian's invesalius-examples package (GPL-2; int16 HU,
(108, 256, 256) [z][y][x], voxels 0.957 x 0.957 x 1.5 mm). We turn HU into attenuation
mu = 0.0192/mm * (1 + HU/1000) (water = 0.0192/mm at ~70 keV; air -> 0), bin it (--bin), scan it
with parallel beams (trilinear line integrals), and render the same DVR view from:
  * the volume itself (ground truth: what an ideal reconstruction would show),
  * D2VR straight from the filtered projections,
  * grid DVR: FBP onto a grid of the volume's resolution, trilinear.
It writes the three images, an error image pair, and a JSON of RMS errors and times.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tarfile
import time

import numpy as np

import d2vr
from d2vr import render_cli

CRANIUM = "/usr/share/doc/invesalius-examples/examples/Cranium.inv3"
SPACING_XYZ = (0.957, 0.957, 1.5)


def load_cranium(path: str = CRANIUM) -> np.ndarray:
    """The HU volume [z][y][x] as float32."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"cranium.py: {path} not found; install Debian's invesalius-examples "
                                "(`make deps` does)")
    with tarfile.open(path) as tar:  # gzip'd tar; the volume is the member ending in matrix.dat
        member = next((m for m in tar.getmembers() if m.name.endswith("matrix.dat")), None)
        if member is None:
            raise ValueError(f"cranium.py: {path} has no matrix.dat member")
        raw = tar.extractfile(member).read()
    vol = np.frombuffer(raw, dtype="<i2")
    if vol.size != 108 * 256 * 256:
        raise ValueError(f"cranium.py: {path}: matrix.dat has {vol.size} voxels; expected 108*256*256")
    return vol.reshape(108, 256, 256).astype(np.float32)


def bin_volume(v: np.ndarray, b: int) -> np.ndarray:
    if b == 1:
        return v
    z, y, x = (s // b * b for s in v.shape)
    v = v[:z, :y, :x]
    return v.reshape(z // b, b, y // b, b, x // b, b).mean(axis=(1, 3, 5))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out")
    ap.add_argument("--bin", type=int, default=2, help="bin the volume by this factor per axis (default 2)")
    ap.add_argument("--views", type=int, default=0, help="scan views (default: pi/2 x detector width)")
    ap.add_argument("--size", type=int, default=256, help="image size")
    ap.add_argument("--quick", action="store_true", help="bin 4, 64 views, 96 px image (for tests)")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    if args.quick:
        args.bin, args.views, args.size = 4, 64, 96
    bar = (lambda label: None) if args.quiet else render_cli.ProgressBar
    os.makedirs(args.out, exist_ok=True)

    try:
        hu = load_cranium()
    except FileNotFoundError as e:
        print(e, file=sys.stderr)
        return 77  # "skipped" for ctest: the package is not installed here
    mu = np.clip(0.0192 * (1.0 + bin_volume(hu, args.bin) / 1000.0), 0.0, None).astype(np.float32)
    nz, ny, nx = mu.shape
    h = [s * args.bin for s in SPACING_XYZ]
    half = [0.5 * nx * h[0], 0.5 * ny * h[1], 0.5 * nz * h[2]]
    lo, hi = [-half[0], -half[1], -half[2]], half
    truth = d2vr.GridField(mu, lo, hi, "linear")

    # Detector: the pitch of a voxel, wide enough for the volume's diagonal (every view sees all).
    cols = int(math.ceil(math.hypot(nx, ny))) + 2
    rows = nz
    views = args.views or int(math.ceil(math.pi / 2 * cols))
    geom = d2vr.uniform_geometry(views, rows, cols, 0.5 * cols * h[0], lo[2], hi[2])
    t = time.perf_counter()
    scan = d2vr.scan_volume(truth, geom, rows, cols, voxel_step=0.5, progress=bar("scanning volume"))
    t_scan = time.perf_counter() - t

    t = time.perf_counter()
    direct = d2vr.ProjectionField(scan, interpolation="linear")
    t_filter = time.perf_counter() - t
    grid = d2vr.GridField.reconstruct(direct, (nx, ny, nz), lo=lo, hi=hi, progress=bar("grid FBP"))

    # Bone window of the attenuation (HU ~ 250 .. 1500).
    vmin, vmax = 0.0192 * 1.25, 0.0192 * 2.5
    settings = d2vr.RenderSettings(mode="dvr", step_mm=0.5 * min(h))
    settings.transfer = render_cli.default_transfer(vmin, vmax, 1.0, threshold=0.15)
    settings.dvr_shade = True  # gradients from each field: projections, central differences, volume
    cam = d2vr.Camera.frame_box(lo, hi, math.radians(-60), math.radians(15), args.size, args.size, "perspective", 50.0, 1.05)
    images, times = {}, {}
    for name, field in (("truth", truth), ("d2vr", direct), ("grid", grid)):
        t = time.perf_counter()
        rgba, stats = d2vr.render(field, cam, settings, progress=bar(f"render {name}"))
        times[name] = time.perf_counter() - t
        images[name] = rgba
        d2vr.write_image(os.path.join(args.out, f"cranium_{name}.png"), render_cli.to_display(rgba, "dvr"), bits=8)

    def rms(a, b):
        return float(np.sqrt(np.mean((a[..., :3] - b[..., :3]) ** 2)))

    for name in ("d2vr", "grid"):
        diff = np.abs(images[name] - images["truth"])
        diff[..., 3] = 1.0
        d2vr.write_image(os.path.join(args.out, f"cranium_{name}_error.png"),
                         np.clip(diff * 4.0, 0, 1).astype(np.float32), bits=8)
    # Data error inside the reconstruction region, at seeded random points.
    pts = d2vr.random_points("box", n=50000, seed=5, lo=[0.7 * x for x in lo], hi=[0.7 * x for x in hi])
    ref = truth.values(pts)
    data_rms = {name: float(np.sqrt(np.nanmean((f.values(pts) - ref) ** 2))) for name, f in (("d2vr", direct), ("grid", grid))}
    result = {
        "volume": CRANIUM, "bin": args.bin, "volume_shape_zyx": list(mu.shape), "voxel_mm": h,
        "views": views, "detector": [rows, cols],
        "seconds": {"scan": t_scan, "filter": t_filter, "grid_reconstruction": grid.reconstruction_seconds,
                    "render_truth": times["truth"], "render_d2vr": times["d2vr"], "render_grid": times["grid"]},
        "image_rms_vs_truth": {"d2vr": rms(images["d2vr"], images["truth"]), "grid": rms(images["grid"], images["truth"])},
        "data_rms_vs_truth_per_mm": data_rms,
    }
    tmp = os.path.join(args.out, "cranium.json.tmp")
    with open(tmp, "w") as f:
        json.dump(result, f, indent=2)
    os.replace(tmp, os.path.join(args.out, "cranium.json"))
    r = result
    print(f"cranium: {views} views of {rows}x{cols}; image RMS vs volume: D2VR {r['image_rms_vs_truth']['d2vr']:.4f}, "
          f"grid {r['image_rms_vs_truth']['grid']:.4f}; data RMS (1/mm): D2VR {data_rms['d2vr']:.2e}, grid {data_rms['grid']:.2e}; "
          f"render s: D2VR {times['d2vr']:.2f}, grid {times['grid']:.2f} (+ FBP {grid.reconstruction_seconds:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
