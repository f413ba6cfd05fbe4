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


def frame_object(scene, obj, cam_obj=None, azimuth_deg: float = 35.0, elevation_deg: float = 25.0,
                 ortho: bool = False, lens_mm: float = 50.0, margin: float = 1.1):
    """Points a camera (made if None) at obj's box so it fills the frame; returns the camera object."""
    import bpy

    d2vr = native.module()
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
