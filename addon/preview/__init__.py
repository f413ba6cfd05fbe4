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
    cache.clear()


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
    bpy.app.handlers.depsgraph_update_post.append(_on_depsgraph_update)
    if not bpy.app.background:
        from . import draw

        _draw_handle = bpy.types.SpaceView3D.draw_handler_add(draw.draw_callback, (), "WINDOW", "POST_VIEW")


def unregister_extra() -> None:
    global _draw_handle
    if _draw_handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_draw_handle, "WINDOW")
        _draw_handle = None
    from . import draw

    draw.free_all()
    for lst, fn in ((bpy.app.handlers.load_pre, _on_load_pre),
                    (bpy.app.handlers.depsgraph_update_post, _on_depsgraph_update)):
        if fn in lst:
            lst.remove(fn)
