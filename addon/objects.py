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


def _auto():
    import importlib

    native.module()
    return importlib.import_module("d2vr.auto_transfer")


def _field_samples(obj, samples: int = 20000):
    """The field's finite values at seeded random points inside its covered domain."""
    s, _ = cache.projection_set(obj)
    return _auto().field_samples(cache.field(obj), s, samples)


def auto_window(obj, samples: int = 20000) -> tuple[float, float]:
    """The DVR ramp's From..To (field units) from the field's values (d2vr.auto_transfer.ramp_window)."""
    return _auto().ramp_window(_field_samples(obj, samples))


def mip_window(obj, samples: int = 20000) -> tuple[float, float]:
    """The MIP window (field units; d2vr.auto_transfer.mip_window)."""
    return _auto().mip_window(_field_samples(obj, samples))


def drr_window(obj) -> tuple[float, float]:
    """The DRR window (mm x field unit, a line integral's units; d2vr.auto_transfer.drr_window)."""
    s, _ = cache.projection_set(obj)
    return _auto().drr_window(s)


def first_picture(fld, pset):
    """d2vr.auto_transfer.first_picture of a field and its set (no bpy: a job's worker may call it)."""
    return _auto().first_picture(fld, pset)


def apply_first_picture(obj, fp) -> None:
    """Sets the ramp (points, From..To, reference slab), the iso value and the MIP and DRR windows
    of obj from a FirstPicture (each in its mode's units)."""
    p = obj.d2vr
    p.tf_vmin, p.tf_vmax = fp.ramp_window
    p.tf_reference_mm = fp.reference_step_mm
    p.iso_value = fp.iso_value
    p.window = fp.mip_window
    p.drr_window = fp.drr_window
    transfer.apply_points(transfer.ensure_texture(obj), fp.ramp_points)


def set_default_windows(obj) -> tuple[float, float]:
    """Sets the first picture's windows and transfer function from the data; returns From..To."""
    s, _ = cache.projection_set(obj)
    apply_first_picture(obj, first_picture(cache.field(obj), s))
    return float(obj.d2vr.tf_vmin), float(obj.d2vr.tf_vmax)


def finish_import(context, obj, mode: str | None = None, fp=None) -> None:
    """After a successful load: box, scale, and the first picture's transfer function and windows
    (`fp`, a d2vr.auto_transfer.FirstPicture, computed now if not given)."""
    p = obj.d2vr
    sync_box(obj)
    s = mm_to_scene_units(context.scene)
    obj.scale = (s, s, s)
    context.view_layer.update()  # matrix_world follows the scale only after an update (cameras use it)
    if fp is None:
        set_default_windows(obj)
    else:
        apply_first_picture(obj, fp)
    if mode:
        p.mode = mode
    from . import preferences

    prefs = preferences.get(context)
    if prefs is not None:
        p.show_preview = prefs.preview_default
    e = cache.entry(obj)
    report = e.report or {}
    p.info = str(report.get("summary", ""))[:1000]
