# SPDX-License-Identifier: GPL-3.0-or-later
"""The viewport draw callback: every visible D2VR object with its preview on is rendered by the
slice renderer into an offscreen image of the region (at the preview resolution), which is then
composited over the viewport.

Interaction: while the view moves (its matrices differ from the last draw) the preview sums a
subset of the views (every n-th, weights rescaled; Object.d2vr.preview_orbit_views), and a timer
asks for one more draw shortly after, which is at full quality since the view is then still.
A still view is refined over several redraws: each draws the next slices (back to front) into
the kept image, as many as fit in the step's budget, and asks for the next redraw, so a change of
mode or setting never blocks Blender for the whole image (seconds on software GL). The budget is
REFINE_BUDGET_S, or half the time the rest of the window took between two steps when that is
longer (software GL redraws a window in 1-3 s): the preview then takes at most a third of the UI
thread and finishes in a few steps instead of many.
An unchanged view and unchanged settings reuse the last image (Blender redraws the viewport for
many reasons). Data loads on first draw if needed (e.g. after reopening a file); a problem
(moved source, a failing shader) is shown in the panel instead of a traceback on every redraw.
"""
from __future__ import annotations

import math
import time
import traceback

import numpy as np

import bpy
import gpu

from .. import cache, jobs, native, objects, props, rendering, transfer
from . import renderer
from .resources import Resources

QUALITY = {  # slice spacing (x the render step, half a detector pixel), resolution factor
    "DRAFT": (4.0, 0.25),
    "NORMAL": (2.0, 0.5),
    "HIGH": (1.0, 1.0),
}
#: Seconds after the last view change at which the full-quality redraw happens.
IDLE_S = 0.3
#: GPU time one redraw of a still view may spend on slices (the rest wait for the next redraw).
REFINE_BUDGET_S = 0.1
#: The most a step may take when the window's own redraws are slow.
REFINE_BUDGET_MAX_S = 1.0

_resources: dict[str, Resources] = {}
_offscreens: dict[tuple, dict] = {}  # (region pointer, uid) -> {"off", "size", "signature"}
_last_view: dict[int, tuple] = {}
_status: dict[str, str] = {}
_reported: set = set()
_timer_pending = False
_software_gl: bool | None = None
frames_drawn = 0


def software_gl() -> bool:
    """Whether OpenGL is a software rasteriser (Mesa llvmpipe/softpipe/swrast): there, Normal
    quality previews at Draft settings (the shader sums K views per fragment on the CPU).
    Asked only from the draw callback (gpu.platform crashes in background mode)."""
    global _software_gl
    if _software_gl is None:
        name = (gpu.platform.renderer_get() or "").lower()
        _software_gl = any(k in name for k in ("llvmpipe", "softpipe", "swrast", "software"))
    return _software_gl


def status_text(obj) -> str:
    return _status.get(obj.d2vr.uid, "") if obj is not None and obj.d2vr.uid else ""


def resources_for(obj) -> Resources:
    key = cache.uid(obj)
    r = _resources.get(key)
    if r is None:
        r = _resources[key] = Resources()
    return r


def free_all() -> None:
    """Frees every GPU object of the preview (before exit, unregister, loading another file)."""
    for entry in _offscreens.values():
        entry["off"].free()
    _offscreens.clear()
    for r in _resources.values():
        r.free()
    _resources.clear()
    _last_view.clear()
    renderer.free()


def _tag_redraw() -> None:
    global _timer_pending
    _timer_pending = False
    wm = bpy.context.window_manager
    for window in getattr(wm, "windows", ()):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()
    return None


def _schedule_idle_redraw(delay: float = IDLE_S) -> None:
    global _timer_pending
    if not _timer_pending:
        _timer_pending = True
        bpy.app.timers.register(_tag_redraw, first_interval=delay)


def refine_budget(others_s: float) -> float:
    """Seconds of slices per refinement step, given how long the rest of the window took since
    the last step: REFINE_BUDGET_S, or half of that time if longer, at most REFINE_BUDGET_MAX_S."""
    return min(REFINE_BUDGET_MAX_S, max(REFINE_BUDGET_S, 0.5 * max(0.0, others_s)))


def next_chunk(chunk: int, seconds: float, remaining: int, budget: float = REFINE_BUDGET_S) -> int:
    """Slices for the next refinement step: the last step's rate scaled to the budget, at most
    doubling (a fast step may have been measured too short), at least one slice."""
    if seconds > 0:
        chunk = int(chunk * min(2.0, budget / seconds))
    else:
        chunk *= 2
    return max(1, min(chunk, remaining))


