# SPDX-License-Identifier: GPL-3.0-or-later
"""Add-on preferences: where the native module came from, or why it could not be loaded.

Registered even when the native module is missing (then it is the only thing registered).
"""
from __future__ import annotations

import sys

import bpy

from . import compat, native


def _addon_name() -> str:
    return compat.ADDON_PACKAGE


class D2VR_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = _addon_name()

    preview_default: bpy.props.BoolProperty(
        name="Preview new objects",
        description="Show the GPU slice preview of newly imported projection sets",
        default=True,
    )

    def draw(self, context):
        layout = self.layout
        if native.load() is None:
            box = layout.box()
            box.alert = True
            box.label(text="D2VR native module could not be loaded; the add-on is inactive.", icon="ERROR")
            for line in _wrap(native.error(), 110):
                box.label(text=line)
            box.label(text="What to do:")
            box.label(text="  - build it: `make build` in the D2VR source tree (places d2vr/ inside the add-on),")
            box.label(text="    then `make addon` and install the zip, or link the built add-on folder;")
            py = f"{sys.version_info.major}.{sys.version_info.minor}"
            box.label(text=f"  - it must be built for this Blender's Python {py} (cmake -DPython3_EXECUTABLE=/usr/bin/python3);")
            box.label(text="  - then disable and enable the add-on (or restart Blender).")
            return
        m = native.module()
        layout.label(text=f"d2vr {getattr(m, '__version__', '?')} from {native.location()}", icon="CHECKMARK")
        layout.prop(self, "preview_default")


def _wrap(text: str, width: int) -> list[str]:
    words, lines, line = text.split(), [], ""
    for w in words:
        if line and len(line) + 1 + len(w) > width:
            lines.append(line)
            line = w
        else:
            line = f"{line} {w}" if line else w
    if line:
        lines.append(line)
    return lines or [""]


def get(context=None):
    """These preferences (None if the add-on is not enabled under its name)."""
    context = context or bpy.context
    addon = context.preferences.addons.get(_addon_name())
    return addon.preferences if addon else None


def register() -> None:
    bpy.utils.register_class(D2VR_AP_preferences)


def unregister() -> None:
    bpy.utils.unregister_class(D2VR_AP_preferences)
