# SPDX-License-Identifier: GPL-3.0-or-later
"""Glue between D2VR objects and d2vr.render: settings from properties, one call, compositing.

Used by the render engine (F12, -f, -a), the "Render active" operator, the comparison and the
sample scripts, so they all produce the same pixels for the same camera.
"""
from __future__ import annotations

import time

import numpy as np

from . import cache, camera, native, props, transfer


def pixel_mm(obj) -> float:
    """The detector pixel (mm) of an object's set at the isocentre: the natural unit of steps and
    opacity. The D2VR field's finite-difference steps are that pixel (parallel beam: du, du, dv;
    cone beam: the pitch magnified back by SOD / SDD)."""
    return float(min(cache.field(obj).finite_difference_steps_mm))


def settings(obj, fld=None):
    """d2vr.RenderSettings from an object's properties (field `fld` defaults to its D2VR field)."""
    d2vr = native.module()
    p = obj.d2vr
    fld = fld if fld is not None else cache.field(obj)
    s = d2vr.RenderSettings(mode=d2vr.enum_name("RenderMode", p.mode))
    s.step_mm = float(p.step_mm)
    s.iso_value = float(p.iso_value)
    s.shade = bool(p.shade)
    s.surface_color = tuple(float(c) for c in p.surface_color)
    s.value_window = props.mode_window(p)
    s.culling = "auto" if p.use_culling else "off"
    s.octree_depth = int(p.octree_depth)
    if p.mode == "DVR":
        s.transfer = transfer.transfer_function(obj, pixel_mm(obj))
    return s


def field_for(obj, source: str = "D2VR", grid_size: int | None = None, progress=None):
    """The field a render samples: the D2VR ProjectionField or the FBP grid of it."""
    if source == "GRID":
        return cache.grid(obj, int(grid_size or obj.d2vr.preview_grid_size), progress=progress)
    return cache.field(obj, progress=progress)


def render_object(obj, cam, progress=None, cancel=None, source: str = "D2VR", grid_size: int | None = None,
                  return_depth: bool = False, draft: tuple[int, float] | None = None):
    """Renders one D2VR object through a d2vr.Camera given in its data space.

    Returns (rgba (H, W, 4) float32 premultiplied, rows top-down, stats dict) — plus depth when
    return_depth. render() builds the octree it culls with once per field (the field's render
    context keeps it) and reuses it for later frames. draft = (pixel_stride, refine_threshold):
    a pixel-stride render (RenderSettings.pixel_stride; threshold < 0 refines nothing).
    """
    d2vr = native.module()
    fld = field_for(obj, source, grid_size)
    st = settings(obj, fld)
    if draft is not None:
        st.pixel_stride, st.refine_threshold = int(draft[0]), float(draft[1])
    t0 = time.perf_counter()
    out = d2vr.render(fld, cam, st, progress=progress, cancel=cancel, return_depth=return_depth)
    stats = out[-1]
    stats["wall_seconds"] = time.perf_counter() - t0
    cache.entry(obj).stats["render"] = stats
    return out


def visible_objects(scene, view_layer=None) -> list:
    """D2VR objects of the scene that render (not hidden from render; in the view layer if given)."""
    objs = []
    names = {o.name for o in view_layer.objects} if view_layer is not None else None
    for o in cache.d2vr_objects(scene):
        if o.hide_render or (names is not None and o.name not in names):
            continue
        objs.append(o)
    return objs


def scene_draft(scene) -> tuple[int, float] | None:
    """The scene's draft setting (Scene.d2vr.pixel_stride, refine_threshold), or None for exact."""
    sd = scene.d2vr
    return (int(sd.pixel_stride), float(sd.refine_threshold)) if sd.pixel_stride > 1 else None


def render_scene(scene, cam_obj=None, resolution=None, progress=None, cancel=None, objects=None, depsgraph=None,
                 draft: tuple[int, float] | None = None):
    """Renders every visible D2VR object of `scene` through its camera; composites them.
    draft: as render_object's (the same for every object).

    With a depsgraph (the render engine's), the evaluated camera and objects are used, so
    animation (turntables, animated properties) renders as it plays. Objects are composited front
    to back by the view depth of their box centres (premultiplied "over"). Returns (rgba (H, W, 4),
    list of per-object stats dicts).
    """
    cam_obj = cam_obj or scene.camera
    if cam_obj is None:
        raise camera.CameraError("D2VR: the scene has no camera; add one (or set Scene > Camera)")
    objs = list(objects) if objects is not None else visible_objects(scene)
    if depsgraph is not None:
        cam_obj = cam_obj.evaluated_get(depsgraph)
        objs = [o.evaluated_get(depsgraph) for o in objs]
    rx, ry = resolution or camera.render_resolution(scene)
    world_cam = camera.from_blender(cam_obj, scene, None, (rx, ry))
    order = []
    for o in objs:
        b = cache.bounds(o)
        if b is None:
            cache.field(o)
            b = cache.bounds(o)
        centre = np.array(o.matrix_world) @ np.append(0.5 * (np.add(b[0], b[1])), 1.0)
        order.append((world_cam.project(list(centre[:3]))[2], o))
    order.sort(key=lambda t: t[0])
    image = np.zeros((ry, rx, 4), np.float32)
    all_stats = []
    n = max(1, len(order))
    for k, (_, o) in enumerate(order):
        cam = camera.from_blender(cam_obj, scene, o, (rx, ry))
        sub = None
        if progress is not None:
            def sub(f, k=k):
                return progress((k + f) / n)
        rgba, stats = render_object(o, cam, progress=sub, cancel=cancel, draft=draft)
        stats["object"] = o.name
        image += (1.0 - image[..., 3:4]) * rgba
        all_stats.append(stats)
    return image, all_stats