def slice_settings(obj, fld, moving: bool) -> tuple[renderer.SliceSettings, float]:
    """SliceSettings of an object's preview (and the resolution factor)."""
    d2vr = native.module()
    p = obj.d2vr
    step = float(p.step_mm) if p.step_mm > 0 else float(d2vr.default_step_mm(fld))
    if p.preview_quality == "CUSTOM":
        lo, hi = fld.bounds
        spacing = float(np.linalg.norm(np.subtract(hi, lo))) / max(2, p.preview_slices)
        res = float(p.preview_resolution)
    else:
        quality = p.preview_quality
        if quality == "NORMAL" and software_gl():
            quality = "DRAFT"
        f, res = QUALITY[quality]
        spacing = step * f
    stride = 1
    if moving and p.preview_orbit_views > 0 and p.preview_source == "D2VR":
        stride = max(1, math.ceil(fld.views / p.preview_orbit_views))
    s = renderer.SliceSettings(
        mode=p.mode, source="PROJ" if p.preview_source == "D2VR" else "GRID", spacing_mm=spacing, origin_mm=0.0,
        iso=float(p.iso_value), shade=bool(p.shade), surface_color=tuple(p.surface_color),
        window=props.mode_window(p), tf_range=(float(p.tf_vmin), float(p.tf_vmax)),
        view_first=0, view_stride=stride, interpolation=p.interpolation, gradient=p.gradient, clamp_output=True)
    return s, res


_load_failed: dict[str, tuple] = {}  # uid -> (source key, message) of a failed background load


def ensure_loaded(obj) -> bool:
    """Whether obj's field is in memory; if not, starts loading it as a background job (the draw
    shows "Loading" and the job redraws the views when done). A failed load is not retried for the
    same source and settings: its message is shown instead."""
    if cache.loaded(obj):
        return True
    uid = cache.uid(obj)
    key = cache.set_key(obj)
    failed = _load_failed.get(uid)
    if failed is not None and failed[0] == key:
        raise native.InvalidInput(failed[1])
    job = jobs.running("load", uid)
    if job is None:
        req = cache.field_request(obj)  # SourceMissing: shown as the status
        name = obj.name

        def work(job):
            return req.run(progress=job.sub_progress(0.0, 0.6),
                           stage=lambda n: job.report_progress(0.6 if n == "filtering" else 0.0, n))

        def done(job):
            o = bpy.data.objects.get(name)
            try:
                result = job.outcome()
            except Exception as e:  # noqa: BLE001 - user errors shown in the panel; bugs re-raised
                if not (native.is_user_error(e) or jobs.is_cancel(e)):
                    raise
                _load_failed[uid] = (key, str(e))
                _status[uid] = f"Preview unavailable: {e}"[:300]
                jobs.tag_redraw()
                return
            if o is not None and cache.uid(o) == uid:
                cache.install(o, req, result)
                objects.sync_box(o)
            jobs.tag_redraw()
        job = jobs.begin("load", uid, f"loading {name}", work, name)
        jobs.watch(job, done)
    _status[uid] = f"Preview: {job.stage} {obj.name} ({100 * job.progress:.0f} %)"
    return False


def prepare(obj, s: renderer.SliceSettings):
    """Uploads what the preview of obj needs; returns (resources, box lo, box hi)."""
    fld = cache.field(obj)
    e = cache.entry(obj)
    res = resources_for(obj)
    lo, hi = fld.bounds
    if s.source == "PROJ":
        res.set_field(fld, (e.generation, e.field_key), with_derivative=(s.mode == "ISO" and s.shade and s.gradient == "SPECTRAL"))
    else:
        size = int(obj.d2vr.preview_grid_size)
        g = cache.grid(obj, size)
        res.set_grid(g, (e.generation, size))
        lo, hi = g.bounds
    if s.mode == "DVR":
        sig = transfer.ramp_signature(obj)
        if res.tf_key != sig:
            tf = transfer.transfer_function(obj, rendering.pixel_mm(obj))
            res.set_transfer(tf.table, sig)
            s.tf_range = (tf.vmin, tf.vmax)
    return res, lo, hi


def _props_signature(obj) -> tuple:
    p = obj.d2vr
    keys = ("mode", "iso_value", "shade", "window", "drr_window", "tf_vmin", "tf_vmax", "tf_reference_mm", "step_mm",
            "preview_source", "preview_quality", "preview_slices", "preview_resolution", "preview_orbit_views",
            "preview_grid_size", "interpolation", "filter", "cutoff", "surface_color")
    out = []
    for k in keys:
        v = getattr(p, k)
        out.append(tuple(v) if hasattr(v, "__len__") and not isinstance(v, str) else v)
    return tuple(out)


def _matrix_key(m) -> tuple:
    return tuple(round(x, 7) for row in m for x in row)


