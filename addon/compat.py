# SPDX-License-Identifier: GPL-3.0-or-later
"""Every difference between the Blender versions the add-on supports (3.4, 4.2-4.5, 5.0) that
the add-on touches, decided here once; the rest of the add-on calls these and never tests
bpy.app.version itself. The table of what changed, and the tests that cover each item, is
blender_versions.md in the D2VR source tree (not shipped in the zip).

Nothing here needs a GPU context or touches bpy data at import time.
"""
from __future__ import annotations

import bpy

#: The running Blender, (major, minor, patch).
VERSION: tuple = tuple(bpy.app.version)

#: The add-on's own package: `d2vr_blender` as a legacy add-on (3.4), `bl_ext.<repo>.d2vr_blender`
#: as an extension (4.2+). AddonPreferences.bl_idname and preferences.addons[...] must use it.
ADDON_PACKAGE: str = __package__ or "d2vr_blender"

#: Whether the add-on runs as a 4.2+ extension (blender_manifest.toml) rather than from bl_info.
IS_EXTENSION: bool = ADDON_PACKAGE.startswith("bl_ext.")

# 4.0 replaced the OpenColorIO config: the scene-linear Rec.709 space "Linear" became
# "Linear Rec.709" (the old name is no longer an enum item).
LINEAR_COLORSPACE: str = "Linear Rec.709" if VERSION >= (4, 0, 0) else "Linear"

# The evaluated bound_box of a Volume object: the active voxels' centres (at leaf, 8^3,
# granularity) before 5.0, so a grid over [lo, hi] shows [lo + h/2, hi - h/2]; from 5.0 the voxels'
# own boxes, [lo, hi]. In voxels, how far the reported box lies inside the grid's box:
VOLUME_BOUNDS_INSET_VOXELS: float = 0.5 if VERSION < (5, 0, 0) else 0.0


def cycles_ray_marching(cycles_settings):
    """Makes Cycles integrate volumes by ray marching (what the Compare operator measures Cycles
    with); returns a function that puts the old setting back.

    Before 5.0 ray marching is Cycles' only volume integrator. 5.0 made unbiased null scattering
    the default (Render > Volumes > Biased off): noisier at a few samples, and ~500x slower on
    the dense (mm-sized, density per metre) grids Compare exports (24 s against 0.05 s for 24^2
    px, 4 samples). Biased = ray marching, the 4.5 behaviour."""
    if not hasattr(cycles_settings, "volume_biased"):
        return lambda: None
    old = cycles_settings.volume_biased
    cycles_settings.volume_biased = True

    def restore() -> None:
        cycles_settings.volume_biased = old
    return restore


def enable_nodes(material) -> None:
    """Makes `material` use its node tree. 5.0 materials always do (Material.use_nodes is
    deprecated there and does nothing); before 5.0 it must be switched on."""
    if VERSION < (5, 0, 0):
        material.use_nodes = True
