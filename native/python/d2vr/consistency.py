# SPDX-License-Identifier: GPL-3.0-or-later
"""DRR self-consistency: does a field reproduce the projections it was made from?

Re-projecting a reconstruction (a DRR through the field, along the rays of a measured view) and
comparing with the measured line integrals checks geometry and data end to end: a wrong centre
of rotation, angle direction or pixel size shows as a large relative RMS, a correct one leaves
only the reconstruction's own error (filter, view count, noise). Works for any field the
renderer takes (D2VR or a grid), on parallel-beam sets with square pixels.
"""
from __future__ import annotations

import math
import time

import numpy as np

from . import _native


def view_camera(pset, i: int):
    """An orthographic camera whose pixel (c, V-1-r) ray is the ray of detector pixel (r, c) of view
    i (parallel beam, square pixels), or None if the pixels are not square."""
    g = pset.geometry
    if abs(g.du_mm - g.dv_mm) > 1e-9 * g.du_mm:
        return None
    m = np.asarray(pset.matrices[i], dtype=np.float64).reshape(3, 4)
    gu = np.array([m[0, 0], m[0, 1], 0.0])
    norm = float(np.linalg.norm(gu))
    a = gu / norm
    d = np.array([-a[1], a[0], 0.0])
    U, V = pset.cols, pset.rows
    centre = a * (U / 2 - m[0, 3]) / norm + np.array([0, 0, (V / 2 - m[1, 3]) / m[1, 2]])
    z = np.cross(a, [0, 0, 1.0])
    loc = centre - 10.0 * max(U * g.du_mm, V * g.dv_mm) * d
    mw = np.eye(4)
    mw[:3, 0], mw[:3, 1], mw[:3, 2], mw[:3, 3] = a, [0, 0, 1.0], z, loc
    return _native.Camera(type="orthographic", matrix_world=mw, ortho_scale=max(U, V) * g.du_mm, resolution_x=U,
                       resolution_y=V, clip_start_mm=0.0, clip_end_mm=1e6), a, norm, m


def drr_consistency(field, pset, views: list[int]) -> dict:
    """Relative RMS of re-projected line integrals (DRR through `field`) against the measured
    projections, over detector pixels whose rays lie inside the reconstruction cylinder."""
    num = den = 0.0
    per_view = []
    t0 = time.perf_counter()
    for i in views:
        vc = view_camera(pset, i)
        if vc is None:
            return {"skipped": "detector pixels not square"}
        cam, a, norm, m = vc
        img, _ = _native.render(field, cam, _native.RenderSettings(mode="drr"))
        drr = img[::-1, :, 0].astype(np.float64)  # image row j <-> detector row V-1-j
        meas = np.asarray(pset.data[i], dtype=np.float64)
        U, V = pset.cols, pset.rows
        s = (np.arange(U) + 0.5 - m[0, 3]) / norm
        zr = (np.arange(V) + 0.5 - m[1, 3]) / m[1, 2]
        zlo, zhi = pset.covered_z_mm
        mask = (np.abs(s)[None, :] < 0.95 * pset.covered_radius_mm) & (((zr > zlo + 1e-9) & (zr < zhi - 1e-9))[:, None])
        mask &= np.isfinite(drr) & (img[::-1, :, 3] > 0)
        dd = (drr - meas)[mask]
        num += float(np.sum(dd * dd))
        den += float(np.sum(meas[mask] ** 2))
        per_view.append(float(np.sqrt(np.mean(dd * dd)) / max(1e-30, np.sqrt(np.mean(meas[mask] ** 2)))))
    return {"views": views, "relative_rms": math.sqrt(num / den) if den > 0 else math.nan, "per_view": per_view,
            "seconds": time.perf_counter() - t0}
