# SPDX-License-Identifier: GPL-3.0-or-later
"""The first picture of a data set: value windows per mode and a transfer function from the data.

One place for these decisions (the Blender add-on and scripts call `first_picture`):
- the air/material threshold is Otsu's threshold of a histogram of f sampled inside the field's
  covered cylinder;
- the DVR ramp is transparent up to that threshold and reaches its plateau opacity a short way
  above it; its reference slab (the thickness whose opacity the ramp's alpha gives) is chosen
  from the rays of the first picture's camera through the covered cylinder, sampled along their
  length: the median ray through material accumulates TARGET_ALPHA, unless more than
  OPAQUE_FRACTION of those rays would then be opaque (alpha >= OPAQUE_ALPHA), when the ramp is
  made thinner until they are not;
- each mode's window is in that mode's units: the DVR ramp and the iso value in f, MIP in f (its
  top: a ray's maximum), DRR in line-integral units (mm x f, the projection set's own values).
Everything here is numpy plus the native module: no Blender.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field as dc_field

import numpy as np

#: Accumulated alpha a typical ray through the covered cylinder reaches with the first ramp.
TARGET_ALPHA = 0.8
#: Opacity (of one reference slab) of the ramp's plateau; below 1 so that the extinction is finite.
PLATEAU_ALPHA = 0.5
#: Width of the ramp's rise above the threshold, as a fraction of the ramp's value window.
RISE_FRACTION = 0.15
#: Percentiles of f that span the DVR ramp (a small, very dense part saturates instead of washing
#: out the rest).
RAMP_PERCENTILES = (1.0, 99.0)
#: Margin above the largest sampled value of the MIP window: a ray's maximum over thousands of
#: samples exceeds the maximum of the random samples the window is taken from.
MIP_HEADROOM = 0.05
#: The DRR window's top: this percentile of the projection set's line integrals.
DRR_PERCENTILE = 99.5
#: At most this fraction of the lines through material may come out opaque (alpha >= OPAQUE_ALPHA).
OPAQUE_FRACTION = 0.03
OPAQUE_ALPHA = 0.99
#: The first picture's view (azimuth about z from +x, elevation, lens, margin around the box) and the
#: resolution of the rays the opacity is chosen from; samples along each of them.
FRAME_AZIMUTH_DEG, FRAME_ELEVATION_DEG, FRAME_LENS_MM, FRAME_MARGIN = 35.0, 25.0, 50.0, 1.1
FIRST_CAMERA_PX = (64, 48)
RAY_SAMPLES = 64
#: Histogram bins of Otsu's threshold.
OTSU_BINS = 256


def _ordered(lo: float, hi: float) -> tuple[float, float]:
    return (float(lo), float(hi)) if hi > lo else (float(lo), float(lo) + 1.0)


def otsu_threshold(values, bins: int = OTSU_BINS, clip: bool = True) -> float:
    """Otsu's threshold of `values` (finite ones): the bin edge that maximises the between-class
    variance w0 w1 (m0 - m1)^2 of the two classes it splits the histogram into. With clip, over the
    values clipped to their RAMP_PERCENTILES (FBP's few extreme values would otherwise stretch the
    histogram, and a small, very dense inclusion would split from everything else)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ValueError("otsu_threshold: values has no finite value; expected at least one")
    lo, hi = (float(x) for x in (np.percentile(v, RAMP_PERCENTILES) if clip else (v.min(), v.max())))
    v = np.clip(v, lo, hi)
    if not hi > lo:
        return lo
    counts, edges = np.histogram(v, bins=int(bins), range=(lo, hi))
    p = counts / counts.sum()
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(p)                 # weight of the class below edge k + 1
    m0 = np.cumsum(p * centres)       # its first moment
    total = m0[-1]
    w1 = 1.0 - w0
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (total * w0 - m0) ** 2 / (w0 * w1)
    between[~np.isfinite(between)] = -1.0
    k = int(np.argmax(between[:-1])) if bins > 1 else 0
    return float(edges[k + 1])


def mean_chord_mm(radius_mm: float, height_mm: float) -> float:
    """The mean chord of a cylinder over isotropic random lines (Cauchy: 4 V / S = 2 R H / (R + H))."""
    r, h = float(radius_mm), float(height_mm)
    return 2.0 * r * h / (r + h) if r > 0 and h > 0 else max(r, h, 0.0)


