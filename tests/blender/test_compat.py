# SPDX-License-Identifier: GPL-3.0-or-later
"""compat.py, the one place where the add-on meets the differences between Blender 3.4, 4.5 and
5.0: its decisions hold in the running Blender, and no other add-on module decides them again."""
from __future__ import annotations

import os
import re

import bpy
import pytest

from addon_module import ADDON
from conftest import add_phantom, set_resolution


def test_addon_package_is_the_registered_name_and_preferences_use_it():
    from d2vr_blender import compat, preferences

    assert compat.ADDON_PACKAGE == ADDON
    assert compat.IS_EXTENSION == ADDON.startswith("bl_ext.")
    assert preferences.D2VR_AP_preferences.bl_idname == ADDON
    assert preferences.get() is not None  # found under the add-on's own name


def test_linear_colorspace_is_an_item_of_this_blender(scene):
    from d2vr_blender import compat

    img = bpy.data.images.new("cs", 2, 2, float_buffer=True)
    img.colorspace_settings.name = compat.LINEAR_COLORSPACE  # raises TypeError for a name not in the enum
    assert img.colorspace_settings.name == compat.LINEAR_COLORSPACE


def test_compare_renders_cycles_volumes_by_ray_marching_and_restores_the_setting(scene):
    """Blender 5.0's default null-scattering volumes took 24 s instead of 0.05 s for Compare's
    24^2 px, 4-sample Cycles render: Cycles must render with Biased (ray marching) on, and the
    user's own setting must be back afterwards."""
    obj = add_phantom(views=24, size=24, radius_mm=1.0, mode="DVR")
    set_resolution(scene, 24, 24)
    bpy.ops.d2vr.frame_camera()
    has_biased = hasattr(scene.cycles, "volume_biased")
    if has_biased:
        scene.cycles.volume_biased = False
    seen = []

    def pre(sc, *_):
        seen.append(getattr(sc.cycles, "volume_biased", True))

    bpy.app.handlers.render_pre.append(pre)
    try:
        assert bpy.ops.d2vr.compare(resolution=16, samples=4) == {"FINISHED"}
    finally:
        bpy.app.handlers.render_pre.remove(pre)
    assert seen == [True]
    if has_biased:
        assert scene.cycles.volume_biased is False
    assert obj.d2vr.vdb_object is not None


def test_volume_bounds_inset_matches_this_blender(scene, tmp_path, d2vr):
    """A 16^3 grid with every voxel active over [-1, 1]^3, exported and imported back with
    Blender's own Volume import: Blender's box is inset by
    VOLUME_BOUNDS_INSET_VOXELS voxels (voxel centres before 5.0, voxel boxes from 5.0)."""
    import numpy as np

    from d2vr_blender import compat

    data = np.ones((16, 16, 16), np.float32)
    grid = d2vr.GridField(data, [-1.0] * 3, [1.0] * 3)
    path = str(tmp_path / "ones.vdb")
    d2vr.export_vdb(grid, path)
    assert bpy.ops.object.volume_import(filepath=path, align="WORLD", location=(0.0, 0.0, 0.0)) == {"FINISHED"}
    obj = bpy.context.view_layer.objects.active
    assert obj.type == "VOLUME" and obj.data.grids.load() and "density" in [g.name for g in obj.data.grids]
    corners = np.array([tuple(c) for c in obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).bound_box])
    h = 2.0 / 16
    inset = compat.VOLUME_BOUNDS_INSET_VOXELS * h
    np.testing.assert_allclose(corners.min(axis=0), [-1 + inset] * 3, atol=1e-5)
    np.testing.assert_allclose(corners.max(axis=0), [1 - inset] * 3, atol=1e-5)


# What only compat.py may name: version tests and the spellings that differ between versions.
VERSION_SPECIFIC = re.compile(r"bpy\.app\.version|\.use_nodes\b|volume_biased|colorspace_settings\.name = \"|"
                              r"BLENDER_EEVEE|\bbgl\b")


def test_no_other_addon_module_decides_version_differences():
    import d2vr_blender

    root = os.path.dirname(d2vr_blender.__file__)
    offenders = []
    for dirpath, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d not in ("d2vr", "__pycache__")]  # d2vr/: the bundled package
        for name in files:
            path = os.path.join(dirpath, name)
            if name.endswith(".py") and os.path.relpath(path, root) != "compat.py":
                for k, line in enumerate(open(path, encoding="utf-8"), 1):
                    if VERSION_SPECIFIC.search(line):
                        offenders.append(f"{os.path.relpath(path, root)}:{k}: {line.strip()}")
    assert not offenders, offenders


def test_addon_registers_from_its_manifest_or_bl_info():
    """3.4 reads bl_info (legacy add-on); 4.2+ reads blender_manifest.toml and deletes bl_info."""
    import d2vr_blender
    from d2vr_blender import compat

    root = os.path.dirname(d2vr_blender.__file__)
    assert os.path.isfile(os.path.join(root, "blender_manifest.toml"))
    if compat.IS_EXTENSION:
        assert not hasattr(d2vr_blender, "bl_info")
    else:
        assert d2vr_blender.bl_info["blender"] <= tuple(bpy.app.version)
