#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""D2VR's FBP beside scikit-image's iradon, on the same sinograms, in one run.

Sinograms: (1) Shepp-Logan 256^2 (skimage's phantom) projected by skimage's radon from 256
views over [0, 180); (2) one row of the real tooth.h5 scan (181 views, flat/dark corrected,
-log), if ../shared/data is present. Both tools get the same filter (Ram-Lak, "ramp" in
skimage) and the same interpolation (linear, then cubic).

Centre conventions (the most common source of disagreement between tools):
  * skimage: detector index k has t = k - N//2 (pixel centres at integers, the axis at index
    N//2); the image pixel (row r, col c) sits at x = c - N//2, y = N//2 - r; t = x cos + y sin.
  * D2VR: pixel centres at u = k + 0.5, the axis at u = U/2 + cor_offset_px. The same axis as
    skimage's is u = N//2 + 0.5, i.e. cor_offset_px = N//2 + 0.5 - N/2 (+0.5 for even N).
    Our grid's voxel centres are placed on skimage's pixel centres (x ascending, y flipped).
For tooth.h5 the axis is at column ~296 (index convention), not at N//2: we roll skimage's
sinogram by the whole-pixel difference so that both reconstruct about that axis (skimage has
no centre parameter).

Agreement is the RMS difference inside the reconstruction circle (minus 2 px) relative to the
RMS of the image; it should be at the level of the interpolation error (~1e-3 for linear).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

import d2vr


def time_median(fn, repeat):
    ts, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), out


def d2vr_fbp(sino: np.ndarray, theta_deg: np.ndarray, axis_index: float, interp: str) -> np.ndarray:
    """FBP of a (views, N) sinogram onto an N x N image laid out like skimage's output."""
    k, n = sino.shape
    geom = d2vr.ParallelGeometry(list(np.deg2rad(theta_deg)), du_mm=1.0, dv_mm=1.0,
                                 cor_offset_px=axis_index + 0.5 - n / 2.0, weighting="uniform")
    s = d2vr.ProjectionSet(sino[:, None, :].astype(np.float32), geom)
    f = d2vr.ProjectionField(s, interpolation=interp, filter="ram-lak")
    c = n // 2
    lo = [-c - 0.5, -c + 0.5, -0.5]
    hi = [lo[0] + n, lo[1] + n, 0.5]
    g = d2vr.GridField.reconstruct(f, (n, n, 1), lo=lo, hi=hi)
    img = g.data[0][::-1, :]  # y ascending -> image rows top-down
    return np.nan_to_num(img)


def skimage_fbp(sino, theta_deg, interp):
    from skimage.transform import iradon
    return iradon(sino.T, theta=theta_deg, filter_name="ramp", interpolation=interp, circle=True)


def compare(name, sino, theta_deg, axis_index, repeat):
    n = sino.shape[1]
    shift = int(round(axis_index - n // 2))
    # skimage reconstructs about index N//2: roll the sinogram so the axis lands there. D2VR's
    # world origin is the axis itself, so its image is already centred on it.
    sk_sino = np.roll(sino, -shift, axis=1) if shift else sino
    rows = []
    yy, xx = np.mgrid[:n, :n] - n // 2
    inside = (xx ** 2 + yy ** 2) < (n // 2 - 2 - abs(shift)) ** 2
    for interp in ("linear", "cubic"):
        t_sk, img_sk = time_median(lambda: skimage_fbp(sk_sino, theta_deg, interp), repeat)
        # skimage's "cubic" is an interpolating cubic spline (scipy interp1d): our B-spline.
        ours = "bspline" if interp == "cubic" else "linear"
        t_d2, img_d2 = time_median(lambda: d2vr_fbp(sino, theta_deg, axis_index, ours), repeat)
        diff = img_d2[inside] - img_sk[inside]
        rel = float(np.sqrt(np.mean(diff ** 2)) / np.sqrt(np.mean(img_sk[inside] ** 2)))
        updates = n * n * len(theta_deg)
        rows.append({"data": name, "interpolation": interp, "views": len(theta_deg), "size": n,
                     "skimage_s": t_sk, "d2vr_s": t_d2, "speedup": t_sk / t_d2,
                     "skimage_gups": updates / t_sk / 1e9, "d2vr_gups": updates / t_d2 / 1e9,
                     "rel_rms_difference": rel})
    return rows


def tooth_sinogram(data_dir):
    import h5py
    path = os.path.join(data_dir, "tooth.h5")
    if not os.path.exists(path):
        return None
    with h5py.File(path, "r") as f:
        data = f["exchange/data"][:, 0, :].astype(np.float64)
        white = f["exchange/data_white"][:, 0, :].mean(axis=0)
        dark = f["exchange/data_dark"][:, 0, :].mean(axis=0)
    ratio = (data - dark) / np.maximum(white - dark, 1e-6)
    return -np.log(np.clip(ratio, 1e-6, None))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", help="write the rows as JSON")
    ap.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "data"))
    args = ap.parse_args(argv)

    from skimage.data import shepp_logan_phantom
    from skimage.transform import radon, resize
    img = resize(shepp_logan_phantom(), (256, 256), anti_aliasing=False)
    theta = np.linspace(0.0, 180.0, 256, endpoint=False)
    sino = radon(img, theta=theta, circle=True).T  # (views, N)
    rows = compare("shepp-logan 256", sino, theta, 128.0, args.repeat)
    tooth = tooth_sinogram(args.data)
    if tooth is not None:
        rows += compare("tooth.h5 row 0", tooth, np.linspace(0.0, 180.0, 181), 296.0, args.repeat)
    else:
        print(f"(tooth.h5 not found under {args.data}: real-data row skipped)")
    print(f"{'data':16s} {'interp':7s} {'skimage s':>10s} {'d2vr s':>9s} {'speedup':>8s} "
          f"{'sk G/s':>7s} {'d2vr G/s':>8s} {'rel RMS diff':>12s}")
    for r in rows:
        print(f"{r['data']:16s} {r['interpolation']:7s} {r['skimage_s']:10.4f} {r['d2vr_s']:9.4f} "
              f"{r['speedup']:8.1f} {r['skimage_gups']:7.3f} {r['d2vr_gups']:8.3f} {r['rel_rms_difference']:12.2e}")
    if args.json:
        with open(args.json + ".tmp", "w") as f:
            json.dump(rows, f, indent=2)
        os.replace(args.json + ".tmp", args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
