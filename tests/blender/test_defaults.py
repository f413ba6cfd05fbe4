# SPDX-License-Identifier: GPL-3.0-or-later
"""Defaults of a fresh import: each mode's window in that mode's units, menus, units, messages."""
from __future__ import annotations

import numpy as np
import pytest

import bpy

from conftest import add_phantom, set_resolution

# A default render may saturate (value >= the window's top) this fraction of the covered pixels.
MAX_SATURATED = 0.05


@pytest.mark.parametrize("phantom", ["MARSCHNER_LOBB", "SHEPP_LOGAN"])
@pytest.mark.parametrize("mode", ["MIP", "DRR"])
def test_default_window_does_not_saturate(scene, mode, phantom):
    from d2vr_blender import camera, rendering

    obj = add_phantom(views=24, size=24, radius_mm=10.0, phantom=phantom, mode=mode)
    set_resolution(scene, 40, 32)
    bpy.ops.d2vr.frame_camera()
    rgba, _ = rendering.render_object(obj, camera.from_blender(scene.camera, scene, obj))
    covered = rgba[..., 3] > 0
    assert covered.sum() > 100
    value = rgba[..., 0][covered]  # rgb = (v - lo) / (hi - lo), unclamped
    saturated = float(np.mean(value >= 1.0))
    assert saturated <= MAX_SATURATED, (mode, phantom, saturated, tuple(obj.d2vr.window), tuple(obj.d2vr.drr_window))
    assert value.max() > 0.5  # and not dark: the window is near the image's range


def _d2vr_entries(menu) -> list:
    return [f for f in menu._dyn_ui_initialize() if "d2vr" in getattr(f, "__module__", "")]


def test_phantom_is_under_add_volume_not_the_top_of_add():
    from d2vr_blender.operators import import_projections

    assert _d2vr_entries(bpy.types.VIEW3D_MT_volume_add) == [import_projections.menu_add]
    assert _d2vr_entries(bpy.types.VIEW3D_MT_add) == []


def test_exported_volume_is_light_in_the_viewport_and_rendered(scene, tmp_path):
    from d2vr_blender.operators import vdb

    add_phantom(views=16, size=16, radius_mm=1.0)
    obj = bpy.context.view_layer.objects.active
    assert bpy.ops.d2vr.export_vdb(filepath=str(tmp_path / "g.vdb"), resolution=8) == {"FINISHED"}
    vol_obj = obj.d2vr.vdb_object
    assert vol_obj.display_type == "BOUNDS"
    assert vol_obj.data.display.density == pytest.approx(vdb.VIEWPORT_DENSITY)
    assert not vol_obj.hide_render and not vol_obj.hide_viewport and vol_obj.visible_get()


def _units(scene) -> dict:
    us = scene.unit_settings
    return {k: getattr(us, k) for k in ("system", "scale_length", "length_unit", "mass_unit", "time_unit")}


def test_import_with_defaults_leaves_the_scene_units_unchanged(scene):
    before = _units(scene)
    obj = add_phantom(views=8, size=8, radius_mm=10.0, margin=1.0)
    assert _units(scene) == before
    assert obj.scale[0] == pytest.approx(0.001 / scene.unit_settings.scale_length)  # true size in the scene's units
    for op in (bpy.ops.d2vr.add_phantom, bpy.ops.d2vr.import_projections):
        assert op.get_rna_type().properties["set_scene_units"].default is False