@dataclass
class FirstPicture:
    """What the first picture of a set uses (values in f unless said otherwise)."""

    threshold: float                          # Otsu's air/material threshold (f)
    material_fraction: float                  # fraction of the samples above it
    ramp_window: tuple[float, float]          # DVR ramp From..To (f)
    ramp_points: list = dc_field(default_factory=list)  # (position in [0, 1] of the window, r, g, b, alpha)
    reference_step_mm: float = 1.0            # slab thickness whose opacity the ramp's alpha is
    chord_mm: float = 0.0                     # mean chord of the covered cylinder (mm)
    mip_window: tuple[float, float] = (0.0, 1.0)   # (f)
    drr_window: tuple[float, float] = (0.0, 1.0)   # (mm x f: line integrals)
    iso_value: float = 0.5                    # (f): the threshold

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def ramp_points(position: float, rise: float = RISE_FRACTION, plateau: float = PLATEAU_ALPHA) -> list:
    """The first ramp's control points: transparent up to `position` (in [0, 1] of the window),
    rising to `plateau` over `rise`, cool grey at the threshold to warm white at the top."""
    t = min(max(float(position), 0.0), 0.9)
    top = min(1.0, t + max(1e-3, float(rise)))
    pts = [(0.0, 0.0, 0.0, 0.0, 0.0)]
    if t > 0.0:
        pts.append((t, 0.45, 0.5, 0.6, 0.0))
    else:
        pts[0] = (0.0, 0.45, 0.5, 0.6, 0.0)
    pts.append((top, 0.8, 0.78, 0.72, plateau))
    if top < 1.0:
        pts.append((1.0, 1.0, 0.96, 0.88, plateau))
    return pts


def ramp_alpha(points, u) -> np.ndarray:
    """The ramp's alpha at window positions u (piecewise linear between the points, clamped)."""
    pos = np.array([p[0] for p in points], dtype=np.float64)
    alpha = np.array([p[4] for p in points], dtype=np.float64)
    return np.interp(np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0), pos, alpha)


def reference_step_for(depths, target: float = TARGET_ALPHA, opaque_fraction: float = OPAQUE_FRACTION,
                       opaque_alpha: float = OPAQUE_ALPHA) -> float:
    """The reference slab (mm) from the lines' optical depths at a 1 mm reference, D = sum over a
    line's samples of -ln(1 - alpha(v)) ds (mm): with the ramp's alpha the opacity of a slab ref
    thick, the line accumulates 1 - exp(-D / ref). The median line through material (D > 0)
    reaches `target`, and the (1 - opaque_fraction) quantile stays below `opaque_alpha`."""
    d = np.asarray(depths, dtype=np.float64)
    d = d[np.isfinite(d) & (d > 0.0)]
    if d.size == 0:
        return 1.0
    typical = float(np.median(d)) / -math.log1p(-float(target))
    thick = float(np.quantile(d, 1.0 - float(opaque_fraction))) / -math.log1p(-float(opaque_alpha))
    return max(typical, thick)


def first_camera(field, resolution: tuple[int, int] = FIRST_CAMERA_PX):
    """The camera of the first picture: orbiting the field's box at FRAME_AZIMUTH_DEG, FRAME_ELEVATION_DEG,
    framing it with FRAME_MARGIN (the add-on's "Frame with camera" uses the same view)."""
    from . import _native

    lo, hi = field.bounds
    return _native.Camera.frame_box(list(lo), list(hi), math.radians(FRAME_AZIMUTH_DEG),
                                    math.radians(FRAME_ELEVATION_DEG), int(resolution[0]), int(resolution[1]),
                                    "perspective", FRAME_LENS_MM, FRAME_MARGIN)


