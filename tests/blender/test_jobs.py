# SPDX-License-Identifier: GPL-3.0-or-later
"""Background jobs (addon/jobs.py): the work runs on a worker thread with the same result, a
cancel is an INFO (not an ERROR), and a second job of a kind for the same object is refused.
(Background mode runs jobs synchronously; here the worker thread is started by hand, as the UI
does, and the windowed test tests/blender/gui_first_minutes.py checks the UI keeps ticking.)"""
from __future__ import annotations

import threading

import numpy as np
import pytest

import bpy

from conftest import add_phantom, set_resolution


def framed(scene, mode="DVR"):
    obj = add_phantom(views=24, size=24, radius_mm=1.0, mode=mode)
    set_resolution(scene, 40, 32)
    bpy.ops.d2vr.frame_camera()
    return obj


def test_render_job_on_a_worker_thread_gives_the_synchronous_pixels(scene):
    from d2vr_blender import cache, camera, jobs, rendering
    from d2vr_blender.operators import render_image

    obj = framed(scene)
    cam = camera.from_blender(scene.camera, scene, obj)
    cache.field(obj).render_context.clear()  # earlier renders of the scene set-up built one
    want, st = rendering.render_object(obj, cam)
    assert not st["stages"]["octree build"]["skipped"]
    work, _ = render_image.prepare_render(obj, cam)
    job = jobs.Job("render", cache.uid(obj), "render", work)
    ticks = []
    t = threading.Thread(target=job._run)
    t.start()
    while t.is_alive():  # the main thread keeps running while the native render works
        ticks.append(job.progress)
        t.join(0.001)
    rgba, stats = job.outcome()
    np.testing.assert_array_equal(rgba, want)
    # The add-on builds no octree: the job's render reuses the one the first render built.
    assert "cached" in stats["stages"]["octree build"]["note"] and job.progress == pytest.approx(1.0)


def test_a_cancelled_job_reports_info_not_error(scene, monkeypatch):
    """Esc during Render image: the native render stops at its next progress call and the operator
    ends CANCELLED with an INFO report (bpy.ops raises RuntimeError only for ERROR reports)."""
    from d2vr_blender import jobs

    framed(scene)
    real = jobs.Job.report_progress

    def press_esc(self, fraction, stage=None):
        self.cancel()
        return real(self, fraction, stage)
    monkeypatch.setattr(jobs.Job, "report_progress", press_esc)
    assert bpy.ops.d2vr.render_active() == {"CANCELLED"}
    assert "D2VR Render" not in bpy.data.images


def test_cancelled_outcome_is_job_cancelled_with_the_time(scene, d2vr):
    from d2vr_blender import jobs

    def work(job):
        raise d2vr.Cancelled("render: cancelled after 3 of 80 tiles")
    job = jobs.Job("render", "k", "render of X", work)
    job._run()
    with pytest.raises(jobs.JobCancelled, match="render of X cancelled after"):
        job.outcome()


def test_a_second_job_of_a_kind_for_an_object_is_refused(scene):
    from d2vr_blender import cache, jobs

    obj = framed(scene)
    gate = threading.Event()
    running = jobs.Job("render", cache.uid(obj), f"render of {obj.name}", lambda job: gate.wait(30))
    running._thread = threading.Thread(target=running._run)
    running._thread.start()
    jobs._running[("render", cache.uid(obj))] = running
    try:
        with pytest.raises(RuntimeError, match="still running.*Esc"):
            bpy.ops.d2vr.render_active()
        with pytest.raises(jobs.JobBusy):
            jobs.begin("render", cache.uid(obj), "render", lambda job: None, obj.name)
        # Another kind, or another object, may start.
        assert bpy.ops.d2vr.export_vdb(filepath=str(bpy.app.tempdir) + "/j.vdb", resolution=8) == {"FINISHED"}
    finally:
        gate.set()
        running._thread.join()
        jobs.end(running)
    assert bpy.ops.d2vr.render_active() == {"FINISHED"}


def test_render_image_resolution_is_the_scenes_capped(scene):
    obj = framed(scene)
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = 1920, 1080, 50
    scene.d2vr.render_max_px = 64
    assert bpy.ops.d2vr.render_active() == {"FINISHED"}
    assert tuple(bpy.data.images["D2VR Render"].size) == (64, 36)
    scene.d2vr.render_max_px = 0
    r.resolution_percentage = 5
    assert bpy.ops.d2vr.render_active() == {"FINISHED"}
    assert tuple(bpy.data.images["D2VR Render"].size) == (96, 54)
    assert obj.d2vr.is_volume
