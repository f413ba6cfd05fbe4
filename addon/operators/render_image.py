# SPDX-License-Identifier: GPL-3.0-or-later
"""Render the active D2VR object into an image shown in an Image Editor, as a background job
(jobs.JobOperator: progress, status line, Esc cancels, one render per object at a time).

Resolution: the scene's resolution times its percentage, capped by Scene.d2vr.render_max_px.
Camera: the scene camera if it sees the object (camera.sees), else a camera framing the box
(the first picture's view). Everything that reads bpy (camera, settings, field) happens before
the job starts; the worker calls d2vr.render (GIL released), which builds the octree it needs
once per field and reuses it.
"""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty

from .. import cache, camera, images, jobs, native, props, rendering
from .common import OnActiveVolume, active_volume, reports_user_errors


def data_camera(context, obj, resolution=None):
    """(d2vr.Camera in obj's data space, which): the scene camera if it sees obj, else a framing of its box."""
    scene = context.scene
    rx, ry = resolution or camera.preview_resolution(scene)
    if scene.camera is not None and camera.sees(scene, scene.camera, obj):
        return camera.from_blender(scene.camera, scene, obj, (rx, ry)), scene.camera.name
    from d2vr import auto_transfer

    cam = auto_transfer.first_camera(cache.field(obj), (rx, ry))
    return cam, "a framing camera (the scene camera does not see the object)" if scene.camera else \
        "a framing camera (the scene has none)"


def render_work(fld, cam, settings):
    """The job: render (no bpy); the octree, if the scene culls, is render()'s (kept per field)."""
    d2vr = native.module()

    def work(job: jobs.Job):
        job.stage = "rendering"
        return d2vr.render(fld, cam, settings, progress=job.sub_progress(0.0, 1.0), cancel=job.flag)
    return work


def prepare_render(obj, cam, source: str = "D2VR"):
    """(work, field) of a render of obj through cam: what the job needs, read on the main thread."""
    fld = rendering.field_for(obj, source)
    return render_work(fld, cam, rendering.settings(obj, fld)), fld


class D2VR_OT_render_active(jobs.JobOperator, OnActiveVolume, bpy.types.Operator):
    """Render the active D2VR object with the native renderer into an image (shown in an Image Editor)"""

    bl_idname = "d2vr.render_active"
    bl_label = "Render D2VR image"
    bl_options = {"REGISTER"}

    source: EnumProperty(name="Field", items=props.PREVIEW_SOURCES, default="D2VR",
                         description="Render the D2VR field itself or the FBP grid of it")
    image_name: StringProperty(name="Image", default="D2VR Render", description="Image the result is written into")
    show_image: BoolProperty(name="Show", default=True,
                             description="Show the result in an Image Editor (a new window if none is open)")
    use_job: BoolProperty(default=False, options={"HIDDEN", "SKIP_SAVE"})
    job_kind = "render"

    def invoke(self, context, event):
        self.use_job = True
        return self.execute(context)

    @reports_user_errors
    def execute(self, context):
        obj = active_volume(context)
        loading = jobs.running("load", cache.uid(obj))
        if loading is not None:
            raise jobs.JobBusy(f"D2VR: '{obj.name}' is still {loading.label.split(' ')[0]} "
                               f"({100 * loading.progress:.0f} %); render when it is done")
        jobs.refuse_if_busy(self.job_kind, cache.uid(obj), obj.name)
        cam, self._camera_used = data_camera(context, obj)
        work, _ = prepare_render(obj, cam, self.source)
        self._obj_name = obj.name
        return self.run_job(context, cache.uid(obj), f"render of {obj.name}", work, obj.name, use_job=self.use_job)

    def finish(self, context, job):
        rgba, stats = job.outcome()
        obj = bpy.data.objects.get(self._obj_name)
        e = cache.entry(obj)
        stats["wall_seconds"] = job.seconds()
        e.stats["render"] = stats
        img = images.to_image(self.image_name, rgba)
        shown = images.show(context, img, open_window=self.show_image and self.use_job)
        where = "" if shown else " (open an Image Editor to see it)"
        self.report({"INFO"}, f"D2VR: rendered {img.size[0]}x{img.size[1]} from {self._camera_used} in "
                              f"{stats['total_seconds']:.2f} s into image '{img.name}'{where}")
        return {"FINISHED"}


classes = (D2VR_OT_render_active,)