def camera_lines(camera):
    """(origins (N, 3), unit directions (N, 3)) of a camera's pixel-centre rays."""
    w, h = int(camera.resolution_x), int(camera.resolution_y)
    o, d = np.empty((w * h, 3)), np.empty((w * h, 3))
    for k in range(w * h):
        ray = camera.ray(k % w + 0.5, k // w + 0.5)
        o[k], d[k] = ray[0], ray[1]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o, d


def clip_to_cylinder(origins, directions, radius_mm: float, z0_mm: float, z1_mm: float):
    """Parameters (t0, t1) where lines o + t d are inside r <= radius, z0 <= z <= z1 (t0 >= t1: a miss)."""
    o, d = np.asarray(origins, np.float64), np.asarray(directions, np.float64)
    a = np.sum(d[:, :2] ** 2, axis=1)
    b = np.sum(o[:, :2] * d[:, :2], axis=1)
    c = np.sum(o[:, :2] ** 2, axis=1) - float(radius_mm) ** 2
    disc = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        t0 = np.where(a > 0, (-b - root) / a, np.where(c <= 0, -np.inf, np.inf))
        t1 = np.where(a > 0, (-b + root) / a, np.where(c <= 0, np.inf, -np.inf))
        t0 = np.where(disc < 0, np.inf, t0)
        za, zb = (z0_mm - o[:, 2]) / d[:, 2], (z1_mm - o[:, 2]) / d[:, 2]
        inside_z = (o[:, 2] >= z0_mm) & (o[:, 2] <= z1_mm)
        s0 = np.where(d[:, 2] != 0, np.minimum(za, zb), np.where(inside_z, -np.inf, np.inf))
        s1 = np.where(d[:, 2] != 0, np.maximum(za, zb), np.where(inside_z, np.inf, -np.inf))
    return np.maximum(np.maximum(t0, s0), 0.0), np.minimum(t1, s1)


def line_depths(field, projection_set, window, points, camera=None, samples: int = RAY_SAMPLES) -> np.ndarray:
    """Optical depth at a 1 mm reference slab, D = sum -ln(1 - alpha(v)) ds, of each ray of `camera`
    (default: first_camera) that crosses the set's covered cylinder, `samples` midpoints per ray."""
    cam = camera if camera is not None else first_camera(field)
    o, d = camera_lines(cam)
    r = 0.98 * float(projection_set.covered_radius_mm)
    z0, z1 = projection_set.covered_z_mm
    h = 0.01 * (z1 - z0)
    t0, t1 = clip_to_cylinder(o, d, r, z0 + h, z1 - h)
    hit = t1 > t0
    if not np.any(hit):
        return np.zeros(0)
    o, d, t0, t1 = o[hit], d[hit], t0[hit], t1[hit]
    ds = (t1 - t0) / int(samples)
    t = t0[:, None] + (np.arange(int(samples)) + 0.5)[None, :] * ds[:, None]
    pts = (o[:, None, :] + t[..., None] * d[:, None, :]).reshape(-1, 3)
    v = np.asarray(field.values(pts), dtype=np.float64).reshape(len(ds), int(samples))
    lo, hi = window
    a = ramp_alpha(points, np.nan_to_num((v - lo) / (hi - lo), nan=0.0))
    return np.sum(-np.log1p(-np.minimum(a, 1.0 - 1e-6)), axis=1) * ds


def field_samples(field, projection_set, samples: int = 20000, seed: int = 1) -> np.ndarray:
    """Finite values of `field` at seeded random points inside the set's covered cylinder (the
    outer 2 % of the radius and 1 % at each end are left out: the field is defined up to there)."""
    from . import _native

    r = float(projection_set.covered_radius_mm)
    z0, z1 = projection_set.covered_z_mm
    pts = _native.random_points("cylinder", 0.98 * r, z0 + 0.01 * (z1 - z0), z1 - 0.01 * (z1 - z0), int(samples),
                                int(seed))
    v = np.asarray(field.values(pts))
    return v[np.isfinite(v)]


def ramp_window(values) -> tuple[float, float]:
    """The DVR ramp's From..To (f): the RAMP_PERCENTILES of the sampled values."""
    v = np.asarray(values)
    if v.size == 0:
        return 0.0, 1.0
    return _ordered(*np.percentile(v, RAMP_PERCENTILES))


def mip_window(values) -> tuple[float, float]:
    """The MIP window (f): 1st percentile to the largest sampled value plus MIP_HEADROOM of the range."""
    v = np.asarray(values)
    if v.size == 0:
        return 0.0, 1.0
    lo, top = float(np.percentile(v, 1.0)), float(v.max())
    return _ordered(lo, top + MIP_HEADROOM * (top - lo))


def drr_window(projection_set, max_values: int = 1 << 20) -> tuple[float, float]:
    """The DRR window (mm x f, a line integral's units): 0 to the DRR_PERCENTILE-th percentile of
    the projection set's values, which are the line integrals through the sample."""
    d = np.asarray(projection_set.data).ravel()
    d = d[:: max(1, d.size // max_values)]
    d = d[np.isfinite(d)]
    if d.size == 0:
        return 0.0, 1.0
    return _ordered(0.0, np.percentile(d, DRR_PERCENTILE))


def first_picture(field, projection_set, samples: int = 20000, target: float = TARGET_ALPHA,
                  camera=None) -> FirstPicture:
    """Windows and transfer function of the first picture of `field` (a D2VR field of `projection_set`),
    the opacity set for the rays of `camera` (default: first_camera)."""
    v = field_samples(field, projection_set, samples)
    lo, hi = ramp_window(v)
    if v.size:
        t = otsu_threshold(v)
        fraction = float(np.mean(v > t))
    else:
        t, fraction = 0.5 * (lo + hi), 0.0
    pts = ramp_points((t - lo) / (hi - lo))
    z0, z1 = projection_set.covered_z_mm
    chord = mean_chord_mm(float(projection_set.covered_radius_mm), float(z1 - z0))
    ref = reference_step_for(line_depths(field, projection_set, (lo, hi), pts, camera), target) if v.size else 1.0
    return FirstPicture(threshold=t, material_fraction=fraction, ramp_window=(lo, hi), ramp_points=pts,
                        reference_step_mm=ref, chord_mm=chord, mip_window=mip_window(v),
                        drr_window=drr_window(projection_set), iso_value=min(max(t, lo), hi))
