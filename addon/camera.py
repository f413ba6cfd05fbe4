# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender cameras as d2vr.Camera, in the data space (mm) of a D2VR object.

A D2VR object's local space is the data space of its projection set, in millimetres; its
matrix_world maps it into the scene (usually a uniform scale of 0.001 / unit scale, so the box
has its true physical size). The native renderer works in data space, so a Blender camera is
expressed there: matrix_world -> inverse(object) @ camera, and lengths (ortho scale, clip
range) divided by the object's scale. Only uniform object scales keep a camera a camera.
"""
from __future__ import annotations

import math

import numpy as np

from . import native


class CameraError(native.UserError, ValueError):
    """A camera or object transform D2VR cannot render through."""


def uniform_scale(matrix) -> float:
    """The uniform scale of an object matrix; CameraError if it is sheared or non-uniform."""
    m = np.array(matrix, dtype=np.float64)[:3, :3]
    s = np.linalg.norm(m, axis=0)
    if not np.all(s > 0):
        raise CameraError("D2VR: object has zero scale; expected a uniform, non-zero scale")
    if np.max(np.abs(s - s.mean())) > 1e-6 * s.mean():
        raise CameraError(f"D2VR: object scale {tuple(np.round(s, 6))} is not uniform; expected equal x, y, z scale")
    r = m / s
    if np.max(np.abs(r.T @ r - np.eye(3))) > 1e-5:
        raise CameraError("D2VR: object matrix is sheared; expected rotation, uniform scale and translation only")
    return float(s.mean())


def render_resolution(scene) -> tuple[int, int]:
    r = scene.render
    pct = r.resolution_percentage / 100.0
    return max(1, int(r.resolution_x * pct)), max(1, int(r.resolution_y * pct))


def from_blender(cam_obj, scene, obj=None, resolution: tuple[int, int] | None = None):
    """The d2vr.Camera of a Blender camera object (in `obj`'s data space if given)."""
    d2vr = native.module()
    cam = cam_obj.data
    if cam.type not in {"PERSP", "ORTHO"}:
        raise CameraError(f"D2VR: camera '{cam_obj.name}' is {cam.type}; expected perspective or orthographic")
    if abs(scene.render.pixel_aspect_x - scene.render.pixel_aspect_y) > 1e-9:
        raise CameraError("D2VR: non-square pixel aspect is not supported; expected pixel aspect x = y")
    rx, ry = resolution or render_resolution(scene)
    m = np.array(cam_obj.matrix_world, dtype=np.float64)
    scale = 1.0
    if obj is not None:
        scale = uniform_scale(obj.matrix_world)
        m = np.linalg.inv(np.array(obj.matrix_world, dtype=np.float64)) @ m
    c = d2vr.Camera(
        type="perspective" if cam.type == "PERSP" else "orthographic",
        lens_mm=float(cam.lens),
        sensor_width_mm=float(cam.sensor_width),
        sensor_height_mm=float(cam.sensor_height),
        sensor_fit=cam.sensor_fit.lower(),
        shift_x=float(cam.shift_x),
        shift_y=float(cam.shift_y),
        ortho_scale=float(cam.ortho_scale) / scale,
        resolution_x=int(rx),
        resolution_y=int(ry),
        clip_start_mm=float(cam.clip_start) / scale,
        clip_end_mm=float(cam.clip_end) / scale,
    )
    c.matrix_world = m
    return c


def frame_object(scene, obj, cam_obj=None, azimuth_deg: float | None = None, elevation_deg: float | None = None,
                 ortho: bool = False, lens_mm: float | None = None, margin: float | None = None):
    """Points a camera (made if None) at obj's box so it fills the frame; returns the camera object.
    The view defaults to the first picture's (d2vr.auto_transfer.FRAME_*), which the first transfer
    function's opacity is chosen for."""
    import bpy

    d2vr = native.module()
    from d2vr import auto_transfer as at

    azimuth_deg = at.FRAME_AZIMUTH_DEG if azimuth_deg is None else azimuth_deg
    elevation_deg = at.FRAME_ELEVATION_DEG if elevation_deg is None else elevation_deg
    lens_mm = at.FRAME_LENS_MM if lens_mm is None else lens_mm
    margin = at.FRAME_MARGIN if margin is None else margin
    from . import cache

    b = cache.bounds(obj)
    if b is None:
        cache.field(obj)
        b = cache.bounds(obj)
    lo, hi = b
    rx, ry = render_resolution(scene)
    data_cam = d2vr.Camera.frame_box(list(lo), list(hi), math.radians(azimuth_deg), math.radians(elevation_deg), rx,
                                     ry, "orthographic" if ortho else "perspective", lens_mm, margin)
    if cam_obj is None:
        cam_data = bpy.data.cameras.new(f"{obj.name} camera")
        cam_obj = bpy.data.objects.new(f"{obj.name} camera", cam_data)
        scene.collection.objects.link(cam_obj)
    cam = cam_obj.data
    s = uniform_scale(obj.matrix_world)
    cam.type = "ORTHO" if ortho else "PERSP"
    cam.lens = lens_mm
    cam.sensor_width = data_cam.sensor_width_mm
    cam.sensor_fit = "AUTO"
    cam.shift_x = cam.shift_y = 0.0
    cam.ortho_scale = data_cam.ortho_scale * s
    # Clip range: the whole box seen from the camera, generously.
    mo = np.array(obj.matrix_world, dtype=np.float64)
    mw = mo @ np.array(data_cam.matrix_world, dtype=np.float64)
    mw[:3, :3] /= np.linalg.norm(mw[:3, :3], axis=0)
    centre = mo[:3, :3] @ (0.5 * np.add(lo, hi)) + mo[:3, 3]
    radius = 0.5 * float(np.linalg.norm(np.subtract(hi, lo))) * s
    dist = float(np.linalg.norm(mw[:3, 3] - centre))
    cam.clip_start = max(1e-6, 0.5 * (dist - radius))
    cam.clip_end = 2.0 * (dist + radius)
    import mathutils

    cam_obj.matrix_world = mathutils.Matrix(mw.tolist())
    scene.camera = cam_obj
    return cam_obj


#: A camera "sees" an object when the box's centre is in its frame and the box spans at least this
#: fraction of the frame's smaller side (a 15 cm box 10 m away is a dot, not a picture of it).
MIN_FRAME_FRACTION = 0.1


def sees(scene, cam_obj, obj) -> bool:
    """Whether cam_obj shows obj's box: the camera is outside the box, the box centre is in front of
    it and inside the frame, and the box spans at least MIN_FRAME_FRACTION of the frame."""
    from . import cache

    if cam_obj is None or cam_obj.type != "CAMERA":
        return False
    b = cache.bounds(obj)
    if b is None:
        return False
    lo, hi = np.array(b[0], dtype=np.float64), np.array(b[1], dtype=np.float64)
    try:
        cam = from_blender(cam_obj, scene, obj, (160, 120))
    except CameraError:
        return False
    eye = np.array(cam.location, dtype=np.float64)
    pad = 0.01 * (hi - lo)
    if np.all(eye >= lo - pad) and np.all(eye <= hi + pad):
        return False
    x, y, _, front = cam.project(list(0.5 * (lo + hi)))
    if not front or not (0 <= x <= 160 and 0 <= y <= 120):
        return False
    pts = [cam.project([cx, cy, cz]) for cx in (lo[0], hi[0]) for cy in (lo[1], hi[1]) for cz in (lo[2], hi[2])]
    pts = [p for p in pts if p[3]]
    if len(pts) < 8:
        return True  # a corner behind the camera: the box fills the view
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    return max(max(xs) - min(xs), max(ys) - min(ys)) >= MIN_FRAME_FRACTION * 120


def preview_resolution(scene) -> tuple[int, int]:
    """The scene's resolution times its percentage, scaled down so the longer side is at most
    Scene.d2vr.render_max_px (0: no cap) - what Render image and Compare render at."""
    rx, ry = render_resolution(scene)
    cap = int(getattr(getattr(scene, "d2vr", None), "render_max_px", 0) or 0)
    if cap > 0 and max(rx, ry) > cap:
        f = cap / max(rx, ry)
        rx, ry = max(1, int(round(rx * f))), max(1, int(round(ry * f)))
    return rx, ry
