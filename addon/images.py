# SPDX-License-Identifier: GPL-3.0-or-later
"""Float RGBA arrays (rows top-down, premultiplied) into Blender images and Image Editors."""
from __future__ import annotations

import numpy as np

import bpy

from . import compat


def to_image(name: str, rgba: np.ndarray):
    """Writes (H, W, 4) float pixels into a float image `name` (made or resized); returns it."""
    h, w = rgba.shape[:2]
    img = bpy.data.images.get(name)
    if img is not None and (tuple(img.size) != (w, h) or not img.is_float):
        bpy.data.images.remove(img)
        img = None
    if img is None:
        img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    img.alpha_mode = "PREMUL"
    img.colorspace_settings.name = compat.LINEAR_COLORSPACE
    pixels = np.ascontiguousarray(np.flipud(rgba[..., :4]), dtype=np.float32)  # Blender rows are bottom-up
    img.pixels.foreach_set(pixels.ravel())
    img.update()
    return img


def from_image(img) -> np.ndarray:
    """(H, W, 4) float32 pixels of a Blender image, rows top-down."""
    w, h = img.size
    a = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(a)
    return np.flipud(a.reshape(h, w, 4)).copy()


def _show_in_open_editor(wm, img) -> bool:
    for window in getattr(wm, "windows", ()):
        for area in window.screen.areas:
            if area.type == "IMAGE_EDITOR":
                area.spaces.active.image = img
                area.tag_redraw()
                return True
    return False


def show(context, img, open_window: bool = False) -> bool:
    """Shows an image in an open Image Editor (the first found). With open_window and none open,
    opens one the way F12 does (render.view_show: a new window, or the area the preferences say)
    and shows the image there. False if it is not shown (background mode, no window)."""
    wm = context.window_manager
    if _show_in_open_editor(wm, img):
        return True
    if not open_window or bpy.app.background:
        return False
    window = getattr(context, "window", None) or next(iter(getattr(wm, "windows", ())), None)
    if window is None:
        return False
    area = next((a for a in window.screen.areas if a.type == "VIEW_3D"), window.screen.areas[0])
    region = next((r for r in area.regions if r.type == "WINDOW"), None)
    with context.temp_override(window=window, area=area, region=region):
        bpy.ops.render.view_show("INVOKE_DEFAULT")
    return _show_in_open_editor(wm, img)
