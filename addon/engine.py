# SPDX-License-Identifier: GPL-3.0-or-later
"""The "D2VR" render engine: F12, `blender -b scene.blend -E D2VR -f 1` and `-a` render the
scene camera through the native renderer, with Blender's progress bar, Esc/cancel and Render
Result. Every visible D2VR object is rendered (rendering.render_scene); other objects are not.
The Render Result holds the native image unchanged (premultiplied linear RGBA, flipped to
Blender's bottom-up rows), so it equals d2vr.render for the same camera pixel for pixel.
Renders of COARSE_MIN_PIXELS and more first show a coarse image (every 4th pixel cast, the rest
interpolated: RenderSettings.pixel_stride) while the full one renders (Scene.d2vr.coarse_first;
not in background mode, where nobody sees it);
Scene.d2vr.pixel_stride > 1 makes the final image a draft (refined where neighbours differ).
"""
from __future__ import annotations

import numpy as np

import bpy

from . import camera, native, rendering


# The coarse first image: from 512^2 pixels, where a full frame takes a second or more on two cores
# (below, the full image comes about as soon, and a 256^2 frame costs what it did: no extra work),
# given this share of the progress bar (its rays are about 1/16 of the full render's).
COARSE_MIN_PIXELS = 512 * 512
COARSE_SHARE = 0.08


def _someone_watches() -> bool:
    """Whether an intermediate image can be seen: not in `blender -b` (stills and animations
    there would pay for a coarse image nobody looks at)."""
    return not bpy.app.background


def _write_result(result, image) -> None:
    """Puts a top-down (H, W, 4) image into the Render Result's Combined pass."""
    pixels = np.ascontiguousarray(np.flipud(image), dtype=np.float32).reshape(-1, 4)
    layer = result.layers[0].passes["Combined"]
    # foreach_set copies the buffer in one go: assigning the (N, 4) array to `rect` walks it
    # element by element (69 ms at 256^2, 2.25 s at 1920x1080 in Blender 3.4, against 5 and
    # 44 ms; tests/bench/blender_result_copy.py).
    try:
        layer.rect.foreach_set(pixels.ravel())
    except (AttributeError, TypeError):  # a Blender whose rect array lacks foreach_set
        layer.rect = pixels


class D2VRRenderEngine(bpy.types.RenderEngine):
    bl_idname = "D2VR"
    bl_label = "D2VR"
    bl_use_preview = False
    bl_use_eevee_viewport = True  # Material preview / solid keep working; D2VR objects draw their preview
    bl_use_postprocess = True

    def render(self, depsgraph):
        scene = depsgraph.scene
        rx, ry = camera.render_resolution(scene)
        if scene.render.use_border:
            self.report({"WARNING"}, "D2VR: render region (border) is ignored; rendering the whole frame")
        result = self.begin_result(0, 0, rx, ry)
        try:
            draft = rendering.scene_draft(scene)
            coarse = (scene.d2vr.coarse_first and rx * ry >= COARSE_MIN_PIXELS and (draft is None or draft[0] < 4)
                      and _someone_watches())
            if coarse:
                preview = self._render_image(depsgraph, scene, (rx, ry), (4, -1.0), (0.0, COARSE_SHARE))
                if preview is None:  # cancelled
                    self.end_result(result, cancel=True)
                    return
                _write_result(result, preview)
                self.update_result(result)
            image = self._render_image(depsgraph, scene, (rx, ry), draft, (COARSE_SHARE if coarse else 0.0, 1.0))
        except Exception as e:  # noqa: BLE001 - user errors reported, others re-raised after end_result
            self.end_result(result, cancel=True)
            if native.is_user_error(e):
                self.report({"ERROR"}, str(e))
                self.error_set(str(e))
                return
            raise
        if image is None:  # cancelled
            self.end_result(result, cancel=True)
            return
        _write_result(result, image)
        self.end_result(result)

    def _render_image(self, depsgraph, scene, resolution, draft=None, span=(0.0, 1.0)):
        d2vr = native.module()
        cam_obj = scene.camera
        if cam_obj is None:
            raise camera.CameraError("D2VR: the scene has no camera; add one (or set Scene > Camera)")
        cancel = d2vr.CancelFlag()

        def progress(f):
            self.update_progress(span[0] + (span[1] - span[0]) * float(f))
            if self.test_break():
                cancel.set()
                return False
            return True

        objs = rendering.visible_objects(scene, depsgraph.view_layer)
        if not objs:
            return np.zeros((resolution[1], resolution[0], 4), np.float32)
        self.update_stats("D2VR", f"{len(objs)} object(s), {resolution[0]}x{resolution[1]}")
        try:
            image, stats = rendering.render_scene(scene, cam_obj, resolution, progress=progress, cancel=cancel,
                                                  objects=objs, depsgraph=depsgraph, draft=draft)
        except d2vr.Cancelled:
            return None
        total = sum(s["total_seconds"] for s in stats)
        self.update_stats("D2VR", f"rendered in {total:.2f} s")
        return image


# Panels of other engines that make sense for D2VR too (dimensions, output, camera...).
_COMPAT_PANELS = (
    "RENDER_PT_format", "RENDER_PT_frame_range", "RENDER_PT_output", "RENDER_PT_encoding",
    "RENDER_PT_color_management", "DATA_PT_camera", "DATA_PT_lens", "DATA_PT_camera_display",
)


def _compat_panels():
    for name in _COMPAT_PANELS:
        panel = getattr(bpy.types, name, None)
        if panel is not None and hasattr(panel, "COMPAT_ENGINES"):
            yield panel


classes = (D2VRRenderEngine,)


def register_extra() -> None:
    for panel in _compat_panels():
        panel.COMPAT_ENGINES.add(D2VRRenderEngine.bl_idname)


def unregister_extra() -> None:
    for panel in _compat_panels():
        panel.COMPAT_ENGINES.discard(D2VRRenderEngine.bl_idname)
