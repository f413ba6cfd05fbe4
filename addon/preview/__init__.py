# SPDX-License-Identifier: GPL-3.0-or-later
"""GPU slice preview of D2VR objects in the 3D viewport (see draw.py), plus the handlers that
keep the in-memory cache honest (file load, transfer-function edits).

Nothing GPU happens at import or register: shaders and textures are made in the draw callback,
which Blender never calls in background mode.
"""
from __future__ import annotations

import bpy
from bpy.app.handlers import persistent

from .. import cache

_draw_handle = None


def status_text(obj) -> str:
    from . import draw

    return draw.status_text(obj)


@persistent
def _on_load_pre(*_args) -> None:
    # Another .blend: cached data and GPU resources belong to objects that are going away.
    from . import draw

    draw.free_all()
    draw._load_failed.clear()
    from .. import jobs

    jobs.cancel_all()
    cache.clear()


#: The problems the last file load found (for scripts and tests), each also reported as a WARNING.
load_problems: list = []


def check_sources() -> list:
    """Problems of the D2VR objects of the open file (a source not where it was saved)."""
    from ..panels import source_location, source_problem

    out = []
    for scene in bpy.data.scenes:
        for obj in cache.d2vr_objects(scene):
            problem = source_problem(obj)
            if problem and not any(obj.name in m for m in out):
                out.append(f"D2VR: '{obj.name}': {problem[0].lower()}{problem[1:]}, in {source_location()} "
                           f"with '{obj.name}' active")
    return out


def _report_problems():
    if not load_problems:
        return None
    wm = bpy.context.window_manager
    window = next(iter(getattr(wm, "windows", ())), None)
    if bpy.app.background or window is None:
        for m in load_problems:
            bpy.ops.d2vr.report(message=m)
        return None
    with bpy.context.temp_override(window=window):
        for m in load_problems:
            bpy.ops.d2vr.report(message=m)
    return None


@persistent
def _on_load_post(*_args) -> None:
    # A moved or deleted source: say so at once (a WARNING in the status bar and Info log), not
    # only later in a subpanel's status line.
    load_problems[:] = check_sources()
    if not load_problems:
        return
    if bpy.app.background:
        _report_problems()
    else:  # after the load has finished, when the window shows the new file
        bpy.app.timers.register(_report_problems, first_interval=0.2)


@persistent
def _on_depsgraph_update(scene, depsgraph) -> None:
    # Editing a transfer-function ramp updates a Texture, not our properties: redraw the views.
    for update in depsgraph.updates:
        if isinstance(update.id, bpy.types.Texture):
            for window in bpy.context.window_manager.windows:
                for area in window.screen.areas:
                    if area.type == "VIEW_3D":
                        area.tag_redraw()
            return


classes = ()


def register_extra() -> None:
    global _draw_handle
    bpy.app.handlers.load_pre.append(_on_load_pre)
    bpy.app.handlers.load_post.append(_on_load_post)
    bpy.app.handlers.depsgraph_update_post.append(_on_depsgraph_update)
    if not bpy.app.background:
        from . import draw

        _draw_handle = bpy.types.SpaceView3D.draw_handler_add(draw.draw_callback, (), "WINDOW", "POST_VIEW")


def unregister_extra() -> None:
    global _draw_handle
    from .. import jobs

    jobs.cancel_all()
    if _draw_handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_draw_handle, "WINDOW")
        _draw_handle = None
    from . import draw

    draw.free_all()
    for lst, fn in ((bpy.app.handlers.load_pre, _on_load_pre), (bpy.app.handlers.load_post, _on_load_post),
                    (bpy.app.handlers.depsgraph_update_post, _on_depsgraph_update)):
        if fn in lst:
            lst.remove(fn)