def draw_object(obj, region, rv3d, moving: bool) -> None:
    global frames_drawn
    uid = cache.uid(obj)
    if not ensure_loaded(obj):
        return
    fld = cache.field(obj)
    s, res_factor = slice_settings(obj, fld, moving)
    ow = max(1, int(round(region.width * res_factor)))
    oh = max(1, int(round(region.height * res_factor)))
    e = cache.entry(obj)
    signature = (_matrix_key(rv3d.view_matrix), _matrix_key(rv3d.window_matrix), _matrix_key(obj.matrix_world),
                 ow, oh, _props_signature(obj), transfer.ramp_signature(obj) if s.mode == "DVR" else None,
                 e.generation, e.field_key, s.view_stride)
    key = (region.as_pointer(), uid)
    slot = _offscreens.get(key)
    if slot is None or slot["size"] != (ow, oh):
        if slot is not None:
            slot["off"].free()
        slot = _offscreens[key] = {"off": gpu.types.GPUOffScreen(ow, oh, format="RGBA32F"), "size": (ow, oh),
                                   "signature": None}
    if slot["signature"] != signature:
        res, lo, hi = prepare(obj, s)
        view = renderer.View(model=np.array(obj.matrix_world, dtype=np.float64),
                             view=np.array(rv3d.view_matrix, dtype=np.float64),
                             projection=np.array(rv3d.window_matrix, dtype=np.float64),
                             perspective=bool(rv3d.is_perspective))
        geometry = renderer.slice_geometry(view, lo, hi, s.spacing_mm, s.origin_mm)
        # A moving view draws its (subset) image whole: a partial one would show only far slices.
        slot.update(signature=signature, settings=s, draw=(res, view, lo, hi), geometry=geometry, done=0,
                    seconds=0.0, finished=False, whole=moving)
        slot.setdefault("chunk", 8)  # slices per refinement step, adapted to REFINE_BUDGET_S
    n = slot["geometry"][1]
    if not slot["finished"]:
        res, view, lo, hi = slot["draw"]
        s = slot["settings"]
        t0 = time.perf_counter()
        with slot["off"].bind():
            fb = gpu.state.active_framebuffer_get()
            if slot["done"] == 0:
                fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            count = n if slot["whole"] else slot["chunk"]
            drawn = renderer.draw_slices(res, view, s, lo, hi, first=slot["done"], count=count,
                                         geometry=slot["geometry"])
            fb.read_color(0, 0, 1, 1, 4, 0, "FLOAT")  # waits for the GPU: the step's real time
        t1 = time.perf_counter()
        dt = t1 - t0
        others = t0 - slot["step_end"] if slot["done"] > 0 and slot.get("step_end") else 0.0
        slot["done"] += drawn
        slot["seconds"] += dt
        slot["step_end"] = t1
        slot["finished"] = slot["done"] >= n
        if not slot["finished"]:
            slot["chunk"] = next_chunk(drawn, dt, n - slot["done"], refine_budget(others))
            _schedule_idle_redraw(0.0)
        frames_drawn += 1
        views = len(range(0, res.meta.get("views", 0), s.view_stride)) if s.source == "PROJ" else 0
        what = f"{views} views" if s.source == "PROJ" else f"grid {obj.d2vr.preview_grid_size}^3"
        soft = " (software GL: Normal drawn as Draft)" if software_gl() and obj.d2vr.preview_quality == "NORMAL" else ""
        if slot["done"] < n:
            _status[uid] = f"Preview: refining, {slot['done']} of {n} slices, {what}, {ow}x{oh} px{soft}"
        else:
            _status[uid] = (f"Preview: {n} slices, {what}, {ow}x{oh} px, {slot['seconds'] * 1000:.0f} ms"
                            f"{soft}")
    renderer.composite(slot["off"].texture_color, slot["settings"], exact=(ow, oh) == (region.width, region.height))


def draw_callback() -> None:
    if bpy.app.background:
        return
    context = bpy.context
    region, rv3d = context.region, context.region_data
    if region is None or rv3d is None:
        return
    objs = [o for o in context.visible_objects
            if getattr(o, "d2vr", None) is not None and o.d2vr.is_volume and o.d2vr.show_preview]
    if not objs:
        return
    ptr = region.as_pointer()
    view_key = (_matrix_key(rv3d.view_matrix), _matrix_key(rv3d.window_matrix), region.width, region.height)
    moving = ptr in _last_view and _last_view[ptr] != view_key
    _last_view[ptr] = view_key
    if moving:
        _schedule_idle_redraw()
    # Far objects first, so nearer previews composite over them.
    eye = np.linalg.inv(np.array(rv3d.view_matrix))[:3, 3]
    objs.sort(key=lambda o: -float(np.linalg.norm(np.array(o.matrix_world.translation) - eye)))
    for obj in objs:
        uid = cache.uid(obj)
        try:
            draw_object(obj, region, rv3d, moving)
        except Exception as e:  # noqa: BLE001 - shown in the panel; bugs printed once, not per redraw
            msg = str(e) or type(e).__name__
            _status[uid] = f"Preview unavailable: {msg}"[:300]
            if not native.is_user_error(e) and (uid, msg) not in _reported:
                _reported.add((uid, msg))
                traceback.print_exc()
    gpu.state.blend_set("NONE")
    gpu.state.depth_test_set("NONE")
