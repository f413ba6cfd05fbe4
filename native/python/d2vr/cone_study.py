# SPDX-License-Identifier: GPL-3.0-or-later
"""The cone-angle study (issue 12): D2VR FDK against grid FDK against the analytic truth, per cone
half-angle. Shared by tests/bench/cone_beam_bench.py (which adds frame times) and `make report`
(samples/report.py: a plot and a table).

Protocol, for each cone half-angle: a full-turn circular scan (uniform_cone_geometry) whose cut
cylinder holds r <= R, |z| <= R (R = 10 mm by default) of the modified 3-D Shepp-Logan head (scale
0.9 R, exact ray-ellipsoid chords) and of two Gaussian blobs (smooth: Feldkamp's own cone error
shows there). D2VR samples the FDK-filtered projections at every point; grid FDK samples the same
field on voxels of the isocentre pitch and interpolates them trilinearly. Data RMS at seeded random
points of r <= 0.9 R, |z| <= 0.9 R against the analytic value; image RMS (over RGBA) of DVR and
unshaded iso renders against the same renders of the analytic phantom (same camera, transfer
function, step).
"""
from __future__ import annotations

import math
import time

import numpy as np

from . import _native as _d2vr

#: The DVR transfer function of the Shepp-Logan head's soft tissue (0.1-0.4), 20 opacity/mm at 0.4.
SOFT_TISSUE = [(0.0, 0, 0, 0, 0), (0.12, 0.2, 0.2, 0.8, 0), (0.25, 1, 0.6, 0.2, 3), (0.4, 1, 1, 1, 20),
               (1.0, 1, 1, 1, 20)]


def phantoms(radius_mm: float = 10.0) -> dict:
    """{'shepp-logan': the modified head (scale 0.9 R), 'blobs': two Gaussians} for a field of view R."""
    k = radius_mm / 10.0
    blobs = _d2vr.GaussianPhantom([_d2vr.Gaussian([1.0 * k, -2.0 * k, 0.5 * k], 2.0 * k, 0.1),
                                   _d2vr.Gaussian([-3.0 * k, 2.0 * k, -3.0 * k], 1.5 * k, 0.05)],
                                  [-radius_mm] * 3, [radius_mm] * 3)
    return {"shepp-logan": _d2vr.shepp_logan("modified", 0.9 * radius_mm), "blobs": blobs}


def points(n: int, radius_mm: float = 10.0, seed: int = 1) -> np.ndarray:
    """n seeded points of the cylinder r <= 0.9 R, |z| <= 0.9 R (float32, (n, 3))."""
    rng = np.random.default_rng(seed)
    a = 0.9 * radius_mm
    p = rng.uniform(-a, a, (4 * n, 3))
    return p[p[:, 0] ** 2 + p[:, 1] ** 2 <= a * a][:n].astype(np.float32)


def rms_at(field, truth, p) -> tuple[float, int]:
    """(RMS of field - truth over the points where the field is defined, how many are not)."""
    v = np.asarray(field.values(p), np.float64)
    t = np.asarray(truth.values(p), np.float64)
    ok = ~np.isnan(v)
    return float(np.sqrt(np.mean((v[ok] - t[ok]) ** 2))), int((~ok).sum())


def grid_of(field):
    """Grid FDK: the field on voxels of its isocentre pitch over its bounds (trilinear)."""
    lo, hi = field.bounds
    h = min(field.finite_difference_steps_mm)
    n = [int(math.ceil((b - a) / h)) for a, b in zip(lo, hi)]
    return _d2vr.GridField.reconstruct(field, n)


def camera(field, size: int):
    lo, hi = field.bounds
    return _d2vr.Camera.frame_box(lo, hi, 0.6, 0.35, size, size, "perspective")


def image_rms(fields, truth, size: int, mode: str = "dvr") -> list[float]:
    """RMS (over RGBA) of each field's render against the analytic phantom's, one camera framing
    the first field: DVR with SOFT_TISSUE, step 0.1 mm; iso at 0.5 (the skull), unshaded."""
    cam = camera(fields[0], size)
    if mode == "dvr":
        s = _d2vr.RenderSettings(mode="dvr", transfer=_d2vr.TransferFunction.from_points(SOFT_TISSUE), step_mm=0.1)
    else:
        s = _d2vr.RenderSettings(mode="iso", iso_value=0.5, step_mm=0.1)
        s.shade = False
    ref, _ = _d2vr.render(truth, cam, s)
    out = []
    for f in fields:
        img, _ = _d2vr.render(f, cam, s)
        out.append(float(np.sqrt(np.mean((img - ref) ** 2))))
    return out


