# SPDX-License-Identifier: GPL-3.0-or-later
"""D2VR objects in the scene: a wire box of the reconstruction region at its true size.

The object's local space is the data space (mm) of its projection set; the mesh has only the
twelve edges of the box (Cycles and EEVEE render nothing of it), and the object's scale maps mm
to scene units (0.001 / unit scale: a 20 mm sample is 20 mm in the scene's unit display).
"""
from __future__ import annotations

import numpy as np

import bpy

from . import cache, native, transfer

_EDGES = [(0, 1), (1, 3), (3, 2), (2, 0), (4, 5), (5, 7), (7, 6), (6, 4), (0, 4), (1, 5), (2, 6), (3, 7)]


def mm_to_scene_units(scene) -> float:
    """Scene units per millimetre (Blender units are metres times unit_settings.scale_length)."""
    s = scene.unit_settings.scale_length
    return 0.001 / s if s > 0 else 0.001


def set_scene_millimetres(scene) -> None:
    """Makes one scene unit one millimetre (and shows lengths in mm)."""
    us = scene.unit_settings
    us.system = "METRIC"
    us.scale_length = 0.001
    us.length_unit = "MILLIMETERS"


def box_corners(lo, hi) -> list[tuple[float, float, float]]:
    return [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]


def sync_box(obj) -> None:
    """Makes the object's mesh the box of its (loaded) field."""
    b = cache.bounds(obj)
    if b is None:
        return
    mesh = obj.data
    corners = box_corners(*b)
    if len(mesh.vertices) == 8 and len(mesh.polygons) == 0:
        have = np.array([v.co[:] for v in mesh.vertices])
        if np.allclose(have, corners, rtol=0, atol=1e-6 * max(1.0, float(np.abs(corners).max()))):
            return
    mesh.clear_geometry()
    mesh.from_pydata(corners, _EDGES, [])
    mesh.update()


def new_volume_object(context, name: str):
    """An empty D2VR object (mesh box, no data yet) linked into the active collection."""
    mesh = bpy.data.meshes.new(name)
    obj = bpy.data.objects.new(name, mesh)
    obj.display_type = "WIRE"
    obj.show_in_front = False
    context.collection.objects.link(obj)
    obj.d2vr.is_volume = True
    return obj


def remove_object(obj) -> None:
    cache.clear(obj)
    mesh = obj.data
    tex = obj.d2vr.transfer
    bpy.data.objects.remove(obj, do_unlink=True)
    if mesh is not None and mesh.users == 0:
        bpy.data.meshes.remove(mesh)
    if tex is not None and tex.users == 0:
        bpy.data.textures.remove(tex)


def _field_samples(obj, samples: int = 20000):
    """The field's finite values at random points inside its covered domain."""
    d2vr = native.module()
    f = cache.field(obj)
    s, _ = cache.projection_set(obj)
    r = float(s.covered_radius_mm)
    z0, z1 = s.covered_z_mm
    pts = d2vr.random_points("cylinder", 0.98 * r, z0 + 0.01 * (z1 - z0), z1 - 0.01 * (z1 - z0), samples, 1)
    v = f.values(pts)
    return v[np.isfinite(v)]


def _ordered(lo: float, hi: float) -> tuple[float, float]:
    return (float(lo), float(hi)) if hi > lo else (float(lo), float(lo) + 1.0)


def auto_window(obj, samples: int = 20000) -> tuple[float, float]:
    """A value window (field units) from the field's values inside its domain (1st..99th percentile: a
    small, very dense part, like the bright inclusion of the Savu sample, saturates instead of washing
    out the rest). The transfer function's From..To and the iso value start from it."""
    v = _field_samples(obj, samples)
    if v.size == 0:
        return 0.0, 1.0
    return _ordered(*np.percentile(v, [1.0, 99.0]))


# The margin above the largest sampled value of the MIP window: a ray's maximum over thousands of
# samples exceeds the maximum of the random samples the window is taken from.
MIP_HEADROOM = 0.05


def mip_window(obj, samples: int = 20000) -> tuple[float, float]:
    """The MIP window (field units): 1st percentile of the field's values to their largest value (plus
    MIP_HEADROOM of the range): a MIP shows each ray's largest value, the top of the field's range."""
    v = _field_samples(obj, samples)
    if v.size == 0:
        return 0.0, 1.0
    lo, top = float(np.percentile(v, 1.0)), float(v.max())
    return _ordered(lo, top + MIP_HEADROOM * (top - lo))


DRR_PERCENTILE = 99.5


def drr_window(obj, max_values: int = 1 << 20) -> tuple[float, float]:
    """The DRR window (mm x field unit, the units of a line integral): 0 to the DRR_PERCENTILE-th
    percentile of the projection set's values, which are the line integrals through the sample."""
    s, _ = cache.projection_set(obj)
    d = np.asarray(s.data).ravel()
    d = d[:: max(1, d.size // max_values)]
    d = d[np.isfinite(d)]
    if d.size == 0:
        return 0.0, 1.0
    return _ordered(0.0, np.percentile(d, DRR_PERCENTILE))


def set_default_windows(obj) -> tuple[float, float]:
    """Sets the transfer function's From..To, the iso value and the MIP and DRR windows from the data
    (each in its mode's units); returns the field window (From, To)."""
    p = obj.d2vr
    lo, hi = auto_window(obj)
    p.tf_vmin, p.tf_vmax = lo, hi
    p.iso_value = lo + 0.5 * (hi - lo)
    p.window = mip_window(obj)
    p.drr_window = drr_window(obj)
    return lo, hi


def finish_import(context, obj, mode: str | None = None, preset: str = "CT_WINDOW") -> None:
    """After a successful load: box, scale, transfer function and value windows from the data."""
    p = obj.d2vr
    sync_box(obj)
    s = mm_to_scene_units(context.scene)
    obj.scale = (s, s, s)
    set_default_windows(obj)
    tex = transfer.ensure_texture(obj)
    transfer.apply_preset(tex, preset)
    if mode:
        p.mode = mode
    from . import preferences

    prefs = preferences.get(context)
    if prefs is not None:
        p.show_preview = prefs.preview_default
    e = cache.entry(obj)
    report = e.report or {}
    p.info = str(report.get("summary", ""))[:1000]
