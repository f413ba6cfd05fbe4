# SPDX-License-Identifier: GPL-3.0-or-later
"""Helpers shared by the samples that run inside Blender (blender_render.py, blender_demo.py):
enable the D2VR add-on whether it is installed or only built, and parse the arguments after --."""
from __future__ import annotations

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
ADDON = "d2vr_blender"


def script_args(argv=None) -> list[str]:
    argv = sys.argv if argv is None else argv
    return argv[argv.index("--") + 1:] if "--" in argv else []


def enable_addon(addon_dir: str = "") -> None:
    """Enables d2vr_blender: the installed add-on if there is one, else the staged build
    (build/addon/d2vr_blender, or `addon_dir`), registered straight from its folder."""
    import addon_utils
    import bpy

    if not addon_dir and any(m.__name__ == ADDON for m in addon_utils.modules()):  # installed
        addon_utils.enable(ADDON, default_set=True)
        if addon_utils.check(ADDON) == (True, True) and hasattr(bpy.types.Object, "d2vr"):
            return
    candidates = [addon_dir] if addon_dir else []
    build = os.environ.get("D2VR_BUILD", "")
    if build:
        candidates.append(os.path.join(build, "addon", ADDON))
    candidates += [os.path.join(ROOT, "build", "addon", ADDON)]
    for d in candidates:
        if d and os.path.isfile(os.path.join(d, "__init__.py")):
            parent = os.path.dirname(os.path.abspath(d))
            if parent not in sys.path:
                sys.path.insert(0, parent)
            if os.path.basename(os.path.abspath(d)) != ADDON:
                raise SystemExit(f"{d}: the add-on folder must be named {ADDON}")
            import importlib

            mod = importlib.import_module(ADDON)
            if not hasattr(bpy.types.Object, "d2vr"):
                mod.register()
            if not hasattr(bpy.types.Object, "d2vr"):
                from d2vr_blender import native

                raise SystemExit(f"D2VR add-on at {d} registered without its native module: {native.error()}")
            return
    raise SystemExit("D2VR add-on not found: install it (make addon) or build it (make build, "
                     "which stages build/addon/d2vr_blender), or pass --addon PATH")