def frame_times(fields, size: int, repeats: int) -> list[float]:
    """Median iso frame time of each field, the renders interleaved (a shared machine's load then
    falls on both alike); each field's octree is built by a first render, not timed. Every field
    culls with the octree depth the last field's context picks (the per-sample cost alone; a cone
    field's automatic depth starts coarser, its leaves being dearer to bound)."""
    last = fields[-1]
    depth = last.render_context.octree_depth(camera(last, size), _d2vr.RenderSettings(mode="iso", iso_value=0.5))
    scenes = []
    for f in fields:
        cam = camera(f, size)
        s = _d2vr.RenderSettings(mode="iso", iso_value=0.5)
        s.octree_depth = depth
        _d2vr.render(f, cam, s)
        scenes.append((f, cam, s, []))
    for _ in range(repeats):
        for f, cam, s, times in scenes:
            t0 = time.perf_counter()
            _d2vr.render(f, cam, s)
            times.append(time.perf_counter() - t0)
    return [float(np.median(t)) for *_, t in scenes]


def cone_field(phantom, deg: float, views: int, detector: int, radius_mm: float = 10.0):
    """The D2VR field of phantom scanned at cone half-angle deg (full turn, detector x detector)."""
    g = _d2vr.uniform_cone_geometry(views, detector, detector, radius_mm, radius_mm, math.radians(deg))
    return _d2vr.ProjectionField(_d2vr.scan(phantom, g, detector, detector))


def study(angles_deg, views: int = 180, detector: int = 64, image: int = 64, n_points: int = 4000,
          radius_mm: float = 10.0, modes=("dvr", "iso"), on_row=None) -> list[dict]:
    """One row per (angle, phantom): data RMS of D2VR and grid FDK (d2vr_rms, grid_rms, and
    outside_fov: points the field leaves undefined) and, for Shepp-Logan, the image RMS of each mode
    (<mode>_image_rms_d2vr / _grid). on_row(row, field, grid) is called after each row."""
    ph = phantoms(radius_mm)
    p = points(n_points, radius_mm)
    rows = []
    for deg in angles_deg:
        for name, truth in ph.items():
            t0 = time.perf_counter()
            f = cone_field(truth, float(deg), views, detector, radius_mm)
            e_d2vr, outside = rms_at(f, truth, p)
            grid = grid_of(f)
            e_grid, _ = rms_at(grid, truth, p)
            row = {"cone_deg": float(deg), "phantom": name, "d2vr_rms": e_d2vr, "grid_rms": e_grid,
                   "outside_fov": outside, "views": views, "detector": detector}
            if name == "shepp-logan":
                for mode in modes:
                    a, b = image_rms([f, grid], truth, image, mode)
                    row[f"{mode}_image_rms_d2vr"], row[f"{mode}_image_rms_grid"] = a, b
            row["seconds"] = time.perf_counter() - t0
            rows.append(row)
            if on_row is not None:
                on_row(row, f, grid)
    return rows


def markdown_table(rows: list[dict], modes=("dvr", "iso")) -> str:
    """The study as a Markdown table: one line per angle, both phantoms' data RMS and the image RMS."""
    by = {}
    for r in rows:
        by.setdefault(r["cone_deg"], {})[r["phantom"]] = r
    head = ["cone half-angle", "Shepp-Logan data RMS: D2VR / grid FDK", "blobs data RMS: D2VR / grid FDK"]
    head += [f"{m.upper()} image RMS: D2VR / grid" for m in modes]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for deg in sorted(by):
        sl, bl = by[deg].get("shepp-logan", {}), by[deg].get("blobs", {})
        cells = [f"{deg:g} deg",
                 f"{sl.get('d2vr_rms', math.nan):.4g} / {sl.get('grid_rms', math.nan):.4g}",
                 f"{bl.get('d2vr_rms', math.nan):.3g} / {bl.get('grid_rms', math.nan):.3g}"]
        cells += [f"{sl.get(f'{m}_image_rms_d2vr', math.nan):.4g} / {sl.get(f'{m}_image_rms_grid', math.nan):.4g}"
                  for m in modes]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
