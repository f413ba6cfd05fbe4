# SPDX-License-Identifier: GPL-3.0-or-later
"""D2VR for Blender: render CT projection sets straight from their filtered projections.

The add-on is UI and glue only: properties (props), operators (operators/), panels (panels),
the GPU slice preview (preview/) and a render engine (engine); every number is computed by the
``d2vr`` package (native/). If that package cannot be imported, only the preferences are
registered and they say why and what to do: Blender's start never breaks.
"""
from __future__ import annotations

bl_info = {
    "name": "D2VR: direct rendering of CT projections",
    "author": "D2VR contributors",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "File > Import > CT projection set (D2VR); 3D Viewport > Sidebar (N) > D2VR tab; Render engine D2VR",
    "description": "Import CT projection sets, preview them on the GPU and render them with the D2VR renderer",
    "category": "Import-Export",
}

import importlib

from . import native, preferences

# Modules registered, in order, when the native module loads. Each has `classes` (registered in
# order) and optional `register_extra()` / `unregister_extra()` for handlers and properties.
_MODULE_NAMES = (
    "props",
    "operators",
    "panels",
    "engine",
    "preview",
)
_registered: list = []


def _modules():
    return [importlib.import_module(f"{__package__}.{name}") for name in _MODULE_NAMES]


def register() -> None:
    import bpy

    preferences.register()
    if native.load() is None:
        print(f"D2VR: native module not available, only the preferences are registered: {native.error()}")
        return
    try:
        for mod in _modules():
            done = []
            try:
                for cls in getattr(mod, "classes", ()):
                    bpy.utils.register_class(cls)
                    done.append(cls)
                extra = getattr(mod, "register_extra", None)
                if extra is not None:
                    extra()
            except BaseException:
                for cls in reversed(done):
                    bpy.utils.unregister_class(cls)
                raise
            _registered.append(mod)
    except BaseException:
        unregister()  # leave nothing half registered
        raise


def unregister() -> None:
    import bpy

    while _registered:
        mod = _registered.pop()
        extra = getattr(mod, "unregister_extra", None)
        if extra is not None:
            extra()
        for cls in reversed(getattr(mod, "classes", ())):
            bpy.utils.unregister_class(cls)
    preferences.unregister()
