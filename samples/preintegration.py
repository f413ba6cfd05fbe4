#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Slab artefacts and pre-integration, before and after, as one picture.

A transfer function that is opaque only in a thin value band (a "shell" TF, here
0.50 < f < 0.52 on Marschner-Lobb) is the hard case for ray casting: point samples either land in
the shell or step over it, depending on the ray, and the image breaks into concentric rings
(slab artefacts). Pre-integration integrates the TF exactly along the linear interpolant of f
between two samples, so every step that crosses the shell sees it.

The script scans Marschner-Lobb (64 views of 64^2 by default), renders the D2VR field with point
sampling and with pre-integration at a practical step (one detector pixel by default), and a
reference with pre-integration at 1/8 of that step, then writes a side-by-side PNG with the RMS
error against the reference and the frame time of each, and a JSON of the numbers.

  PYTHONPATH=build/python /usr/bin/python3 samples/preintegration.py --out out
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

import d2vr


def shell_transfer(lo: float, hi: float, sigma: float) -> "d2vr.TransferFunction":
    """Transparent except for a warm shell between lo and hi (peak extinction sigma / mm)."""
    mid = 0.5 * (lo + hi)
    pts = [(0.0, 1.0, 0.9, 0.7, 0.0), (lo, 1.0, 0.9, 0.7, 0.0), (mid, 1.0, 0.75, 0.45, sigma),
           (hi, 1.0, 0.9, 0.7, 0.0), (1.0, 1.0, 0.9, 0.7, 0.0)]
    return d2vr.TransferFunction.from_points([list(p) for p in pts], 2048, "extinction", 1.0, 0.0, 1.0)


def render(field, cam, tf, step: float, preintegrated: bool):
    s = d2vr.RenderSettings(mode="dvr", step_mm=step, culling="auto")
    s.transfer = tf
    s.preintegrated = preintegrated
    t = time.perf_counter()
    img, _ = d2vr.render(field, cam, s)
    return img, time.perf_counter() - t


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out")
    ap.add_argument("--views", type=int, default=64)
    ap.add_argument("--detector", type=int, default=64)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--step-px", type=float, default=0.5,
                    help="ray step in detector pixels (default 0.5, the renderer's default)")
    ap.add_argument("--quick", action="store_true", help="small sizes (for the test suite)")
    args = ap.parse_args(argv)
    if args.quick:
        args.views, args.detector, args.size = 24, 24, 64
    if not (args.step_px > 0 and args.views > 0 and args.detector > 1 and args.size > 0):
        print("preintegration.py: --step-px, --views, --detector and --size must be positive", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)

    margin = 1.1
    ml = d2vr.MarschnerLobb()
    pset = d2vr.scan(ml, d2vr.uniform_geometry(args.views, args.detector, args.detector, margin, -margin, margin),
                     args.detector, args.detector)
    field = d2vr.ProjectionField(pset, interpolation="linear")
    # Frame the middle of the phantom (its bounding sphere would leave the image half empty).
    cam = d2vr.Camera.frame_box([-0.85] * 3, [0.85] * 3, math.radians(35), math.radians(30), args.size, args.size,
                                "perspective", 50.0, 1.05)
    tf = shell_transfer(0.50, 0.52, 60.0)
    pixel = 2.0 * margin / args.detector
    step = args.step_px * pixel

    ref, t_ref = render(field, cam, tf, step / 8.0, True)
    point, t_point = render(field, cam, tf, step, False)
    pre, t_pre = render(field, cam, tf, step, True)
    res = {
        "scan": f"Marschner-Lobb, {args.views} views of {args.detector}^2", "image": args.size,
        "step_mm": step, "step_px": args.step_px, "reference_step_mm": step / 8.0,
        "point": {"rms": rms(point, ref), "seconds": t_point},
        "preintegrated": {"rms": rms(pre, ref), "seconds": t_pre},
        "reference_seconds": t_ref,
    }
    res["rms_ratio"] = res["point"]["rms"] / max(res["preintegrated"]["rms"], 1e-30)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def show(ax, img, title):
        a = np.clip(img[..., 3:4], 0, 1)
        rgb = np.clip(img[..., :3] + (1.0 - a) * 0.08, 0, 1)  # premultiplied over dark grey
        ax.imshow(rgb)
        ax.set_title(title, fontsize=9)
        ax.axis("off")

    fig, axes = plt.subplots(1, 3, figsize=(11, 4), dpi=100)
    show(axes[0], point, f"point sampling, step {args.step_px:g} px\nRMS {res['point']['rms']:.4f}, "
                         f"{t_point:.2f} s")
    show(axes[1], pre, f"pre-integrated, step {args.step_px:g} px\nRMS {res['preintegrated']['rms']:.4f}, "
                       f"{t_pre:.2f} s")
    show(axes[2], ref, f"reference: pre-integrated, step {args.step_px / 8:g} px\n{t_ref:.2f} s")
    fig.suptitle("Thin-shell transfer function (0.50 < f < 0.52) on D2VR Marschner-Lobb: slab artefacts "
                 "and pre-integration", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    png = os.path.join(args.out, "preintegration.png")
    fig.savefig(png + ".tmp.png")
    plt.close(fig)
    os.replace(png + ".tmp.png", png)
    path = os.path.join(args.out, "preintegration.json")
    with open(path + ".tmp", "w") as f:
        json.dump(res, f, indent=2)
    os.replace(path + ".tmp", path)
    print(f"step {step:.4f} mm: point RMS {res['point']['rms']:.4f} ({t_point:.2f} s), pre-integrated RMS "
          f"{res['preintegrated']['rms']:.4f} ({t_pre:.2f} s): {res['rms_ratio']:.1f}x lower -> {png}")
    if not res["rms_ratio"] > 1.5:  # the claim the picture makes (measured 3.8x; 5x in --quick)
        print("preintegration.py: pre-integration did not remove the slab artefacts", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
