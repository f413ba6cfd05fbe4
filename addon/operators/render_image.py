# SPDX-License-Identifier: GPL-3.0-or-later
"""Render the active D2VR object into an image (Image Editor), with progress and Esc to cancel.

In the UI the native render runs on a worker thread (it releases the GIL) while a modal timer
moves the progress bar; everything that touches bpy stays on the main thread. In background
mode (and from scripts calling execute) it renders synchronously.
"""
from __future__ import annotations

import math
import threading

import bpy
from bpy.props import EnumProperty, StringProperty

from .. import cache, camera, images, native, props, rendering
from .common import OnActiveVolume, active_volume, reports_user_errors


def data_camera(context, obj):
    """The scene camera in obj's data space, or (no scene camera) a default framing of its box."""
    scene = context.scene
    if scene.camera is not None:
        return camera.from_blender(scene.camera, scene, obj)
    d2vr = native.module()
    lo, hi = cache.bounds(obj) or (None, None)
    if lo is None:
        cache.field(obj)
        lo, hi = cache.bounds(obj)
    rx, ry = camera.render_resolution(scene)
    return d2vr.Camera.frame_box(list(lo), list(hi), math.radians(35), math.radians(25), rx, ry)


class BackgroundRender:
    """One native render on a worker thread. Everything that reads bpy (field, settings, octree)
    happens in the constructor, on the calling (main) thread; the worker only runs d2vr.render,
    which releases the GIL. progress is the fraction done; cancel() stops it at the next tile."""

    def __init__(self, obj, cam, source: str = "D2VR") -> None:
        d2vr = native.module()
        self._d2vr = d2vr
        self.field = rendering.field_for(obj, source)
        self.settings = rendering.settings(obj, self.field)
        self.octree = None
        if obj.d2vr.use_culling and self.settings.mode in ("iso", "dvr", "mip"):
            depth = int(obj.d2vr.octree_depth) or d2vr.MinMaxOctree.automatic_depth(self.field)
            self.octree = cache.octree(obj, self.field, depth)
        self.camera = cam
        self.progress = 0.0
        self._flag = d2vr.CancelFlag()
        self._out = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name="d2vr-render", daemon=True)

    def _work(self) -> None:
        def progress(f):
            self.progress = float(f)
            return True

        try:
            self._out = self._d2vr.render(self.field, self.camera, self.settings, progress=progress,
                                          cancel=self._flag, octree=self.octree)
        except BaseException as e:  # handed to the main thread by result()
            self._error = e

    def start(self) -> None:
        self._thread.start()

    def running(self) -> bool:
        return self._thread.is_alive()

    def cancel(self) -> None:
        self._flag.set()

    def result(self, timeout: float | None = None):
        """(rgba, stats) once done (waits up to timeout); re-raises the worker's exception."""
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise TimeoutError("D2VR render still running")
        if self._error is not None:
            raise self._error
        return self._out


class D2VR_OT_render_active(OnActiveVolume, bpy.types.Operator):
    """Render the active D2VR object with the native renderer into an image"""

    bl_idname = "d2vr.render_active"
    bl_label = "Render D2VR image"
    bl_options = {"REGISTER"}

    source: EnumProperty(name="Field", items=props.PREVIEW_SOURCES, default="D2VR")
    image_name: StringProperty(name="Image", default="D2VR Render")

    def _prepare(self, context):
        obj = active_volume(context)
        cam = data_camera(context, obj)
        fld = rendering.field_for(obj, self.source)
        return obj, cam, fld

    def _finish(self, context, obj, rgba, stats):
        img = images.to_image(self.image_name, rgba)
        images.show(context, img)
        cache.entry(obj).stats["render"] = stats
        self.report({"INFO"}, f"D2VR: rendered {img.size[0]}x{img.size[1]} in {stats['total_seconds']:.2f} s "
                              f"({stats['samples']} samples) into image '{img.name}'")

    @reports_user_errors
    def execute(self, context):
        obj, cam, _ = self._prepare(context)
        rgba, stats = rendering.render_object(obj, cam, source=self.source)
        self._finish(context, obj, rgba, stats)
        return {"FINISHED"}

    @reports_user_errors
    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        obj, cam, _ = self._prepare(context)
        self._obj_name = obj.name
        self._job = BackgroundRender(obj, cam, self.source)
        self._job.start()
        wm = context.window_manager
        wm.progress_begin(0, 100)
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _stop(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()

    @reports_user_errors
    def modal(self, context, event):
        job = self._job
        if event.type == "ESC":
            job.cancel()
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        context.window_manager.progress_update(int(100 * job.progress))
        if job.running():
            return {"RUNNING_MODAL"}
        self._stop(context)
        rgba, stats = job.result()  # raises what the worker raised (Cancelled: reported)
        self._finish(context, bpy.data.objects.get(self._obj_name), rgba, stats)
        return {"FINISHED"}


classes = (D2VR_OT_render_active,)
